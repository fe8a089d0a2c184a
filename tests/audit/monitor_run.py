"""A live monitor (the real service, in-memory bus, static registry) recorded through a MonitorTap, for tests."""

from __future__ import annotations

import math
from pathlib import Path

from tests.audit.conftest import AIRSPACE, FRAME, T0
from utm.audit import Recorder, RecorderConfig
from utm.audit.monitor_tap import MonitorTap
from utm.monitor import CertificateRecord, MonitorConfig, MonitorEngine, RegistrySnapshot, VehicleParams
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.transport import InMemoryBus
from utm.wire import Alert, VehicleState, encode, keys

PERIOD_NS = 100_000_000


def uav(vid: str) -> VehicleParams:
    return VehicleParams(
        vid, True, radius=0.5, l=2.0, v_m=6.0, b=0.1, v_b=0.05, T_s=0.1, tau_dm=0.05, theta_m=0.1, b_o=0.1, v_bo=0.05
    )


SNAPSHOT = RegistrySnapshot(
    vehicles=(uav("a"), uav("b")),
    certificates=(
        CertificateRecord("cert-ab", "a", "b", r_s=4.0, r_o=0.5, T_s=0.1, tau_dm=0.05, theta_m=0.1),
        CertificateRecord("cert-ba", "b", "a", r_s=4.0, r_o=0.5, T_s=0.1, tau_dm=0.05, theta_m=0.1),
    ),
    version="test",
)


def run_recorded_monitor(out_dir: Path, *, seconds: float = 12.0, lateral_m: float = 3.0) -> tuple[list[Alert], Path]:
    """a and b fly head-on at 5 m/s each, ``lateral_m`` apart; returns the live alerts and the recording."""
    now = [T0]
    bus = InMemoryBus(clock_ns=lambda: now[0])
    tap = MonitorTap(AIRSPACE)
    engine = MonitorEngine(MonitorConfig())
    scfg = ServiceConfig(airspace=AIRSPACE, frame=FRAME, period_s=0.1)
    monitor = Monitor(engine, bus, tap.registry(StaticRegistry(SNAPSHOT)), scfg, clock_ns=tap.clock(lambda: now[0]))
    rec = Recorder(
        RecorderConfig(out_dir=out_dir, airspace=AIRSPACE, frame=FRAME, flush_interval_s=0.05),
        snapshot=tap.snapshot,
        metadata=tap.metadata(engine.config, scfg),
        clock_ns=lambda: now[0],  # heartbeats on the simulated clock, like everything else in the file
    )
    tap.bind(rec)
    tap.attach(monitor)
    rec.start()
    monitor.start(thread=False)
    pubs = {v: bus.publisher(keys.state_key(AIRSPACE, "op", v)) for v in ("a", "b")}
    live: list[Alert] = []
    try:
        for k in range(int(seconds * 10)):
            t = k * 0.1
            send = T0 + k * PERIOD_NS
            for vid, x, vx, y in (("a", -30 + 5 * t, 5.0, 0.0), ("b", 30 - 5 * t, -5.0, lateral_m)):
                lat, lon, alt = FRAME.to_geodetic([[x, y, 20.0]])
                s = VehicleState(vid, k, send, float(lat[0]), float(lon[0]), float(alt[0]), vx, 0.0, 0.0)
                now[0] = send + 7_000_000 + (3_000_000 if vid == "b" else 0)  # received 7-10 ms after sending
                pubs[vid].put(encode(s))
            now[0] = send + 50_000_000 + (k % 3) * 1_000_000  # the cycle runs a little later, with jitter
            live.extend(monitor.step())
    finally:
        monitor.stop()
        stats = rec.stop()
    assert math.isfinite(len(live))
    assert stats.dropped == 0 and not any(tap.dropped().values())
    [path] = stats.files
    return live, path
