"""Link statistics: append-only history, current declaration, supersede rules."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import DAY, HOUR, LINK_B, T0, seed_operator, seed_uav
from utm.errors import DomainError, NotFoundError
from utm.registry import certificates, links
from utm.registry.certification import certify_pair
from utm.registry.db import unit_of_work
from utm.registry.models import LinkStatistics


def _pair_certs(s: Session) -> tuple[str, str]:
    ab = certify_pair(s, ownship_id="a", obstacle_id="b", issued_by="k", validity=DAY, now=T0)
    ba = certify_pair(s, ownship_id="b", obstacle_id="a", issued_by="k", validity=DAY, now=T0)
    return ab.id, ba.id


def test_declaration_appends_and_becomes_current(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
    with unit_of_work(factory) as s:
        new = links.declare_link(s, vehicle_id="a", source="op1", now=T0 + HOUR, **{**LINK_B, "tau_dm": 0.5})
    with factory() as s:
        cur = links.current_declared_link(s, vehicle_id="a")
        assert cur is not None
        assert (cur.id, cur.tau_dm, cur.observed_at, cur.source) == (new.id, 0.5, T0 + HOUR, "op1")
        rows, total = links.list_links(s, vehicle_id="a", origin="declared")
        assert total == 2
        assert [r.tau_dm for r in rows] == [0.5, 1.0]  # newest first, old row kept


def test_declaring_supersedes_only_certificates_that_used_the_link(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        ab, ba = _pair_certs(s)
    with unit_of_work(factory) as s:
        links.declare_link(s, vehicle_id="b", source="op1", now=T0 + HOUR, **LINK_B)
    with factory() as s:
        old = certificates.get_certificate(s, certificate_id=ab)  # b was the obstacle: its link was used
        assert (old.status, old.superseded_at) == ("superseded", T0 + HOUR)
        assert "link of b" in (old.superseded_reason or "")
        assert certificates.get_certificate(s, certificate_id=ba).status == "valid"  # b was the ownship


def test_measured_rows_never_supersede(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        ab, ba = _pair_certs(s)
    with unit_of_work(factory) as s:
        m = links.record_measured_link(
            s,
            vehicle_id="b",
            source="monitor-1",
            observed_at=T0 + HOUR,
            T_s=0.0102,
            tau_dm=0.3,
            theta_m=0.05,
            samples=1000,
            loss_rate=0.05,
            delay_p50=0.1,
            delay_p99=0.28,
            delay_max=0.3,
            interval_mean=0.0102,
        )
    with factory() as s:
        assert {certificates.get_certificate(s, certificate_id=c).status for c in (ab, ba)} == {"valid"}
        cur = links.current_declared_link(s, vehicle_id="b")
        assert cur is not None and cur.origin == "declared" and cur.tau_dm == 1.0
        rows, total = links.list_links(s, vehicle_id="b", origin="measured")
        assert total == 1
        got = rows[0]
        assert (got.id, got.b_o, got.v_bo, got.samples, got.delay_p99) == (m.id, None, None, 1000, 0.28)


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ({"T_s": 0.0}, "T_s"),
        ({"theta_m": 1.0}, "theta_m"),
        ({"tau_dm": -0.1}, "tau_dm"),
        ({"b_o": float("inf")}, "b_o"),
    ],
)
def test_bad_declaration_names_the_field_and_changes_nothing(
    factory: sessionmaker[Session], override: dict[str, float], field: str
) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        ab, _ = _pair_certs(s)
    with pytest.raises(DomainError) as err, unit_of_work(factory) as s:
        links.declare_link(s, vehicle_id="b", source="op1", now=T0 + HOUR, **{**LINK_B, **override})
    assert err.value.field == field
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(LinkStatistics)) == 2
        assert certificates.get_certificate(s, certificate_id=ab).status == "valid"


def test_bad_measurement_and_unknown_vehicle(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a", link=False)
    with pytest.raises(DomainError, match="loss_rate"), unit_of_work(factory) as s:
        links.record_measured_link(s, vehicle_id="a", source="m", observed_at=T0, loss_rate=1.5)
    with pytest.raises(DomainError, match="samples"), unit_of_work(factory) as s:
        links.record_measured_link(s, vehicle_id="a", source="m", observed_at=T0, samples=-1)
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        links.declare_link(s, vehicle_id="zz", source="op1", **LINK_B)
    with factory() as s:
        assert links.current_declared_link(s, vehicle_id="a") is None
        assert links.list_links(s, vehicle_id="a")[1] == 0
        with pytest.raises(NotFoundError):
            links.get_link(s, link_id=12345)


def test_a_monitor_round_of_measured_links_is_one_insert_of_the_checked_rows(
    factory: sessionmaker[Session], caplog: pytest.LogCaptureFixture
) -> None:
    from utm.monitor.linkcheck import LinkReportRecord
    from utm.monitor.registry_source import SqlRegistry

    with unit_of_work(factory) as s:
        seed_operator(s)
        for vid in ("a", "b", "c"):
            seed_uav(s, vid)
    ns = int(T0.timestamp() * 1e9)

    def report(vid: str, samples: int) -> LinkReportRecord:
        return LinkReportRecord(vid, 10.0, samples, 1.0, -0.1, -0.02, 0.1, 0.2, False, 9, ns)

    # "ghost" is not registered, "c" reports what the registry refuses (a negative count): both are left out
    reports = [report("a", 10), report("ghost", 10), report("c", -1), report("b", 12)]
    with caplog.at_level("WARNING", logger="utm.monitor.registry_source"):
        assert SqlRegistry(factory).record_links(reports, "monitor-1") == 2
    assert "measured link of c not recorded" in caplog.text
    with unit_of_work(factory) as s:
        # the same row as record_measured_link writes for the same measurement (the rounding the monitor applies)
        ref = links.record_measured_link(
            s,
            vehicle_id="a",
            source="monitor-1",
            observed_at=T0,
            samples=10,
            loss_rate=0.0,
            delay_p50=0.0,
            delay_p99=0.1,
            delay_max=0.2,
            interval_mean=1.0,
            measured_by="monitor",
            delay_basis="send_time",
            loss_basis="wire_seq",
        )
        ref_id = ref.id
    cols = ("vehicle_id", "origin", "observed_at", "source", *links.MEASURED_FIELDS, "measured_by", "delay_basis")
    with factory() as s:
        rows = s.scalars(select(LinkStatistics).where(LinkStatistics.origin == "measured")).all()
        by_id = {r.id: r for r in rows}
        written = [r for r in rows if r.id != ref_id]
        assert sorted(r.vehicle_id for r in written) == ["a", "b"]
        a = next(r for r in written if r.vehicle_id == "a")
        assert [getattr(a, c) for c in cols] == [getattr(by_id[ref_id], c) for c in cols]
        assert a.loss_basis == "wire_seq" and a.created_at is not None


def test_a_misspelt_measured_field_is_refused_and_nothing_written(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
    with pytest.raises(TypeError, match="unexpected field"), unit_of_work(factory) as s:
        links.record_measured_link(s, vehicle_id="a", source="m", observed_at=T0, lossrate=0.1)  # type: ignore[call-arg]
    with factory() as s:
        assert (
            s.scalar(select(func.count()).select_from(LinkStatistics).where(LinkStatistics.origin == "measured")) == 0
        )
