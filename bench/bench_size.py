"""Benchmark: how many simulated vehicles monitor workers hold on this machine at 1 Hz, and what limits them.

For each size ``N`` of ``--vehicles`` (steps, smallest first) a fresh cluster
starts, each part its own process on 127.0.0.1: a ``utm router`` and
``--workers`` monitor workers (``utm monitor --worker wK --metrics-port``).
This script is the traffic: ``N`` unregistered vehicles on straight lines at
5-25 m/s, uniform over a disk whose radius keeps ``--density`` vehicles per
km², each broadcasting once every ``--every`` s (1 = 1 Hz), put as one v3
batch per H3 tile (as ``utm sim run --tiled`` does).  The monitors judge them
by an uncertified proximity of ``--proximity`` m (5 by default: almost no pair
is an alert, so the figures are ingestion and evaluation, as in
``bench_tiles.py``).

A step publishes ``--warmup`` s (every vehicle gets a track), then measures
``--seconds`` s of publishing between two scrapes of every worker's ``/metrics``,
the second once the workers have ingested their backlog (``drain_s``):

- states/s: the target ``N / every``, what this script managed to publish
  (it shares the cores), what the workers accepted (their sum counts the
  halo twice: ``duplication``), subscriber drops;
- the workers' cycle (mean, slowest worker), tracks held, resident memory
  before any traffic and at the end (``rss_per_track_bytes``), CPU per
  stage of the cycle (decode, ingest, evaluate, links, publish) and outside
  it (Zenoh's threads, HTTP): the profile that says where the time goes;
- the router's and this publisher's CPU (``/proc``: Linux), bytes and samples put.

Per-core figures for ``docs/scaling.md``: ``cpu_us_per_state`` (a worker's
CPU outside evaluation, per accepted state), ``evaluate_us_per_track_cycle``
(evaluation CPU per active track per cycle), ``router_us_per_sample`` and
``router_ns_per_byte``.  ``keeps_up`` is the cluster's verdict: no drop,
every published state accepted, the slowest worker's mean cycle no longer
than the broadcast interval, and every worker still seeing all of them live; ``publisher_on_time`` says whether the
load generator (not the cluster) kept the target rate, and ``held_at_rate``
(what ``largest_kept_up`` counts) both: a publisher held back by the
workers (Zenoh's ``BLOCK`` congestion control) makes a step that keeps up
with what was published but not with the target.  The steps stop after
the first that does not keep up or when the workers' memory passes
``--max-rss-gb``.

The machine is shared: each step records the load average; compare steps of
one run, not runs.

    .venv/bin/python bench/bench_size.py [--vehicles 100000 250000 500000 1000000] [--workers 2] [--every 1]

Writes bench/results/size.json (``--out`` for another name).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import gc
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import machine, write_results  # bench/ is on sys.path when a script runs
from bench_tiles import Cluster, Traffic, free_port, monitor_env, put_tiled, registry_url, rejected, scrape, settle

from utm.transport import build_config, open_session

RESULTS = Path(__file__).parent / "results" / "size.json"
STAGES = ("decode", "ingest", "evaluate", "links", "publish")


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a running process (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _rss_bytes(pid: int) -> int:
    """Resident memory of a running process (Linux ``/proc``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise ValueError(f"no VmRSS for {pid}")


def publish(session: Any, airspace: str, traffic: Traffic, every: int, t0: float, k0: int, seconds: float) -> dict:
    """Put ticks ``k0, k0 + 1, ...`` (one per second, 1/every of the vehicles each) until ``seconds`` have passed."""
    published = samples = size = late = 0
    cpu0 = time.process_time()
    start = time.monotonic()
    k = k0
    while time.monotonic() - start < seconds:
        part = slice(k % every, None, every)
        states = traffic.states(float(k), k // every, time.time_ns(), part)
        n_samples, n_bytes = put_tiled(session, airspace, states)
        published += len(states)
        samples += n_samples
        size += n_bytes
        k += 1
        wait = t0 + k - time.monotonic()
        late += wait < 0
        time.sleep(max(0.0, wait))
    elapsed = time.monotonic() - start
    return {
        "ticks": k - k0,
        "next_tick": k,
        "seconds": elapsed,
        "published": published,
        "samples": samples,
        "bytes": size,
        "late_ticks": late,
        "cpu_s": time.process_time() - cpu0,
    }


def run_step(n: int, args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    load = list(os.getloadavg())
    radius = math.sqrt(n / args.density / math.pi) * 1000.0
    traffic = Traffic(n, radius)
    env = monitor_env(tmp, radius, args.proximity, expiry=max(5.0, 3.0 * args.every))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    name = f"n{n}"
    airspace = f"bench{name}"
    cluster = Cluster(tmp)
    try:
        router = cluster.router(endpoint).pid
        budget = args.warmup + args.seconds + 300
        ports = cluster.monitors(name, args.workers, endpoint, registry_url(tmp), env, args.period, budget)
        time.sleep(2.0)  # subscriptions and the live set settle
        idle = [scrape(p) for p in ports]
        with open_session(build_config(connect=[endpoint], mode="client")) as session:
            time.sleep(1.0)  # this session learns the subscriptions before the first put
            t0 = time.monotonic()
            warm = publish(session, airspace, traffic, args.every, t0, 0, args.warmup)
            before = [scrape(p) for p in ports]
            r0 = _cpu_s(router)
            pub = publish(session, airspace, traffic, args.every, t0, warm["next_tick"], args.seconds)
            after, drain = settle(ports)
            r1 = _cpu_s(router)
        router_rss = _rss_bytes(router)
    finally:
        cluster.stop()
    d = [{k: a.get(k, 0.0) - b.get(k, 0.0) for k in a} for a, b in zip(after, before, strict=True)]
    secs = pub["seconds"]
    busy = secs + drain  # CPU is spent until the backlog is ingested
    cycles = [x["utm_monitor_cycle_seconds_sum"] / max(1.0, x["utm_monitor_cycle_seconds_count"]) for x in d]
    n_cycles = [x["utm_monitor_cycle_seconds_count"] for x in d]
    accepted = sum(x["utm_monitor_accepted_total"] for x in d)
    # what was published since the workers were idle against all they accepted by the end (the window's own
    # counts mix in the warm-up's backlog)
    accepted_all = sum(
        a["utm_monitor_accepted_total"] - i["utm_monitor_accepted_total"] for a, i in zip(after, idle, strict=True)
    )
    published_all = warm["published"] + pub["published"]
    cpu = sum(x["process_cpu_seconds_total"] for x in d)
    stage = {s: sum(x.get(f"utm_monitor_stage_cpu_seconds_total:{s}", 0.0) for x in d) for s in STAGES}
    stage["outside_cycle"] = cpu - sum(stage.values())
    tracks = [a["utm_monitor_tracks"] for a in after]
    active = [a["utm_monitor_active_tracks"] for a in after]
    rss_idle = [x["process_resident_memory_bytes"] for x in idle]
    rss = [a["process_resident_memory_bytes"] for a in after]
    dropped = sum(x.get("utm_monitor_subscriber_dropped_total", 0.0) for x in d)
    published = pub["published"]
    track_cycles = sum(a * c for a, c in zip(active, n_cycles, strict=True))
    keeps_up = {
        "no_drops": dropped == 0,
        "all_accepted": accepted_all >= published_all,
        "cycle_within_interval": max(cycles) <= args.every,
        # a worker whose session lapsed under load: its regions moved to the others and back
        "workers_stay_live": all(a.get("utm_monitor_workers_live") == args.workers for a in after),
    }
    step = {
        "vehicles": n,
        "radius_m": radius,
        "load_average_at_start": load,
        "load_average_at_end": list(os.getloadavg()),
        "seconds": secs,
        "drain_s": drain,  # after the last put, until the workers had ingested everything
        "target_states_per_s": n / args.every,
        "published_states_per_s": published / secs,
        "accepted_states_per_s": accepted / secs,
        "duplication": accepted_all / published_all if published_all else None,
        "dropped": dropped,
        "cycle_mean_per_worker_s": cycles,
        "cycle_slowest_worker_s": max(cycles),
        "cycles_per_worker": n_cycles,
        "regions_per_worker": [a.get("utm_monitor_worker_regions") for a in after],
        "halo_tiles_per_worker": [a.get("utm_monitor_worker_halo_tiles") for a in after],
        "live_seen_per_worker": [a.get("utm_monitor_workers_live") for a in after],
        "tracks_per_worker": tracks,
        "active_tracks_per_worker": active,
        "rejected": rejected(d),
        "interaction_exceeded": sum(x.get("utm_monitor_interaction_exceeded_total", 0.0) for x in d),
        "rss_idle_per_worker_bytes": rss_idle,
        "rss_per_worker_bytes": rss,
        "rss_per_track_bytes": (sum(rss) - sum(rss_idle)) / max(1.0, sum(tracks)),
        "workers_cpu_cores": cpu / busy,
        "workers_stage_cpu_cores": {k: v / busy for k, v in stage.items()},
        "cpu_us_per_state": (cpu - stage["evaluate"]) / accepted * 1e6 if accepted else None,
        "evaluate_us_per_track_cycle": stage["evaluate"] / track_cycles * 1e6 if track_cycles else None,
        "router_cpu_cores": (r1 - r0) / busy,
        "router_rss_bytes": router_rss,
        "router_us_per_sample": (r1 - r0) / pub["samples"] * 1e6 if pub["samples"] else None,
        "router_ns_per_byte": (r1 - r0) / pub["bytes"] * 1e9 if pub["bytes"] else None,
        "samples_per_s": pub["samples"] / secs,
        "bytes_per_s": pub["bytes"] / secs,
        "bytes_per_state": pub["bytes"] / published if published else None,
        "publisher_cpu_cores": pub["cpu_s"] / secs,
        "publisher_us_per_state": pub["cpu_s"] / published * 1e6 if published else None,
        "publisher_on_time": pub["late_ticks"] == 0 and published / secs >= 0.95 * n / args.every,
        "keeps_up_checks": keeps_up,
        "keeps_up": all(keeps_up.values()),
        # the cluster kept up *and* the traffic reached the target rate: N vehicles held at 1/every Hz
        "held_at_rate": all(keeps_up.values()) and published / secs >= 0.95 * n / args.every,
    }
    return step


def profile_cycles(n: int, args: argparse.Namespace, ticks: int = 3, top: int = 25) -> dict[str, Any]:
    """Where a cycle's CPU goes, in this process: the single monitor and one worker on the same ``n`` vehicles.

    Both hear the traffic through the in-memory bus (the single monitor v2 batches of 10,000 states, the worker one v3
    batch per tile, as in ``bench_tiles.py``) and run with a clock that moves one second per cycle, so every
    cycle has a tick (1/every of the vehicles) to ingest and is due for the link check; only the last cycle
    makes the link reports (every ``link_publish_s``) and their registry write (``link_record_s``), so the
    report round's cost is that cycle's link stage less the others'.  The
    worker owns the whole airspace (no other worker is live).  First both run ``ticks`` cycles each, alternating,
    measured by the worker thread's CPU per stage (``stage_cpu``); then the worker's cycles run again under
    cProfile (which slows them) for the top functions by own time.
    """
    import cProfile
    import pstats

    from utm.monitor.engine import MonitorEngine
    from utm.monitor.registry_source import StaticRegistry
    from utm.monitor.service import Monitor
    from utm.monitor.settings import MonitorSettings
    from utm.monitor.snapshot import RegistrySnapshot
    from utm.monitor.workers import TileScope, airspace_regions
    from utm.settings import Settings
    from utm.transport import InMemoryBus
    from utm.wire import StateBatch, encode, keys

    radius = math.sqrt(n / args.density / math.pi) * 1000.0
    os.environ.update(monitor_env(Path(tempfile.gettempdir()), radius, args.proximity, max(5.0, 3.0 * args.every)))
    settings = Settings().with_overrides(airspace="benchprofile")
    msettings = MonitorSettings().model_copy(update={"period_s": args.period})
    scfg = dataclasses.replace(msettings.service_config(settings), state_file=None)
    traffic = Traffic(n, radius)
    air = settings.airspace

    def build(tiled: bool) -> tuple[Monitor, list[int], Any]:
        now = [time.time_ns()]
        bus = InMemoryBus(clock_ns=lambda: now[0])
        scope = TileScope("w1", air, scfg.frame, airspace_regions(scfg.frame, radius + 5000), 200.0) if tiled else None
        mon = Monitor(
            MonitorEngine(msettings.engine_config()),
            bus,
            StaticRegistry(RegistrySnapshot(())),
            scfg,
            clock_ns=lambda: now[0],
            tiles=scope,
            interaction_distance_m=200.0 if tiled else None,
        )
        mon.start(thread=False)
        return mon, now, _MemoryPut(bus)

    arms = {"single": build(False), "worker": build(True)}

    def cycle(arm: str, k: int, reports: bool, prof: cProfile.Profile | None = None) -> dict[str, float]:
        """Tick ``k`` put on the bus, then one step (with the link reports and their registry write if
        ``reports``, else without); the step's CPU per stage."""
        mon, now, pub = arms[arm]
        part = slice(k % args.every, None, args.every)
        states = traffic.states(float(k), k // args.every, now[0], part)
        if arm == "worker":
            put_tiled(pub, air, states)
        else:
            for i in range(0, len(states), 10_000):  # one batch would pass the 64 MB payload limit at 300,000
                key = keys.batch_key(air, "op-bench", "fleet")
                pub.put(key, encode(StateBatch("fleet", states[i : i + 10_000]), validate=False))
        mon._due["publish"] = mon._due["record"] = 0 if reports else 2**62
        before = dict(mon.stage_cpu)
        if prof is not None:
            prof.enable()
        mon.step()
        if prof is not None:
            prof.disable()
        now[0] += 1_000_000_000
        return {s: mon.stage_cpu.get(s, 0.0) - before.get(s, 0.0) for s in STAGES}

    rss: dict[str, float] = {}
    for arm in arms:  # every vehicle gets a track, unmeasured; the resident memory that costs, arm by arm
        gc.collect()
        before = _rss_bytes(os.getpid())
        for k in range(args.every):
            cycle(arm, k, False)
        gc.collect()
        rss[arm] = (_rss_bytes(os.getpid()) - before) / len(arms[arm][0].engine.tracks)
    per_cycle: dict[str, list[dict[str, float]]] = {arm: [] for arm in arms}
    last = args.every + ticks - 1
    for k in range(args.every, last + 1):
        for arm in arms:
            per_cycle[arm].append(cycle(arm, k, k == last))
    prof = cProfile.Profile()
    for k in range(last + 1, last + 1 + ticks):
        cycle("worker", k, k == last + ticks, prof)
    stats = pstats.Stats(prof)
    table = stats.stats  # type: ignore[attr-defined]
    rows = [
        {"function": f"{Path(file).name}:{line}({func})", "calls": calls, "own_s": tt, "cumulative_s": ct}
        for (file, line, func), (_cc, calls, tt, ct, _callers) in sorted(
            table.items(), key=lambda kv: kv[1][2], reverse=True
        )[:top]
    ]
    states = ticks * n / args.every
    stage = {arm: {s: sum(c[s] for c in cs) for s in STAGES} for arm, cs in per_cycle.items()}
    figures = {}
    for arm, cs in per_cycle.items():
        tracks = len(arms[arm][0].engine.tracks)
        check = sum(c["links"] for c in cs[:-1]) / max(1, len(cs) - 1)  # the link check alone, once a cycle
        figures[arm] = {
            "decode_ingest_us_per_state": sum(c["decode"] + c["ingest"] for c in cs) / states * 1e6,
            "evaluate_us_per_track_cycle": sum(c["evaluate"] for c in cs) / (len(cs) * tracks) * 1e6,
            "link_check_us_per_track": check / tracks * 1e6,
            "link_reports_us_per_track": (cs[-1]["links"] - check) / tracks * 1e6,
        }
    return {
        "vehicles": n,
        "every_s": args.every,
        "cycles": ticks,
        "states_per_cycle": n / args.every,
        "stage_cpu_s": stage,
        "stage_cpu_s_per_cycle": per_cycle,
        "figures": figures,
        "worker_over_single_cpu": sum(stage["worker"].values()) / sum(stage["single"].values()),
        "tracks": {arm: len(mon.engine.tracks) for arm, (mon, _, _) in arms.items()},
        # resident memory grown while the arm took its first tracks in: tracks, link rings, ids, and what the
        # allocator kept of the tick's payloads (an upper bound on what a held track costs)
        "rss_per_track_bytes": rss,
        "profiled_s": sum(v[2] for v in table.values()),
        "worker_top_by_own_time": rows,
    }


def subscription_cost(counts: list[int], samples: int = 20_000) -> list[dict[str, Any]]:
    """A worker's Zenoh receive path against the number of tile subscriptions it holds, in this process.

    A listening session puts ``samples`` v3 batches of 12 states on one tile's key; a client session (the
    worker's side) has that tile's subscription plus ``k - 1`` others on nearby tiles (as a worker's halo:
    ``ZenohBus.subscribe`` into one shared queue, as ``Monitor`` does), and this thread drains the queue.
    Reported per ``k``: time to declare the subscriptions, and process CPU and wall time per sample delivered,
    put with ``session.put`` and with a declared publisher; then again with the ``k - 1`` others declared
    with Zenoh's own channel handler instead of a Python callback (``zenoh_handlers``: whether the cost is
    in Python or in Zenoh's dispatch); and ``dropped_by_scope``: the samples dropped by the worker's tile
    filter (:class:`utm.monitor.workers.ScopedQueue`) instead of queued, what a sample of a halo region's
    tile outside the halo costs a worker.
    """
    import h3
    import zenoh

    from utm.monitor.workers import ScopedQueue
    from utm.transport import ZenohBus
    from utm.wire import StateBatch, encode, keys
    from utm.wire.tiles import TILE_RES

    air = "benchsubs"
    traffic = Traffic(12, 100.0)
    payload = encode(StateBatch("fleet", traffic.states(0.0, 0, time.time_ns())), validate=False)
    home = h3.latlng_to_cell(47.0, 8.0, TILE_RES)
    key = keys.batch_key_v3(air, "op-bench", home, "fleet")
    block = zenoh.CongestionControl.BLOCK

    def measure(put: Any, queue: ScopedQueue) -> dict[str, float]:
        got, outside0 = 0, queue.outside
        cpu0, wall0 = time.process_time(), time.perf_counter()
        for _ in range(samples):
            put()
            got += len(queue.drain())
        deadline = time.monotonic() + 30
        while got + queue.outside - outside0 < samples and time.monotonic() < deadline:
            got += len(queue.drain())
            time.sleep(0.001)
        got += queue.outside - outside0  # dropped by the worker's tile filter (``dropped_by_scope``)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        return {"delivered": got, "cpu_us_per_sample": cpu / samples * 1e6, "wall_us_per_sample": wall / samples * 1e6}

    rows = []
    for k in counts:
        tiles = [home]
        ring = 1
        while len(tiles) < k:
            tiles += [str(t) for t in h3.grid_ring(home, ring)]
            ring += 1
        tiles = tiles[:k]
        row: dict[str, Any] = {"subscriptions": k}
        for handler in ("python_callbacks", "zenoh_handlers"):
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            with (
                open_session(build_config(listen=[endpoint], mode="peer")) as pub_session,
                open_session(build_config(connect=[endpoint], mode="client")) as sub_session,
            ):
                bus = ZenohBus(sub_session)
                queue = ScopedQueue(1_000_000, bool)  # keeps every (non-empty) key
                t0 = time.perf_counter()
                subs = [bus.subscribe(keys.inputs_in_tile(air, home), samples=queue).close]
                for t in tiles[1:]:
                    ke = keys.inputs_in_tile(air, t)
                    if handler == "python_callbacks":
                        subs.append(bus.subscribe(ke, samples=queue).close)
                    else:  # never matched: its channel never fills
                        subs.append(sub_session.declare_subscriber(ke).undeclare)
                declare_s = time.perf_counter() - t0
                time.sleep(1.0)  # the declarations reach the publishing session
                if handler == "python_callbacks":
                    row["declare_s"] = declare_s
                    publisher = pub_session.declare_publisher(key, congestion_control=block)
                    # session.put (what bench_tiles and this benchmark's traffic do) vs a declared publisher
                    # (what utm.transport.ZenohPublisher does): the key travels as a declared resource
                    row["session_put"] = measure(
                        functools.partial(pub_session.put, key, payload, congestion_control=block), queue
                    )
                    row["declared_publisher"] = measure(functools.partial(publisher.put, payload), queue)
                    publisher.undeclare()
                    # the same samples dropped by a worker's tile filter (a halo region's tile outside the halo)
                    queue.wants = lambda _key: False
                    row["dropped_by_scope"] = measure(
                        functools.partial(pub_session.put, key, payload, congestion_control=block), queue
                    )
                    queue.wants = bool
                else:
                    row["zenoh_handlers"] = measure(
                        functools.partial(pub_session.put, key, payload, congestion_control=block), queue
                    )
                for close in subs:
                    close()
        rows.append({**row, "load_average": list(os.getloadavg())})
        print(rows[-1], flush=True)
    return rows


def link_rows(n: int, postgres_url: str | None) -> list[dict[str, Any]]:
    """Rows/s of a worker's measured-link write (every ``link_record_s``) for ``n`` registered vehicles, on SQLite
    and, with ``postgres_url``, in a throw-away PostgreSQL schema; one writer.  ``SqlRegistry.record_links`` (one
    ``INSERT`` of the checked rows) against the baseline, ``record_measured_link`` once per report in one unit of
    work (what ``record_links`` did before), same run, same vehicles (the rows are append-only)."""
    import datetime as dt

    from bench_registry import postgres_engine, seed, sqlite_engine

    from utm.monitor.linkcheck import LinkReportRecord
    from utm.monitor.registry_source import SqlRegistry
    from utm.registry.db import session_factory, unit_of_work, upgrade_to_head
    from utm.registry.links import record_measured_link

    rows = []
    backends = [("sqlite", sqlite_engine())] + ([("postgresql", postgres_engine(postgres_url))] if postgres_url else [])
    for name, ctx in backends:
        with ctx as (engine, _):
            upgrade_to_head(engine)
            ids = seed(engine, n, "v")
            factory = session_factory(engine)
            now = time.time_ns()
            reports = [
                LinkReportRecord(vid, 10.0, 10, 1.0, 0.0, 0.05, 0.1, 0.2, False, 100, now, 0, None) for vid in ids
            ]

            def per_row(factory: Any = factory, reports: list[LinkReportRecord] = reports) -> int:
                with unit_of_work(factory) as s:
                    for r in reports:
                        record_measured_link(
                            s,
                            vehicle_id=r.vehicle_id,
                            source="monitor",
                            observed_at=dt.datetime.fromtimestamp(r.measured_at_ns / 1e9, tz=dt.UTC),
                            samples=r.samples,
                            loss_rate=r.loss_rate,
                            delay_p50=r.delay_p50_s,
                            delay_p99=r.delay_p99_s,
                            delay_max=r.delay_max_s,
                            interval_mean=r.interval_mean_s,
                            measured_by="monitor",
                            delay_basis="send_time",
                            loss_basis="wire_seq",
                        )
                return len(reports)

            def bulk(factory: Any = factory, reports: list[LinkReportRecord] = reports) -> int:
                return SqlRegistry(factory).record_links(reports, "monitor")

            row: dict[str, Any] = {"backend": name, "vehicles": n}
            for how, write in (("per_row", per_row), ("record_links", bulk)):
                cpu0, wall0 = time.process_time(), time.perf_counter()
                written = write()
                cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
                row[how] = {
                    "written": written,
                    "seconds": wall,
                    "rows_per_s": written / wall,
                    "client_cpu_us_per_row": cpu / written * 1e6,
                }
            row["speedup"] = row["per_row"]["seconds"] / row["record_links"]["seconds"]
        rows.append({**row, "load_average": list(os.getloadavg())})
        print(rows[-1], flush=True)
    return rows


class _MemoryPut:
    """``session.put`` for :func:`put_tiled` over an :class:`~utm.transport.InMemoryBus`."""

    def __init__(self, bus: Any) -> None:
        self.bus = bus
        self._pubs: dict[str, Any] = {}

    def put(self, key: str, payload: bytes, **_: Any) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.bus.publisher(key)
        pub.put(payload)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[100_000, 250_000, 500_000, 1_000_000])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--every", type=int, default=1, help="seconds between two broadcasts of a vehicle (1 = 1 Hz)")
    parser.add_argument("--density", type=float, default=25.0, help="vehicles per km² (sets the disk's radius)")
    parser.add_argument("--warmup", type=float, default=5.0, help="seconds published before measuring")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds measured per step")
    parser.add_argument("--period", type=float, default=0.1)
    parser.add_argument("--proximity", type=float, default=5.0, help="uncertified proximity (m) of the monitors")
    parser.add_argument("--max-rss-gb", type=float, default=12.0, help="no larger step once the workers hold this")
    parser.add_argument("--all", action="store_true", help="run every step even after one that does not keep up")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--profile", type=int, metavar="N", help="only the CPU per stage of a cycle in this process at N vehicles"
    )
    parser.add_argument(
        "--subscriptions", type=int, nargs="+", metavar="K", help="only the receive path's cost with K subscriptions"
    )
    parser.add_argument("--link-rows", type=int, metavar="N", help="only the measured-link write of N vehicles")
    parser.add_argument(
        "--postgres-url", default=os.environ.get("UTM_TEST_POSTGRES_URL"), help="with --link-rows (a schema is made)"
    )
    args = parser.parse_args()
    if args.every < 1 or args.workers < 1:
        parser.error("--every and --workers must be >= 1")
    if args.subscriptions:
        load = list(os.getloadavg())
        rows = subscription_cost(args.subscriptions)
        doc = {"benchmark": "a worker session's receive path vs its tile subscriptions", "rows": rows}
        write_results(args.out.with_name(args.out.stem + "_subscriptions.json"), {**doc, "machine": machine(load)})
        return
    if args.link_rows:
        load = list(os.getloadavg())
        rows = link_rows(args.link_rows, args.postgres_url)
        doc = {"benchmark": "a worker's measured-link write to the registry (record_links)", "rows": rows}
        write_results(args.out.with_name(args.out.stem + "_link_rows.json"), {**doc, "machine": machine(load)})
        return
    if args.profile:
        load = list(os.getloadavg())
        prof = profile_cycles(args.profile, args)
        for row in prof["worker_top_by_own_time"]:
            print(f"{row['own_s']:8.3f} {row['cumulative_s']:8.3f} {row['calls']:9d}  {row['function']}")
        print({k: v for k, v in prof.items() if k != "worker_top_by_own_time"})
        write_results(args.out.with_name(args.out.stem + "_profile.json"), {**prof, "machine": machine(load)})
        return
    load = list(os.getloadavg())
    steps: list[dict[str, Any]] = []
    for n in sorted(args.vehicles):
        print(f"step {n} vehicles ...", flush=True)
        with tempfile.TemporaryDirectory(prefix="utm-bench-size-") as tmpdir:
            step = run_step(n, args, Path(tmpdir))
        print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in step.items()}, flush=True)
        steps.append(step)
        if not step["keeps_up"] and not args.all:
            print("stopping: this step did not keep up", flush=True)
            break
        if sum(step["rss_per_worker_bytes"]) > args.max_rss_gb * 2**30:
            print(f"stopping: the workers hold more than {args.max_rss_gb} GB", flush=True)
            break
    kept = [s["vehicles"] for s in steps if s["held_at_rate"]]
    doc = {
        "benchmark": "vehicles held by monitor workers at 1/every Hz, per step, until one does not keep up",
        "workers": args.workers,
        "every_s": args.every,
        "density_per_km2": args.density,
        "warmup_s": args.warmup,
        "seconds": args.seconds,
        "period_s": args.period,
        "uncertified_proximity_m": args.proximity,
        "largest_kept_up": max(kept) if kept else None,
        "steps": steps,
        "machine": machine(load),
    }
    write_results(args.out, doc)


if __name__ == "__main__":
    main()
