"""Measured link rows say who measured and what their delay and loss are relative to (bridge and monitor)."""

from __future__ import annotations

import datetime as dt

import pytest
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import T0, seed_operator, seed_uav
from utm.bridge.linkstats import LinkMeter, record_measured
from utm.errors import DomainError
from utm.registry import links
from utm.registry.db import unit_of_work

S = 1_000_000_000
T0_NS = int(T0.timestamp()) * S


def test_reports_go_into_the_registry_marked_for_registered_vehicles(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "mav-1")
        seed_uav(s, "icao-4b1a2c")
    meter = LinkMeter()
    for k in range(4):
        meter.observe_state("mav-1", T0_NS + k * S, received_ns=T0_NS + k * S - 2_000_000)  # source clock 2 ms ahead
        meter.observe_packet("mav-1", k * 2, arrival_ns=T0_NS + k * S)  # every other packet lost
        meter.observe_state("icao-4b1a2c", T0_NS + k * S)
        meter.observe_state("unregistered", T0_NS + k * S)
    with unit_of_work(factory) as s:
        assert record_measured(s, meter.reports(), source="utm bridge test") == 2
    with factory() as s:
        (mav,), _ = links.list_links(s, vehicle_id="mav-1", origin="measured")
        (adsb,), _ = links.list_links(s, vehicle_id="icao-4b1a2c", origin="measured")
    assert (mav.measured_by, mav.delay_basis, mav.loss_basis) == ("bridge", "source_time", "source_seq")
    assert mav.delay_max == 0.0 and mav.loss_rate == pytest.approx(3 / 7) and mav.samples == 4
    assert (adsb.measured_by, adsb.delay_basis, adsb.loss_basis, adsb.delay_p50) == (
        "bridge",
        "receive_time",
        None,
        None,
    )
    assert mav.observed_at == T0 + dt.timedelta(seconds=3)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"measured_by": "satellite"}, "measured_by"),
        ({"measured_by": "bridge", "delay_basis": "guess"}, "delay_basis"),
        ({"measured_by": "bridge", "delay_p50": 0.1}, "delay_basis"),  # a delay must say what it is relative to
        ({"measured_by": "bridge", "loss_rate": 0.1}, "loss_basis"),
    ],
)
def test_bad_provenance_is_refused_and_writes_nothing(
    factory: sessionmaker[Session], kwargs: dict[str, object], field: str
) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a", link=False)
    with pytest.raises(DomainError) as err, unit_of_work(factory) as s:
        links.record_measured_link(s, vehicle_id="a", source="m", observed_at=T0, **kwargs)  # type: ignore[arg-type]
    assert err.value.field == field
    with factory() as s:
        assert links.list_links(s, vehicle_id="a")[1] == 0
