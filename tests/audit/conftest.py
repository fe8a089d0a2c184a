"""Shared builders for the audit tests: states, alerts, and small recordings in memory."""

from __future__ import annotations

import io
from collections.abc import Iterator

import pytest

from utm.audit import FileInfo, LogFile
from utm.wire import Alert, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame

AIRSPACE = "zrh"
FRAME = EnuFrame(47.4, 8.5, 400.0)
T0 = 1_800_000_000_000_000_000


def state(vehicle_id: str, seq: int, send_ns: int, east_m: float = 0.0) -> VehicleState:
    """A broadcast ``east_m`` metres east of the origin, 20 m above it."""
    lat, lon, alt = FRAME.to_geodetic([[east_m, 0.0, 20.0]])
    return VehicleState(
        vehicle_id=vehicle_id,
        seq=seq,
        send_time_ns=send_ns,
        lat=float(lat[0]),
        lon=float(lon[0]),
        alt=float(alt[0]),
        v_east=1.0,
        v_north=0.0,
        v_up=0.0,
    )


def alert(kind: str, t_ns: int, e_o: float, radius: float, own: str = "a", obs: str = "b") -> Alert:
    return Alert(
        alert_id=f"{own}-{obs}-{t_ns}",
        kind=kind,  # type: ignore[arg-type]
        ownship_id=own,
        obstacle_id=obs,
        e_o_norm=e_o,
        radius=radius,
        r_s=radius - 1.0,
        certificate_id="cert-1",
        ownship_data_age_s=0.01,
        obstacle_data_age_s=0.02,
        eval_time_ns=t_ns,
    )


def write_states(log: LogFile, n: int, *, period_ns: int = 100_000_000, delay_ns: int = 5_000_000) -> None:
    """``n`` broadcasts of vehicles ``a`` and ``b`` every ``period_ns``, received ``delay_ns`` later."""
    for i in range(n):
        for k, vid in enumerate(("a", "b")):
            s = state(vid, i, T0 + i * period_ns, east_m=10.0 * k + i * 0.1)
            log.write(keys.state_key(AIRSPACE, "op", vid), encode(s), s.send_time_ns + delay_ns, s.send_time_ns)


@pytest.fixture
def memory_log() -> Iterator[tuple[io.BytesIO, LogFile]]:
    buf = io.BytesIO()
    info = FileInfo(airspace=AIRSPACE, started_at_ns=T0, frame=FRAME)
    snapshot = {"vehicles": [{"id": "a", "r_m": 1.0}], "links": [], "certificates": [{"id": "cert-1"}]}
    yield buf, LogFile(buf, info, registry_snapshot=snapshot, chunk_size=4096)
