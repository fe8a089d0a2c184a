"""Benchmark: monitor workers (1, 2, 4) against the single-process monitor on the same traffic, same run.

Every part is its own process on 127.0.0.1: a ``utm router`` (plain TCP,
development bus), the monitors (``utm monitor`` for the baseline, ``utm
monitor --worker wK`` for the workers, each with ``--metrics-port``) and
this script, which publishes ``--vehicles`` simulated vehicles (straight
lines at 5-25 m/s, uniform over a disk of ``--radius`` m) at ``--rate`` Hz
for ``--seconds`` (unregistered, judged by an uncertified proximity of
``--proximity`` m, 5 by default, so that almost no pair is an alert and the
figures are ingestion and evaluation): one ``StateBatch`` of everything on the v2 key for the
baseline, one batch per H3 tile on the v3 keys for the workers.  The
monitors' counters are scraped before and after (once they have ingested
their backlog: ``drain_s``): accepted states, cycles, cycle seconds,
process CPU, states refused by kind.

Reported per arm: states/s published and accepted (the workers' sum counts
the halo twice: ``duplication``), mean and largest cycle time of a worker,
CPU cores used, CPU per million published states, and

- ``cycle_speedup``: baseline cycle time / the slowest worker's;
- ``cpu_efficiency``: baseline CPU / the arm's CPU for the same traffic
  (1.0 = the split costs nothing; below 1 is the halo and per-process overhead);
- ``parallel_efficiency``: ``cycle_speedup / min(workers, cores)``: against
  the cores there are (2 here), not the workers.

    .venv/bin/python bench/bench_tiles.py [--vehicles 20000] [--rate 1] [--seconds 20] [--workers 1 2 4]

``--before SRC`` adds, after each workers arm, the same arm with the workers of another source tree
(``PYTHONPATH=SRC``: e.g. ``git archive <commit> utm | tar -x -C SRC``), so a change to the workers is
measured against its predecessor in the same run.

Writes bench/results/tiles.json (``--out`` for another name).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from _common import machine, write_results  # bench/ is on sys.path when a script runs
from prometheus_client.parser import text_string_to_metric_families

from utm.cluster import Child
from utm.cluster.processes import free_port
from utm.registry.db import upgrade_to_head
from utm.transport import build_config, open_session
from utm.wire import StateBatch, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame
from utm.wire.tiles import split_by_tile

RESULTS = Path(__file__).parent / "results" / "tiles.json"
UTM = str(Path(sys.executable).with_name("utm"))
FRAME = EnuFrame(47.0, 8.0, 0.0)
OP = "op-bench"


def wait_port(port: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise SystemExit(f"nothing listening on {port}")


SCRAPED = (
    "utm_monitor_accepted_total",
    "utm_monitor_cycles_total",
    "utm_monitor_cycle_seconds_sum",
    "utm_monitor_cycle_seconds_count",
    "process_cpu_seconds_total",
    "process_resident_memory_bytes",
    "utm_monitor_subscriber_dropped_total",
    "utm_monitor_worker_regions",
    "utm_monitor_worker_halo_tiles",
    "utm_monitor_worker_subscriptions",
    "utm_monitor_worker_outside_total",
    "utm_monitor_workers_live",
    "utm_monitor_tracks",
    "utm_monitor_active_tracks",
    "utm_monitor_interaction_exceeded_total",
    "utm_monitor_stage_cpu_seconds_total",
    "utm_monitor_rejections_total",
)
LABELLED = ("utm_monitor_stage_cpu_seconds_total", "utm_monitor_rejections_total")
"""Kept per ``kind`` label, as ``name:kind``."""


def scrape(port: int) -> dict[str, float]:
    """The :data:`SCRAPED` samples of a monitor's ``/metrics`` (:data:`LABELLED` ones per kind, others summed)."""
    text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10).read().decode()
    out: dict[str, float] = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            if s.name in SCRAPED:
                name = s.name + (f":{s.labels['kind']}" if s.name in LABELLED else "")
                out[name] = out.get(name, 0.0) + float(s.value)
    return out


def settle(ports: list[int], timeout: float = 60.0) -> tuple[list[dict[str, float]], float]:
    """Scrape until the monitors' backlog is ingested: every monitor ran two cycles that accepted nothing.

    Returns the last scrapes and the seconds waited (at most ``timeout``): a worker behind its traffic still
    has samples queued when the publisher stops, and scraping at once would count them as lost.
    """
    t0 = time.monotonic()
    last = [scrape(p) for p in ports]
    while time.monotonic() - t0 < timeout:
        time.sleep(0.5)
        now = [scrape(p) for p in ports]
        idle = all(
            n["utm_monitor_accepted_total"] == o["utm_monitor_accepted_total"]
            and n["utm_monitor_cycles_total"] >= o["utm_monitor_cycles_total"] + 2
            for n, o in zip(now, last, strict=True)
        )
        if idle:
            return now, time.monotonic() - t0
        if any(
            n["utm_monitor_accepted_total"] != o["utm_monitor_accepted_total"] for n, o in zip(now, last, strict=True)
        ):
            last = now  # still ingesting: count two idle cycles from here
    return last, time.monotonic() - t0


def rejected(deltas: list[dict[str, float]]) -> dict[str, float]:
    """States refused by kind over the monitors, the kinds seen only (``unknown_vehicle`` and ``seq_reset``
    count accepted states: left out)."""
    out: dict[str, float] = {}
    for d in deltas:
        for k, v in d.items():
            kind = k.split(":", 1)[1] if k.startswith("utm_monitor_rejections_total:") else None
            if kind is not None and kind not in ("unknown_vehicle", "seq_reset") and v:
                out[kind] = out.get(kind, 0.0) + v
    return out


def monitor_env(tmp: Path, radius: float, proximity: float, expiry: float = 5.0) -> dict[str, str]:
    """The monitors' environment: development bus, the frame, the range of the traffic disk, proximity, expiry."""
    return {
        **os.environ,
        "UTM_DATA_DIR": str(tmp),
        "UTM_AIRSPACE_LAT0": str(FRAME.lat0),
        "UTM_AIRSPACE_LON0": str(FRAME.lon0),
        "UTM_AIRSPACE_ALT0": "0",
        "UTM_BUS_DEV": "1",
        "UTM_MONITOR_TRACK_EXPIRY_S": str(expiry),
        "UTM_MONITOR_AIRSPACE_RANGE_M": str(radius + 5000),
        # the random traffic is unregistered: with the default 100 m proximity thousands of pairs would be
        # alerts, and the benchmark would measure alert publishing; 5 m leaves ingestion and evaluation
        "UTM_MONITOR_UNCERTIFIED_PROXIMITY_M": str(proximity),
    }


class Cluster:
    """A router or monitors, each its own process (:class:`utm.cluster.Child`), logs under ``tmp``, stopped by
    pid (SIGINT, a bounded wait, then kill)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.children: list[Child] = []

    def spawn(self, name: str, cmd: list[str], env: dict[str, str]) -> subprocess.Popen[bytes]:
        child = Child.start(name, cmd, self.tmp / f"{name}.log", env=env)
        self.children.append(child)
        return child.proc

    def router(self, endpoint: str) -> subprocess.Popen[bytes]:
        proc = self.spawn("router", [UTM, "router", "--listen", endpoint], {**os.environ, "UTM_BUS_DEV": "1"})
        wait_port(int(endpoint.rsplit(":", 1)[1]))
        return proc

    def monitors(
        self, name: str, workers: int, endpoint: str, url: str, env: dict[str, str], period: float, for_s: float
    ) -> list[int]:
        """The single monitor (``workers == 0``) or ``workers`` workers on airspace ``bench<name>``; metrics ports."""
        base = [UTM, "monitor", "--registry-url", url, "--connect", endpoint, "--mode", "client", "--dev"]
        base += ["--airspace", f"bench{name}", "--period", str(period), "--for", str(for_s)]
        ports = []
        for wid in [None] if workers == 0 else [f"w{k + 1}" for k in range(workers)]:
            port = free_port()
            ports.append(port)
            extra = [] if wid is None else ["--worker", wid]
            self.spawn(f"{name}-{wid}", [*base, "--metrics-port", str(port), *extra], env)
        for p in ports:
            wait_port(p, 120)
        return ports

    def stop(self) -> None:
        for child in reversed(self.children):
            child.stop(timeout=30, sig=signal.SIGINT)
        self.children = []


def registry_url(tmp: Path) -> str:
    """A migrated SQLite registry under ``tmp`` (the traffic is unregistered: the monitors only read it)."""
    url = f"sqlite:///{tmp / 'registry.sqlite3'}"
    upgrade_to_head(url)
    return url


def put_tiled(session: Any, airspace: str, states: list[VehicleState]) -> tuple[int, int]:
    """One v3 batch per tile of ``states``; returns (samples, bytes) put.

    BLOCK as the service's own publishers (utm.transport.Delivery.MONITORED): the default, DROP, loses
    samples when a thousand small batches a tick fill the transmission queue.
    """
    block = zenoh.CongestionControl.BLOCK
    samples = size = 0
    for tile, group in split_by_tile(states, [(s.lat, s.lon) for s in states]).items():
        payload = encode(StateBatch("fleet", group), validate=False)
        session.put(keys.batch_key_v3(airspace, OP, tile, "fleet"), payload, congestion_control=block)
        samples += 1
        size += len(payload)
    return samples, size


class Traffic:
    def __init__(self, n: int, radius: float, seed: int = 5) -> None:
        rng = np.random.default_rng(seed)
        r = radius * np.sqrt(rng.uniform(0, 1, n))
        a = rng.uniform(0, 2 * math.pi, n)
        self.p0 = np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(50, 300, n)]
        hd = rng.uniform(0, 2 * math.pi, n)
        sp = rng.uniform(5, 25, n)
        self.v = np.c_[sp * np.cos(hd), sp * np.sin(hd), np.zeros(n)]
        self.ids = [f"v{k}" for k in range(n)]

    def states(self, t: float, seq: int, send_ns: int, part: slice = slice(None)) -> list[VehicleState]:
        """The states at ``t`` of the vehicles ``part`` selects (all by default)."""
        p = self.p0[part] + self.v[part] * t
        lat, lon, alt = FRAME.to_geodetic(p)
        v = self.v[part]
        return [
            VehicleState(i, seq, send_ns, la, lo, al, ve, vn, 0.0)
            for i, la, lo, al, ve, vn in zip(
                self.ids[part],
                lat.tolist(),
                lon.tolist(),
                alt.tolist(),
                v[:, 0].tolist(),
                v[:, 1].tolist(),
                strict=True,
            )
        ]


def run_arm(
    name: str,
    workers: int,
    traffic: Traffic,
    args: argparse.Namespace,
    endpoint: str,
    url: str,
    tmp: Path,
    src: Path | None = None,
) -> dict[str, Any]:
    env = monitor_env(tmp, args.radius, args.proximity)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    airspace = f"bench{name}"
    cluster = Cluster(tmp)
    try:
        # a budget well past the run: on a loaded machine a slow publisher stretches an arm several times over
        ports = cluster.monitors(name, workers, endpoint, url, env, args.period, 10 * args.seconds + 300)
        time.sleep(2.0)  # subscriptions and (workers) the live set settle
        before = [scrape(p) for p in ports]
        block = zenoh.CongestionControl.BLOCK
        with open_session(build_config(connect=[endpoint], mode="client")) as session:
            time.sleep(1.0)  # this session learns the subscriptions before the first put
            t0 = time.monotonic()
            ticks = int(args.seconds * args.rate)
            published = 0
            late = 0
            for k in range(ticks):
                t = k / args.rate
                states = traffic.states(t, k, time.time_ns())
                if workers == 0:
                    session.put(
                        keys.batch_key(airspace, OP, "fleet"),
                        encode(StateBatch("fleet", states), validate=False),
                        congestion_control=block,
                    )
                else:
                    put_tiled(session, airspace, states)
                published += len(states)
                wait = t0 + (k + 1) / args.rate - time.monotonic()
                late += wait < 0
                time.sleep(max(0.0, wait))
            elapsed = time.monotonic() - t0
        after, drain = settle(ports)
    finally:
        cluster.stop()
    d = [{k: a.get(k, 0.0) - b.get(k, 0.0) for k in a} for a, b in zip(after, before, strict=True)]
    cycles = [x["utm_monitor_cycle_seconds_sum"] / max(1.0, x["utm_monitor_cycle_seconds_count"]) for x in d]
    cpu = sum(x["process_cpu_seconds_total"] for x in d)
    accepted = sum(x["utm_monitor_accepted_total"] for x in d)
    return {
        "arm": name,
        "workers": workers,
        "seconds": elapsed,
        "published_states_per_s": published / elapsed,
        "accepted_states_per_s": accepted / elapsed,
        "duplication": accepted / published if published else None,
        "cycle_mean_s": float(np.mean(cycles)),
        "cycle_slowest_worker_s": float(max(cycles)),
        "drain_s": drain,  # after the last put, until the monitors had ingested everything
        "cpu_cores": cpu / (elapsed + drain),
        "cpu_s_per_million_states": cpu / published * 1e6 if published else None,
        "dropped": sum(x.get("utm_monitor_subscriber_dropped_total", 0.0) for x in d),
        "regions_per_worker": [a.get("utm_monitor_worker_regions") for a in after] if workers else None,
        "halo_tiles_per_worker": [a.get("utm_monitor_worker_halo_tiles") for a in after] if workers else None,
        # input subscriptions held (before region-level halo subscriptions: one per owned region and halo tile)
        "subscriptions_per_worker": [
            a.get("utm_monitor_worker_subscriptions")
            or a.get("utm_monitor_worker_regions", 0.0) + a.get("utm_monitor_worker_halo_tiles", 0.0)
            for a in after
        ]
        if workers
        else None,
        "outside_dropped": sum(x.get("utm_monitor_worker_outside_total", 0.0) for x in d) if workers else None,
        "source": str(src) if src is not None else None,
        # fewer than `workers`: a worker's session lapsed (an overloaded machine) and the others took its regions
        "live_seen_per_worker": [a.get("utm_monitor_workers_live") for a in after] if workers else None,
        "publisher_late_ticks": late,
        "rejected": rejected(d),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=20_000)
    parser.add_argument("--rate", type=float, default=1.0, help="broadcasts per vehicle per second")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--radius", type=float, default=20_000.0, help="traffic disk radius (m)")
    parser.add_argument("--period", type=float, default=0.1)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--proximity", type=float, default=5.0, help="uncertified proximity (m) of the monitors")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--before", type=Path, help="a source tree whose workers run as a second arm of each size")
    args = parser.parse_args()
    load = list(os.getloadavg())
    traffic = Traffic(args.vehicles, args.radius)
    arms: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="utm-bench-tiles-") as tmpdir:
        tmp = Path(tmpdir)
        url = registry_url(tmp)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = Cluster(tmp)
        try:
            router.router(endpoint)
            plan: list[tuple[str, int, Path | None]] = [("single", 0, None)]
            for k in args.workers:
                plan += [(f"workers{k}", k, None), *([(f"workers{k}before", k, args.before)] if args.before else [])]
            for name, k, src in plan:
                print(f"arm {name} ...", flush=True)
                arm = run_arm(name, k, traffic, args, endpoint, url, tmp, src)
                print({key: (round(v, 4) if isinstance(v, float) else v) for key, v in arm.items()}, flush=True)
                arms.append(arm)
        finally:
            router.stop()
    base = arms[0]
    cores = os.cpu_count() or 1
    for arm in arms[1:]:
        arm["cycle_speedup"] = base["cycle_mean_s"] / arm["cycle_slowest_worker_s"]
        arm["cpu_efficiency"] = base["cpu_s_per_million_states"] / arm["cpu_s_per_million_states"]
        arm["parallel_efficiency"] = arm["cycle_speedup"] / min(arm["workers"], cores)
    doc = {
        "benchmark": "monitor workers vs the single monitor, same traffic, same run",
        "vehicles": args.vehicles,
        "rate_hz": args.rate,
        "seconds": args.seconds,
        "radius_m": args.radius,
        "period_s": args.period,
        "uncertified_proximity_m": args.proximity,
        "before": str(args.before) if args.before else None,
        "arms": arms,
        "machine": machine(load),
    }
    write_results(args.out, doc)


if __name__ == "__main__":
    main()
