"""Benchmark: one conflict-monitor evaluation cycle for N vehicles, against an all-pairs numpy baseline.

Scenario (same for every N): a constant density of ``--density`` vehicles
per km^2 (default 25, a busy urban UTM layer) spread over a square whose
side grows with N, altitudes 30-150 m, 90 % UAVs (``l`` in {2, 5} 1/s,
``v_m`` 10-15 m/s) and 10 % non-cooperative obstacles, horizontal speeds up
to 15 m/s.  Policy ``recompute``: every candidate pair's radius comes from
:func:`utm.core.certify_pairs`; the uncertified proximity is 100 m, so the
k-d tree query radius is about 105 m.

Measured per N, median of ``--repeat`` cycles:

- ``ingest_s``: validating and applying one fresh state per vehicle;
- ``evaluate_s``: the cycle itself (tree, candidates, both directions, radii, states), wall time;
  ``evaluate_cpu_s`` the process CPU time of the same cycles (less sensitive to other load on
  the machine; numpy here is single-threaded, so CPU ~ wall on an idle machine);
- ``baseline_s``: the all-pairs approach of BlueSky's ``statebased.py``: N x N
  matrices of relative position and velocity, ``||e_o||`` for every directed
  pair, then the radius of the pairs under the largest threshold.  It needs
  several N x N float64 matrices (about 4 x 8 N^2 bytes at its peak), so it
  runs only for N <= ``--baseline-max`` (default 10,000: ~3.2 GB).

    .venv/bin/python bench/bench_monitor.py [--n 1000 3000 10000 100000] [--repeat 5]

Writes bench/results/monitor.json.

``--ingest``: sustained ingestion over real Zenoh on loopback instead.  A
publisher **process** (its own interpreter, so its encoding does not share
the monitor's GIL) sends ``--vehicles`` states at ``--rate`` Hz in
``StateBatch`` samples of ``--batch`` states (what a fleet gateway does),
for ``--seconds``; the monitor (its worker thread, 100 ms cycle) decodes,
ingests and evaluates everything.  Probe pairs jump between 5 m and 500 m
apart every second; the publisher process also subscribes to the alert keys
and measures **publish -> alert** latency per jump (publish time of the
batch that made the conflict start or end, to the receipt of its first
alert).  Writes bench/results/monitor_ingest.json.

``--ingest --record``: the same run twice in one invocation, first without
the audit recorder (the baseline), then with the MCAP recorder attached
exactly as ``utm serve`` attaches it (a :class:`utm.audit.monitor_tap.MonitorTap`
wrapping the monitor's clock and registry port, the recorder's writer
thread draining the monitor's feeds; ``RecorderConfig`` defaults: fsync,
Foxglove scene at 10 Hz) into a temporary directory on disk.  The file is
then read back with ``mcap.reader.make_reader`` and its messages counted by
kind.  Writes bench/results/monitor_ingest_recording.json.

    .venv/bin/python bench/bench_monitor.py --ingest --record [--seconds 15]

``--guards``: ingestion (validate and apply one state per vehicle) with the guards of key space v2 —
the ownership check of each state's key operator and the kinematic plausibility gate — against
ingestion without them (observations without operator, ``plausibility=False``), same fleet, same
states, engines stepped in turn; medians and their ratio.  N = ``--n`` (default 10,000 and 100,000).
Writes bench/results/monitor_guards.json.

    .venv/bin/python bench/bench_monitor.py --guards --repeat 15

``--thresholds``: the evaluation cycle under ``threshold="fixed"`` (``r_s + r_o``)
against ``threshold="held_age"`` (Theorem A' with both held ages, the
default; ``age_margin_s`` 0.1 s as the service sets it), same fleet and
same states, engines stepped in turn (the order rotated every repeat so
that none always runs on a warm cache), medians and their ratio.  A third
arm, ``fixed_unaligned``, is fixed without the ownship-time alignment
(which held_age does not need): the threshold's own cost.  N = ``--n`` (default 100,000 here).  Writes
bench/results/monitor_threshold.json.

    .venv/bin/python bench/bench_monitor.py --thresholds --repeat 15
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import machine, write_results  # bench/ is on sys.path when a script runs

from utm.core import certify_pairs
from utm.monitor import Airspace, MonitorConfig, MonitorEngine, Observations, RegistrySnapshot, VehicleParams

RESULTS = Path(__file__).parent / "results" / "monitor.json"
S = 1_000_000_000
T0 = 1_800_000_000 * S


def fleet(n: int, density_per_km2: float, seed: int = 1) -> tuple[RegistrySnapshot, np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n / density_per_km2) * 1000.0)
    is_uav = rng.random(n) < 0.9
    vehicles = []
    for k in range(n):
        link = {"T_s": 0.1, "tau_dm": 0.2, "theta_m": 0.05, "b_o": 1.0, "v_bo": 0.5}
        if is_uav[k]:
            vehicles.append(
                VehicleParams(
                    f"v{k}",
                    True,
                    radius=1.0,
                    l=float(rng.choice([2.0, 5.0])),
                    v_m=float(rng.uniform(10, 15)),
                    b=1.0,
                    v_b=0.5,
                    **link,
                )
            )
        else:
            vehicles.append(VehicleParams(f"v{k}", False, radius=5.0, v_o=10.0, **link))
    pos = np.column_stack([rng.uniform(-side / 2, side / 2, (n, 2)), rng.uniform(30, 150, n)])
    heading = rng.uniform(0, 2 * np.pi, n)
    speed = rng.uniform(0, 15, n)
    vel = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), np.zeros(n)])
    return RegistrySnapshot(tuple(vehicles)), pos, vel, side


def batch(ids: list[str], seq: int, pos: np.ndarray, vel: np.ndarray) -> Observations:
    n = len(ids)
    t = T0 + seq * S // 10
    return Observations(
        ids, np.full(n, seq, np.int64), np.full(n, t, np.int64), np.full(n, t + S // 20, np.int64), pos, vel
    )


def all_pairs_baseline(engine: MonitorEngine, max_threshold: float) -> tuple[float, int]:
    """BlueSky-style: N x N matrices, every directed pair, then radii of those under the threshold."""
    n = len(engine.tracks)
    p, v = engine.tracks.pos[:n], engine.tracks.vel[:n]
    params = engine.params
    t0 = time.perf_counter()
    has_l = params.is_uav[:n] & params.complete[:n]
    inv_l = np.where(has_l, 1.0 / np.where(has_l, params.values["l"][:n], 1.0), 0.0)
    e2 = np.zeros((n, n))
    for axis in range(3):
        d = p[:, axis][:, None] - p[:, axis][None, :]
        d += (v[:, axis][:, None] - v[:, axis][None, :]) * inv_l[:, None]
        e2 += d * d
        del d
    np.fill_diagonal(e2, np.inf)
    e2[~params.is_uav[:n], :] = np.inf  # non-cooperative obstacles are never ownships
    own, obs = np.nonzero(e2 < max_threshold * max_threshold)
    if own.size:
        certify_pairs(params.fleet(n), own, obs)
    return time.perf_counter() - t0, int(own.size)


def run(n: int, repeat: int, density: float, baseline_max: int) -> dict[str, object]:
    snap, pos, vel, side = fleet(n, density)
    half = side / 2 + 1000
    cfg = MonitorConfig(policy="recompute", min_dwell_s=0.0, airspace=Airspace((-half, half), (-half, half), (0, 1000)))
    engine = MonitorEngine(cfg, snap)
    ids = [v.vehicle_id for v in snap.vehicles]
    ingest, evaluate, evaluate_cpu, candidates, pairs = [], [], [], [], []
    # small N: more cycles, the median of a few ms is otherwise at the mercy of the machine's other load
    cycles = repeat if n > 10_000 else max(repeat, 25)
    for k in range(cycles + 1):
        p = pos + vel * 0.1 * k
        obs = batch(ids, k, p, vel)
        t0 = time.perf_counter()
        engine.ingest(obs)
        t1, c1 = time.perf_counter(), time.process_time()
        res = engine.evaluate(T0 + k * S // 10 + S // 10)
        t2, c2 = time.perf_counter(), time.process_time()
        if k:  # the first cycle builds the tables
            ingest.append(t1 - t0)
            evaluate.append(t2 - t1)
            evaluate_cpu.append(c2 - c1)
            candidates.append(res.candidates)
            pairs.append(res.directed_pairs)
    out: dict[str, object] = {
        "n": n,
        "side_km": side / 1000,
        "ingest_s": float(np.median(ingest)),
        "evaluate_s": float(np.median(evaluate)),
        "evaluate_max_s": float(np.max(evaluate)),
        "evaluate_cpu_s": float(np.median(evaluate_cpu)),
        "candidates": int(np.median(candidates)),
        "directed_pairs": int(np.median(pairs)),
        "query_radius_m": res.query_radius_m,
    }
    if n <= baseline_max:
        times = []
        for _ in range(max(1, min(repeat, 3))):
            dt, hits = all_pairs_baseline(engine, res.query_radius_m)
            times.append(dt)
        out["baseline_s"] = float(np.median(times))
        out["baseline_pairs_under_threshold"] = hits
        out["speedup"] = out["baseline_s"] / out["evaluate_s"]  # type: ignore[operator]
    else:
        out["baseline_s"] = None
        out["baseline_note"] = f"not run: N x N float64 matrices need ~{4 * 8 * n * n / 1e9:.0f} GB"
    return out


def run_thresholds(n: int, repeat: int, density: float) -> dict[str, Any]:
    """Same-run comparison of the evaluation cycle, threshold fixed vs held_age, alternating."""
    snap, pos, vel, side = fleet(n, density)
    half = side / 2 + 1000
    air = Airspace((-half, half), (-half, half), (0, 1000))

    def config(mode: str, align: bool = True) -> MonitorConfig:
        return MonitorConfig(
            policy="recompute",
            min_dwell_s=0.0,
            airspace=air,
            threshold=mode,  # type: ignore[arg-type]
            age_margin_s=0.1,
            align_ownship_time=align,
        )

    # fixed is today's default (ownship-time alignment on); fixed_unaligned isolates the threshold's own cost
    engines = {
        "fixed": MonitorEngine(config("fixed"), snap),
        "held_age": MonitorEngine(config("held_age"), snap),
        "fixed_unaligned": MonitorEngine(config("fixed", align=False), snap),
    }
    ids = [v.vehicle_id for v in snap.vehicles]
    wall: dict[str, list[float]] = {m: [] for m in engines}
    cpu: dict[str, list[float]] = {m: [] for m in engines}
    sizes: dict[str, dict[str, Any]] = {}
    for k in range(repeat + 1):
        obs = batch(ids, k, pos + vel * 0.1 * k, vel)
        names = list(engines)
        order = names[k % 3 :] + names[: k % 3]  # each engine first, second and third in turn
        for mode in order:
            eng = engines[mode]
            eng.ingest(obs)
            t1, c1 = time.perf_counter(), time.process_time()
            res = eng.evaluate(T0 + k * S // 10 + S // 10)
            t2, c2 = time.perf_counter(), time.process_time()
            if k:  # the first cycle builds the tables
                wall[mode].append(t2 - t1)
                cpu[mode].append(c2 - c1)
                sizes[mode] = {
                    "candidates": res.candidates,
                    "directed_pairs": res.directed_pairs,
                    "query_radius_m": res.query_radius_m,
                    "alerts_last_cycle": len(res.alerts),
                    "open_conflicts": len(eng.states),
                }
    med = {m: float(np.median(wall[m])) for m in engines}
    med_cpu = {m: float(np.median(cpu[m])) for m in engines}
    return {
        "n": n,
        "side_km": side / 1000,
        "repeat": repeat,
        "policy": "recompute",
        "evaluate_s_median": med,
        "evaluate_cpu_s_median": med_cpu,
        "evaluate_s_all": wall,
        "ratio_held_age_over_fixed": med["held_age"] / med["fixed"],
        "ratio_cpu_held_age_over_fixed": med_cpu["held_age"] / med_cpu["fixed"],
        "ratio_held_age_over_fixed_unaligned": med["held_age"] / med["fixed_unaligned"],
        "sizes": sizes,
    }


def run_guards(n: int, repeat: int, density: float) -> dict[str, Any]:
    """Same-run comparison of ingestion with and without the v2 guards (ownership check, plausibility gate).

    ``unguarded`` is ingestion as it was before key space v2: observations without the key's operator
    (no ownership check) and ``plausibility=False``.  ``guarded`` is today's: every state carries its
    key's operator, checked against the registry's, and passes the kinematic gate.  Same fleet, same
    states, engines stepped in turn (order alternated every repeat), medians of the ingest time.
    """
    import dataclasses

    snap, pos, vel, side = fleet(n, density)
    owned = RegistrySnapshot(
        tuple(dataclasses.replace(v, operator_id=f"op{k % 20}") for k, v in enumerate(snap.vehicles))
    )
    half = side / 2 + 1000
    air = Airspace((-half, half), (-half, half), (0, 1000))
    engines = {
        "unguarded": MonitorEngine(MonitorConfig(policy="recompute", airspace=air, plausibility=False), snap),
        "guarded": MonitorEngine(MonitorConfig(policy="recompute", airspace=air), owned),
    }
    from utm.monitor.ingest import OperatorColumn

    ids = [v.vehicle_id for v in snap.vehicles]
    # as the decoder builds it: distinct operators and an index per state
    ops = OperatorColumn([f"op{j}" for j in range(20)], np.arange(n, dtype=np.intp) % 20)
    wall: dict[str, list[float]] = {m: [] for m in engines}
    for k in range(repeat + 1):
        plain = batch(ids, k, pos + vel * 0.1 * k, vel)
        keyed = dataclasses.replace(plain, operator=ops)
        order = list(engines) if k % 2 == 0 else list(engines)[::-1]
        for mode in order:
            obs = keyed if mode == "guarded" else plain
            t0 = time.perf_counter()
            res = engines[mode].ingest(obs)
            dt = time.perf_counter() - t0
            if k:  # the first cycle creates the tracks
                wall[mode].append(dt)
                assert res.accepted.size == n, (mode, res.counts)
    med = {m: float(np.median(wall[m])) for m in engines}
    return {
        "n": n,
        "repeat": repeat,
        "ingest_s_median": med,
        "ingest_s_all": wall,
        "states_per_s": {m: n / med[m] for m in engines},
        "ratio_guarded_over_unguarded": med["guarded"] / med["unguarded"],
        "rejections": {m: dict(e.counters) for m, e in engines.items()},
    }


def _publisher(endpoint: str, n: int, batch: int, rate: float, seconds: float, probes: int, out: Any) -> None:
    """Runs in its own process: publish batches at ``rate`` Hz and time the probes' alerts."""
    import threading

    from utm.transport import ZenohBus, build_config, open_session, wait_for_subscribers
    from utm.wire import StateBatch, VehicleState, decode_alert, encode, keys
    from utm.wire.geodesy import EnuFrame

    frame = EnuFrame(*FRAME)
    rng = np.random.default_rng(2)
    side = float(np.sqrt(n / 25.0) * 1000.0)
    pos = np.column_stack([rng.uniform(-side / 2, side / 2, (n, 2)), rng.uniform(30, 150, n)])
    # probe pairs on a line far outside the swarm: vehicle 2p at x_p, 2p+1 jumps between +500 m and +5 m
    px = side + 1000.0 + 1000.0 * np.arange(probes)
    ids = [f"v{k}" for k in range(n)] + [f"p{k}" for k in range(2 * probes)]
    lat, lon, alt = frame.to_geodetic(pos)
    # Swarm vehicles hover (positions fixed): what is measured is the cost of receiving,
    # decoding, validating and evaluating every state, which does not depend on motion.
    templates, sizes = [], []
    for g in range((n + batch - 1) // batch):
        lo, hi = g * batch, min(n, (g + 1) * batch)
        states = [
            VehicleState(ids[k], 987654321, 1111111111111111111, float(lat[k]), float(lon[k]), float(alt[k]), 0, 0, 0)
            for k in range(lo, hi)
        ]
        templates.append(encode(StateBatch(f"gw{g}", states), validate=False))
        sizes.append(hi - lo)
    toggles: dict[str, list[tuple[int, bool]]] = {}
    latencies: list[float] = []
    lock = threading.Lock()
    with open_session(build_config(connect=[endpoint])) as session:
        bus = ZenohBus(session)
        gateways = [bus.publisher(keys.batch_key(AIR_BENCH, "op", f"gw{g}")) for g in range((n + batch - 1) // batch)]
        probe_pub = bus.publisher(keys.batch_key(AIR_BENCH, "op", "probes"))
        for pub in [*gateways, probe_pub]:
            wait_for_subscribers(pub, 10.0)
        sub = bus.subscribe(keys.alerts_all(AIR_BENCH))

        def watch() -> None:
            seen: set[tuple[str, int]] = set()
            while not stop.is_set():
                s_ = sub.get(timeout=0.2)
                if s_ is None:
                    continue
                a = decode_alert(s_.payload)
                if not a.ownship_id.startswith("p") or a.kind not in ("violation", "clear"):
                    continue
                pair = min(a.ownship_id, a.obstacle_id or "")
                with lock:
                    hist = toggles.get(pair, [])
                    want = a.kind == "violation"
                    for k in range(len(hist) - 1, -1, -1):
                        t_ns, close = hist[k]
                        if close == want:
                            if (pair, k) not in seen:
                                seen.add((pair, k))
                                latencies.append((s_.received_at_ns - t_ns) / 1e9)
                            break

        stop = threading.Event()
        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        period = 1.0 / rate
        start = time.monotonic()
        tick = 0
        sent = 0
        encode_s = 0.0
        while time.monotonic() - start < seconds:
            t_ns = time.time_ns()
            c0 = time.perf_counter()
            for g, pub in enumerate(gateways):
                # seq and send time spliced into a pre-encoded batch: the publisher's own cost stays small
                payload = (
                    templates[g]
                    .replace(b"987654321", str(tick).encode())
                    .replace(b"1111111111111111111", str(t_ns).encode())
                )
                pub.put(payload)
                sent += sizes[g]
            pstates = []
            for q in range(probes):
                close = ((tick // int(rate)) + q) % 2 == 1
                x2 = px[q] + (5.0 if close else 500.0)
                for j, x in ((2 * q, px[q]), (2 * q + 1, x2)):
                    la, lo_, al = frame.to_geodetic(np.array([[x, 0.0, 100.0]]))
                    pstates.append(
                        VehicleState(f"p{j}", tick, t_ns, float(la[0]), float(lo_[0]), float(al[0]), 0, 0, 0)
                    )
                pair = f"p{2 * q}"
                with lock:
                    hist = toggles.setdefault(pair, [])
                    if not hist or hist[-1][1] != close:
                        hist.append((t_ns, close))
            probe_pub.put(encode(StateBatch("probes", pstates), validate=False))
            encode_s += time.perf_counter() - c0
            tick += 1
            delay = start + tick * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        elapsed = time.monotonic() - start
        time.sleep(1.0)
        stop.set()
        watcher.join(timeout=2)
        sub.close()
    out.put(
        {
            "sent": sent,
            "elapsed_s": elapsed,
            "ticks": tick,
            "publisher_busy_s": encode_s,
            "latencies_s": latencies,
            "alert_drops": sub.dropped,
        }
    )


AIR_BENCH = "bench"
FRAME = (47.0, 8.0, 400.0)


def run_ingest(
    vehicles: int, batch: int, rate: float, seconds: float, probes: int, record_dir: Path | None = None
) -> dict[str, Any]:
    """One sustained-ingestion run; with ``record_dir``, the audit recorder records it there as in ``utm serve``."""
    import multiprocessing as mp

    from utm.audit.monitor_tap import MonitorTap
    from utm.audit.recorder import Recorder, RecorderConfig
    from utm.loopback import free_port
    from utm.monitor.registry_source import RegistryPort, StaticRegistry
    from utm.monitor.service import Monitor, ServiceConfig
    from utm.transport import ZenohBus, build_config, open_session
    from utm.wire.geodesy import EnuFrame

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    params = {"T_s": 1.0 / rate, "tau_dm": 0.5, "theta_m": 0.05, "b_o": 1.0, "v_bo": 0.5}
    uavs = [f"v{k}" for k in range(vehicles)] + [f"p{k}" for k in range(2 * probes)]
    snap = RegistrySnapshot(
        tuple(VehicleParams(v, True, radius=1.0, l=5.0, v_m=10.0, b=1.0, v_b=0.5, **params) for v in uavs)
    )
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    with open_session(build_config(listen=[endpoint])) as session:
        cfg = MonitorConfig(policy="recompute", min_dwell_s=0.0, airspace=Airspace(max_range_m=None))
        scfg = ServiceConfig(AIR_BENCH, EnuFrame(*FRAME), period_s=0.1, state_file=None, link_record_s=1e9)
        registry: RegistryPort = StaticRegistry(snap)
        clock = time.time_ns
        tap = recorder = None
        if record_dir is not None:  # utm.audit.component: the recorder starts before the monitor is built
            tap = MonitorTap(AIR_BENCH)
            recorder = Recorder(
                RecorderConfig(record_dir, AIR_BENCH, frame=EnuFrame(*FRAME)),
                snapshot=tap.snapshot,
                metadata=tap.metadata(cfg, scfg),
            )
            tap.bind(recorder)
            recorder.start()
            rec_wall0 = time.monotonic()
            registry, clock = tap.registry(registry), tap.clock(time.time_ns)  # utm.monitor.api._running_monitor
        monitor = Monitor(MonitorEngine(cfg), ZenohBus(session), registry, scfg, clock_ns=clock)
        if tap is not None:
            tap.attach(monitor)
        monitor.start()
        cpu0, wall0 = time.process_time(), time.monotonic()
        proc = ctx.Process(target=_publisher, args=(endpoint, vehicles, batch, rate, seconds, probes, results))
        proc.start()
        res = results.get(timeout=seconds + 120)
        monitor_cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
        proc.join(timeout=30)
        monitor.stop()
        if recorder is not None:  # stopped after the monitor, as the service's components are
            stats = recorder.stop()
            rec_wall = time.monotonic() - rec_wall0
    lat = np.asarray(res.pop("latencies_s"))
    cycle = [smp for fam in monitor.cycle_seconds.collect() for smp in fam.samples]
    cycle_sum = next(smp.value for smp in cycle if smp.name.endswith("_sum"))
    cycle_n = next(smp.value for smp in cycle if smp.name.endswith("_count"))
    cumulative = [(float(smp.labels["le"]), smp.value) for smp in cycle if smp.name.endswith("_bucket")]
    c = monitor.engine.counters
    row = {
        "vehicles": vehicles,
        "batch": batch,
        "rate_hz": rate,
        "seconds": seconds,
        "probe_pairs": probes,
        "published_states": res["sent"],
        "published_states_per_s": res["sent"] / res["elapsed_s"],
        "accepted_states": int(c["accepted"]),
        "accepted_states_per_s": int(c["accepted"]) / res["elapsed_s"],
        "rejections": {k: int(v) for k, v in c.items() if k not in ("accepted", "cycles", "alerts")},
        "subscriber_dropped": sum(s.dropped for s in monitor._subs),
        "cycles": int(c["cycles"]),
        "cycle_mean_s": cycle_sum / max(cycle_n, 1),
        "cycle_histogram_s": {  # cycles per bucket (not cumulative), as before prometheus-client
            f"le_{le:g}": int(x - (cumulative[k - 1][1] if k else 0.0)) for k, (le, x) in enumerate(cumulative)
        },
        "publisher_busy_fraction": res["publisher_busy_s"] / res["elapsed_s"],
        "monitor_process_cpu_cores": monitor_cpu,
        "monitor_worker_cpu_s_by_stage": {k: round(v, 4) for k, v in sorted(monitor.stage_cpu.items())},
        "latency_samples": int(lat.size),
        "latency_p50_s": float(np.percentile(lat, 50)) if lat.size else None,
        "latency_p99_s": float(np.percentile(lat, 99)) if lat.size else None,
        "latency_max_s": float(lat.max()) if lat.size else None,
        "load_average": list(os.getloadavg()),
    }
    if recorder is not None and tap is not None:
        gateways = (vehicles + batch - 1) // batch
        sizes = [f.stat().st_size for f in stats.files]
        read = _read_recording(stats.files)
        row["recorder"] = {
            "config": "RecorderConfig defaults (fsync, flush 1 s, zstd chunks of 1 MiB, Foxglove scene 10 Hz)",
            "files": len(stats.files),
            "failed": stats.failed,
            "messages_written": stats.written,
            "dropped": stats.dropped,
            "feed_dropped": tap.dropped(),
            "bytes_written": sum(sizes),
            "bytes_per_state": sum(sizes) / max(read["states_in_batches"], 1),
            "written_messages_per_s": stats.written / rec_wall,
            "writer_cpu_s": recorder.writer_cpu_s,
            "recorder_wall_s": rec_wall,
            "writer_cpu_fraction_of_one_core": recorder.writer_cpu_s / rec_wall,
            "file": read,
            # what the file should hold: every batch the publisher sent, every state the monitor accepted
            "published_batch_samples": res["ticks"] * (gateways + 1),
            "batch_samples_match_published": read["by_kind"].get("batch", 0) == res["ticks"] * (gateways + 1),
            "states_match_accepted": read["states_in_batches"] == int(c["accepted"]),
            "note": "messages_written counts what was handed to the recorder; the file also holds the recorder's "
            "own heartbeats (audit/recorder) and scenes (audit/scene, whose period stretches to keep them at 1 % "
            "of a core: a scene of 10,000 vehicles every few seconds)",
        }
    return row


def _read_recording(files: tuple[Path, ...]) -> dict[str, Any]:
    """Read the recorded files back (summary and every message): messages per topic kind, states in the batches."""
    import msgspec
    from mcap.reader import make_reader

    from utm.audit import topics
    from utm.audit.records import ClockRead
    from utm.wire import StateBatch

    by_kind: dict[str, int] = {}
    summary_count = 0
    states = clock_samples = clock_refused = 0
    batch_decoder = msgspec.json.Decoder(StateBatch)
    clock_decoder = msgspec.json.Decoder(ClockRead)
    for path in files:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None:
                summary_count += summary.statistics.message_count
            for _, channel, message in reader.iter_messages():
                kind = topics.kind_of(channel.topic) or "unknown"
                by_kind[kind] = by_kind.get(kind, 0) + 1
                if kind == "batch":
                    states += len(batch_decoder.decode(message.data).states)
                elif kind == "audit/clock":
                    marker = clock_decoder.decode(message.data)
                    clock_samples += marker.samples
                    clock_refused += marker.samples_dropped
    return {
        "by_kind": dict(sorted(by_kind.items())),
        "messages_read": sum(by_kind.values()),
        "summary_message_count": summary_count,
        "states_in_batches": states,
        "clock_markers_samples": clock_samples,
        "clock_markers_samples_dropped": clock_refused,
    }


def run_recording(args: argparse.Namespace) -> None:
    """The baseline run, then the same run with the recorder; both side by side in one results file."""
    import tempfile

    load_before = list(os.getloadavg())
    shape = (args.vehicles, args.batch, args.rate, args.seconds, args.probes)
    without = run_ingest(*shape)
    print(json.dumps(without, indent=2))
    with tempfile.TemporaryDirectory(prefix="utm-bench-rec-") as tmp:
        with_rec = run_ingest(*shape, record_dir=Path(tmp))
    print(json.dumps(with_rec, indent=2))
    rec = with_rec["recorder"]
    doc = {
        "benchmark": "sustained ingestion over Zenoh with and without the MCAP audit recorder (as in utm serve)",
        "command": "python bench/bench_monitor.py --ingest --record "
        f"--vehicles {args.vehicles} --batch {args.batch} --rate {args.rate:g} --seconds {args.seconds:g}",
        "targets": {"writer_cpu_fraction_of_one_core_at_100000_states_per_s": 0.10, "dropped": 0},
        "machine": machine(load_before),
        "comparison": {
            "accepted_states_per_s": [without["accepted_states_per_s"], with_rec["accepted_states_per_s"]],
            "monitor_process_cpu_cores": [without["monitor_process_cpu_cores"], with_rec["monitor_process_cpu_cores"]],
            "monitor_process_cpu_cores_delta": with_rec["monitor_process_cpu_cores"]
            - without["monitor_process_cpu_cores"],
            "cycle_mean_s": [without["cycle_mean_s"], with_rec["cycle_mean_s"]],
            "latency_p99_s": [without["latency_p99_s"], with_rec["latency_p99_s"]],
            "writer_cpu_fraction_of_one_core": rec["writer_cpu_fraction_of_one_core"],
            "dropped": rec["dropped"],
            "bytes_per_state": rec["bytes_per_state"],
            "order": "[without recorder, with recorder]",
        },
        "without_recorder": without,
        "with_recorder": with_rec,
    }
    write_results(RESULTS.with_name("monitor_ingest_recording.json") if args.out == RESULTS else args.out, doc)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ingest", action="store_true", help="sustained ingestion over Zenoh instead")
    parser.add_argument("--record", action="store_true", help="with --ingest: also a run with the audit recorder")
    parser.add_argument("--thresholds", action="store_true", help="threshold fixed vs held_age, same run")
    parser.add_argument(
        "--guards", action="store_true", help="ingestion with vs without ownership check and plausibility gate"
    )
    parser.add_argument("--vehicles", type=int, default=10_000)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--probes", type=int, default=20)
    parser.add_argument("--n", type=int, nargs="+", default=None, help="default 1000 3000 10000 100000")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--density", type=float, default=25.0, help="vehicles per km^2")
    parser.add_argument("--baseline-max", type=int, default=10000)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.record and not args.ingest:
        parser.error("--record needs --ingest")
    if args.ingest and args.record:
        run_recording(args)
        return
    if args.guards:
        load_before = list(os.getloadavg())
        rows_g = [run_guards(n, args.repeat, args.density) for n in (args.n or [10_000, 100_000])]
        for r in rows_g:
            m = r["ingest_s_median"]
            print(
                f"N={r['n']:>7}: ingest unguarded {m['unguarded'] * 1000:8.2f} ms  "
                f"guarded {m['guarded'] * 1000:8.2f} ms  ratio {r['ratio_guarded_over_unguarded']:.3f}"
            )
        doc_g = {
            "benchmark": "monitor ingestion with the v2 guards (ownership, plausibility) vs without, same run",
            "command": f"python bench/bench_monitor.py --guards --repeat {args.repeat}"
            + (f" --n {' '.join(map(str, args.n))}" if args.n else ""),
            "density_per_km2": args.density,
            "machine": machine(load_before),
            "results": rows_g,
        }
        write_results(RESULTS.with_name("monitor_guards.json") if args.out == RESULTS else args.out, doc_g)
        return
    if args.thresholds:
        load_before = list(os.getloadavg())
        rows_t = [run_thresholds(n, args.repeat, args.density) for n in (args.n or [100_000])]
        for r in rows_t:
            m = r["evaluate_s_median"]
            print(
                f"N={r['n']:>7}: fixed {m['fixed'] * 1000:8.2f} ms  held_age {m['held_age'] * 1000:8.2f} ms  "
                f"fixed_unaligned {m['fixed_unaligned'] * 1000:8.2f} ms  "
                f"ratio {r['ratio_held_age_over_fixed']:.3f} (cpu {r['ratio_cpu_held_age_over_fixed']:.3f}), "
                f"vs unaligned {r['ratio_held_age_over_fixed_unaligned']:.3f}"
            )
        doc_t = {
            "benchmark": "monitor evaluation cycle: threshold fixed (r_s + r_o) vs held_age (Theorem A'), same run",
            "command": f"python bench/bench_monitor.py --thresholds --repeat {args.repeat}",
            "density_per_km2": args.density,
            "targets": {"ratio_held_age_over_fixed_at_100000": 1.1},
            "machine": machine(load_before),
            "results": rows_t,
        }
        write_results(RESULTS.with_name("monitor_threshold.json") if args.out == RESULTS else args.out, doc_t)
        return
    if args.ingest:
        row = run_ingest(args.vehicles, args.batch, args.rate, args.seconds, args.probes)
        print(json.dumps(row, indent=2))
        out = RESULTS.with_name("monitor_ingest.json") if args.out == RESULTS else args.out
        out.write_text(
            json.dumps({"benchmark": "sustained ingestion over Zenoh, publish -> alert", **row}, indent=2) + "\n"
        )
        print(f"wrote {out}")
        return
    load_before = list(os.getloadavg())
    rows = []
    for n in args.n or [1000, 3000, 10000, 100000]:
        row = run(n, args.repeat, args.density, args.baseline_max)
        rows.append(row)
        base = f"{row['baseline_s']:.4f} s, x{row['speedup']:.0f}" if row.get("baseline_s") else "not run"
        print(
            f"N={n:>7}: evaluate {row['evaluate_s'] * 1000:8.2f} ms  ingest {row['ingest_s'] * 1000:7.2f} ms  "
            f"candidates {row['candidates']:>7}  baseline {base}"
        )
    doc = {
        "benchmark": "monitor evaluation cycle vs all-pairs numpy (BlueSky statebased.py style)",
        "density_per_km2": args.density,
        "policy": "recompute",
        "repeat": args.repeat,
        "targets": {"evaluate_s_at_100000": 0.25, "speedup_at_3000": 30},
        "machine": machine(load_before),
        "results": rows,
    }
    write_results(args.out, doc)


if __name__ == "__main__":
    main()
