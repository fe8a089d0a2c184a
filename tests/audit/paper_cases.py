"""Fly a paper scenario with ``sim_agents`` and record the real monitor service watching it (test harness).

The simulator's delivered packets (after its delay and loss) are what the
monitor receives, on the airspace's state keys, at their arrival time; the
true positions go on the truth keys every 0.1 s.  The registry holds the
scenario's vehicles and the certificate ``uav <- obstacle`` with the
radius ``sim_agents.radii`` certifies (``utm.core``).  Truth goes straight
to the recorder (the monitor never subscribes to it).  The monitor runs a
cycle every 0.1 s of simulated time, on the simulated clock.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from sim_agents.engine import Engine
from sim_agents.link import Packets
from sim_agents.scenario import load_scenario
from utm.audit import Recorder, RecorderConfig
from utm.audit.monitor_tap import MonitorTap
from utm.monitor import CertificateRecord, MonitorConfig, MonitorEngine, RegistrySnapshot, VehicleParams
from utm.monitor.config import ThresholdMode
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.transport import InMemoryBus, PayloadPublisher
from utm.wire import Alert, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame

EPOCH_NS = 1_800_000_000_000_000_000
CYCLE_TICKS = 10  # 0.1 s at the scenario's 0.01 s step
TRUTH_TICKS = 10


def _rows(p: Packets, keep: np.ndarray) -> Packets:
    return Packets(
        p.sender[keep], p.seq[keep], p.send_ns[keep], p.arrival_ns[keep], p.lost[keep], p.p_hat[keep], p.v[keep]
    )


def _registry(engine: Engine) -> RegistrySnapshot:
    spec, f = engine.spec, engine.fleet
    vehicles = []
    for i, v in enumerate(spec.vehicles):
        link = {"T_s": float(f.T_s[i]), "tau_dm": float(f.tau_dm[i]), "theta_m": float(f.theta_m[i])}
        link |= {"b_o": float(f.b[i]), "v_bo": float(f.v_b[i])}
        if v.kind == "uav":
            vehicles.append(
                VehicleParams(
                    v.id, True, radius=v.radius, l=v.l, v_m=v.v_m, b=float(f.b[i]), v_b=float(f.v_b[i]), **link
                )
            )
        else:
            v_o = float(f.v_o(np.array([0]), np.array([i]))[0])
            vehicles.append(VehicleParams(v.id, False, radius=v.radius, v_o=v_o, **link))
    certs = []
    for own, obs in zip(engine.pair_own.tolist(), engine.pair_obs.tolist(), strict=True):
        r_s = float(engine.radii.r_s(np.array([own]), np.array([obs]))[0])
        o = spec.vehicles[obs]
        certs.append(
            CertificateRecord(
                f"cert-{spec.vehicles[own].id}-{o.id}",
                spec.vehicles[own].id,
                o.id,
                r_s=r_s,
                r_o=o.radius,
                T_s=float(f.T_s[obs]),
                tau_dm=float(f.tau_dm[obs]),
                theta_m=float(f.theta_m[obs]),
            )
        )
    return RegistrySnapshot(vehicles=tuple(vehicles), certificates=tuple(certs), version=f"{spec.name}/{spec.case}")


def record_paper_case(
    out_dir: Path,
    scenario: str,
    case: str,
    *,
    ownship_link: str = "same",
    duration_s: float | None = None,
    threshold: ThresholdMode = "fixed",
) -> tuple[list[Alert], Path, Engine]:
    """Fly ``scenario`` ``case`` under a recorded monitor; the live alerts, the MCAP file, the engine.

    ``ownship_link="ideal"``: the controlled UAVs' own broadcasts reach the
    monitor as sent (no delay, no loss), so the monitor's ``e_o`` is the
    paper's on-board one (own current estimate against the obstacle's held,
    delayed, lossy packet), which is what the certificate is about.
    ``"same"``: they go through the scenario's link like the obstacle's
    (what a ground monitor receives); its ``e_o`` then lags by ``tau_d``.

    ``threshold``: the monitor's violation threshold.  ``fixed`` by default:
    these are the paper's formula 1 cases, judged against ``r_s + r_o`` as
    the paper does; ``held_age`` judges them with Theorem A' and the ages.
    """
    spec = load_scenario(scenario, case=case)
    if duration_s is not None:
        spec = dataclasses.replace(spec, duration=duration_s)
    engine = Engine(spec)
    air = spec.airspace
    frame = EnuFrame(air.lat0, air.lon0, air.alt0)
    ids = [v.id for v in spec.vehicles]
    now = [EPOCH_NS]
    bus = InMemoryBus(clock_ns=lambda: now[0])
    tap = MonitorTap(air.name)
    scfg = ServiceConfig(airspace=air.name, frame=frame, period_s=0.1)
    mon_engine = MonitorEngine(MonitorConfig(threshold=threshold, age_margin_s=scfg.period_s))
    monitor = Monitor(
        mon_engine, bus, tap.registry(StaticRegistry(_registry(engine))), scfg, clock_ns=tap.clock(lambda: now[0])
    )
    rec = Recorder(
        RecorderConfig(out_dir=out_dir, airspace=air.name, frame=frame, flush_interval_s=0.2),
        snapshot=tap.snapshot,
        metadata=tap.metadata(mon_engine.config, scfg),
        clock_ns=lambda: now[0],  # heartbeats on the simulated clock, like everything else in the file
    )
    tap.bind(rec)
    tap.attach(monitor)
    pubs: dict[str, PayloadPublisher] = {}

    def publish(key: str, state: VehicleState, recv_ns: int) -> None:
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = bus.publisher(key)
        now[0] = recv_ns
        pub.put(encode(state, validate=False))

    def states(
        p: np.ndarray, v: np.ndarray, rows: np.ndarray, seq: np.ndarray, send_ns: np.ndarray
    ) -> list[VehicleState]:
        lat, lon, alt = frame.to_geodetic(p)
        v_local = frame.velocity_from_enu(lat, lon, v)
        return [
            VehicleState(ids[r], int(s), int(t), float(la), float(lo), float(al), *map(float, vl))
            for r, s, t, la, lo, al, vl in zip(rows, seq, send_ns, lat, lon, alt, v_local, strict=True)
        ]

    live: list[Alert] = []
    rec.start()
    now[0] = EPOCH_NS + engine.k0 * engine.tick_ns
    monitor.start(thread=False)
    try:
        ideal = ownship_link == "ideal"
        for out in engine.stream():
            d = out.delivered
            if ideal:
                keep = ~engine.controlled[d.sender]
                d = _rows(d, keep)
                sent = _rows(out.sent, engine.controlled[out.sent.sender])
                for s in states(sent.p_hat, sent.v, sent.sender, sent.seq, EPOCH_NS + sent.send_ns):
                    publish(keys.state_key(air.name, "op", s.vehicle_id), s, s.send_time_ns)
            if len(d):
                for s, arrival in zip(
                    states(d.p_hat, d.v, d.sender, d.seq, EPOCH_NS + d.send_ns), EPOCH_NS + d.arrival_ns, strict=True
                ):
                    publish(keys.state_key(air.name, "op", s.vehicle_id), s, int(arrival))
            if out.k >= 0 and out.k % TRUTH_TICKS == 0:
                t_ns = EPOCH_NS + out.t_ns
                rows = np.arange(len(ids))
                seq = np.full(len(ids), out.k // TRUTH_TICKS)
                for s in states(out.p, out.v, rows, seq, np.full(len(ids), t_ns)):
                    # the monitor never subscribes to truth; in `utm serve` the recorder's own truth feed does
                    rec.record(keys.truth_key(air.name, "op", s.vehicle_id), encode(s, validate=False), t_ns, t_ns)
            if out.k >= 0 and out.k % CYCLE_TICKS == 0:
                now[0] = EPOCH_NS + out.t_ns + 1_000_000  # the cycle runs 1 ms after the step
                live.extend(monitor.step())
    finally:
        monitor.stop()
        stats = rec.stop()
    assert stats.dropped == 0 and not any(tap.dropped().values()), (stats, tap.dropped())
    [path] = stats.files
    return live, path, engine
