"""Benchmark: how long a hung monitor worker keeps its regions, with the worker's Zenoh lease against Zenoh's default.

A router (``utm router``) and one worker at a time (``utm monitor --worker``) are their own processes; this
process watches the workers' liveliness tokens through the router.  Per round and arm the worker is
started, its token seen, then it is **hung** with SIGSTOP (its process keeps its TCP connection open and
sends nothing: what a stopped, swapped-out or paused machine does).  Measured: the time from SIGSTOP until
its token is withdrawn (the moment the other workers take its regions over), and, after SIGCONT, whether
and when its token comes back (its session reconnects).  Arms, alternating per round: ``--lease 1``
(``utm monitor --worker``'s default) and ``--lease 10`` (Zenoh's default, what workers announced before),
plus a SIGKILL of a ``--lease 1`` worker as the baseline of a dead one.

**Takeover, end to end** (``--takeover``): two workers, and this process flying stationary pairs of
unregistered vehicles 50 m apart (the uncertified proximity's conflicts) at the centres of the regions
the first worker owns, on the tiled keys at 2 Hz through a bridge's publisher
(``StatePublisher(tiled=True)``).  Once the first worker has announced every pair it is hung (SIGSTOP);
measured per pair: the time until the second worker announces it (an alert whose attachment is its id),
with ``--lease 1`` and ``--lease 10``.

    .venv/bin/python bench/bench_worker_lease.py [--rounds 2] [--takeover]

Writes bench/results/worker_lease.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import interrupt, machine, write_results  # bench/ is on sys.path when a script runs

from utm.bridge.publish import StatePublisher
from utm.loopback import free_port
from utm.monitor.workers import airspace_regions, rendezvous_owner
from utm.registry.db import create_engine_for, upgrade_to_head
from utm.transport import ZenohBus, build_config, open_session
from utm.wire import VehicleState, decode_alert, keys
from utm.wire.geodesy import EnuFrame

RESULTS = Path(__file__).parent / "results" / "worker_lease.json"
UTM = str(Path(sys.executable).with_name("utm"))
AIR = "lease"


class Tokens:
    """The workers' liveliness tokens as this process sees them: (time, put or delete) per worker id."""

    def __init__(self, session: Any) -> None:
        self.events: list[tuple[float, str, str]] = []
        self._lock = threading.Lock()
        self._sub = session.liveliness().declare_subscriber(keys.workers_all(AIR), self._on, history=True)

    def _on(self, sample: Any) -> None:
        import zenoh

        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        with self._lock:
            self.events.append((time.monotonic(), kind, str(sample.key_expr).rsplit("/", 1)[-1]))

    def wait(self, worker: str, kind: str, after: float, timeout: float) -> float | None:
        """When ``worker``'s token had event ``kind`` after ``after`` (monotonic s), waiting up to ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for t, k, w in self.events:
                    if w == worker and k == kind and t >= after:
                        return t
            time.sleep(0.005)
        return None


def _round(
    tokens: Tokens, env: dict[str, str], base: list[str], worker: str, lease: float, kill: bool, log: Path
) -> dict[str, Any]:
    with log.open("wb") as out:
        proc = subprocess.Popen([*base, "--worker", worker, "--lease", str(lease)], env=env, stdout=out, stderr=out)
        try:
            t_start = time.monotonic()
            seen = tokens.wait(worker, "put", t_start, 120)
            if seen is None:
                raise RuntimeError(f"worker {worker} never declared its token: {log.read_text()[-2000:]}")
            time.sleep(1.0)
            t_hang = time.monotonic()
            proc.send_signal(signal.SIGKILL if kill else signal.SIGSTOP)
            gone = tokens.wait(worker, "delete", t_hang, lease + 15)
            back = None
            if not kill:
                t_cont = time.monotonic()
                proc.send_signal(signal.SIGCONT)
                back_at = tokens.wait(worker, "put", t_cont, 20)
                back = None if back_at is None else round(back_at - t_cont, 3)
            return {
                "worker": worker,
                "lease_s": lease,
                "signal": "SIGKILL" if kill else "SIGSTOP",
                "token_withdrawn_after_s": None if gone is None else round(gone - t_hang, 3),
                "token_back_after_sigcont_s": back,
                "worker_start_s": round(seen - t_start, 2),
            }
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
            interrupt(proc)


RANGE_M = 30_000.0
"""The airspace's range for the takeover arms: enough regions (H3 res 5) for each of two workers to own some."""


def _takeover(
    session: Any, tokens: Tokens, env: dict[str, str], base: list[str], lease: float, tag: str, tmp: Path
) -> dict[str, Any]:
    """Two workers; pairs in the first one's regions; the first hung; when the second announced each pair."""
    import h3

    ids = (f"{tag}a", f"{tag}b")
    frame = EnuFrame(47.0, 8.0, 0.0)
    regions = airspace_regions(frame, RANGE_M)
    centres = []
    for r in regions:
        lat, lon = h3.cell_to_latlng(r)
        e, n, _ = frame.to_enu(np.array([lat]), np.array([lon]), np.array([100.0]))[0]
        if rendezvous_owner(r, ids) == ids[0] and math.hypot(e, n) < RANGE_M - 2_000.0:  # inside the airspace
            centres.append((lat, lon))
    pairs = {f"{tag}{i}a": f"{tag}{i}b" for i in range(len(centres))}
    env = {**env, "UTM_MONITOR_AIRSPACE_RANGE_M": str(RANGE_M)}
    bus = ZenohBus(session)
    alerts = bus.subscribe(keys.alerts_all(AIR))
    procs = []
    logs = []
    try:
        for w in ids:
            logs.append((tmp / f"{w}.log").open("wb"))
            cmd = [*base, "--worker", w, "--lease", str(lease)]
            procs.append(subprocess.Popen(cmd, env=env, stdout=logs[-1], stderr=logs[-1]))
        for w in ids:
            if tokens.wait(w, "put", 0.0, 120) is None:
                raise RuntimeError(f"worker {w} never declared its token")
        time.sleep(2.0)  # each applies the live set of two
        pub = StatePublisher(bus, airspace=AIR, operator_id="bench", tiled=True)
        first_by: dict[str, dict[str, float]] = {w: {} for w in ids}
        t_hang: float | None = None
        seq = 0
        deadline = time.monotonic() + 60 + lease
        while time.monotonic() < deadline:
            now = time.time_ns()
            for (a, b), (lat, lon) in zip(pairs.items(), centres, strict=True):
                for vid, dlat in ((a, 0.0), (b, 50.0 / 111_195.0)):
                    pub.publish(VehicleState(vid, seq, now, lat + dlat, lon, 100.0, 0.0, 0.0, 0.0))
            seq += 1
            end = time.monotonic() + 0.5
            while (left := end - time.monotonic()) > 0:
                got = alerts.get(min(left, 0.05))
                if got is None or got.attachment is None:
                    continue
                a_ = decode_alert(got.payload)
                w = got.attachment.decode()
                if a_.ownship_id in pairs and a_.kind != "clear" and w in first_by:
                    first_by[w].setdefault(a_.ownship_id, time.monotonic())
            if t_hang is None and len(first_by[ids[0]]) == len(pairs):
                t_hang = time.monotonic()
                procs[0].send_signal(signal.SIGSTOP)
            if t_hang is not None and all(first_by[ids[1]].get(p, 0.0) >= t_hang for p in pairs):
                break
        pub.close()
        if t_hang is None:
            raise RuntimeError(f"worker {ids[0]} never announced all {len(pairs)} pairs: {first_by}")
        gaps = sorted(first_by[ids[1]][p] - t_hang for p in pairs if first_by[ids[1]].get(p, 0.0) >= t_hang)
        return {
            "lease_s": lease,
            "pairs": len(pairs),
            "announced_by_the_survivor": len(gaps),
            "gap_median_s": round(statistics.median(gaps), 3) if gaps else None,
            "gap_max_s": round(gaps[-1], 3) if gaps else None,
        }
    finally:
        alerts.close()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
            interrupt(p)
        for f in logs:
            f.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--takeover", action="store_true", help="also the end-to-end takeover of a hung worker")
    args = parser.parse_args()
    takeover: list[dict[str, Any]] = []
    load = list(os.getloadavg())
    rounds: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="utm-bench-lease-") as tmp_:
        tmp = Path(tmp_)
        url = f"sqlite:///{tmp / 'registry.sqlite3'}"
        engine = create_engine_for(url)
        upgrade_to_head(engine)
        engine.dispose()
        env = {
            **os.environ,
            "UTM_DATA_DIR": str(tmp),
            "UTM_AIRSPACE_LAT0": "47.0",
            "UTM_AIRSPACE_LON0": "8.0",
            "UTM_AIRSPACE_ALT0": "0",
            "UTM_BUS_DEV": "1",
            "UTM_MONITOR_AIRSPACE_RANGE_M": "5000",
        }
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = subprocess.Popen(
            [UTM, "router", "--listen", endpoint, "--for", "900"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            base = [UTM, "monitor", "--registry-url", url, "--connect", endpoint, "--mode", "client", "--dev"]
            base += ["--airspace", AIR, "--for", "300"]
            deadline = time.monotonic() + 60
            while True:  # the router's start: its port accepts connections
                with socket.socket() as sock:
                    if sock.connect_ex(("127.0.0.1", int(endpoint.rsplit(":", 1)[1]))) == 0:
                        break
                if time.monotonic() > deadline or router.poll() is not None:
                    raise RuntimeError("the router did not start")
                time.sleep(0.1)
            with open_session(build_config(mode="client", connect=[endpoint])) as session:
                tokens = Tokens(session)
                n = 0
                for r in range(args.rounds):
                    arms = [(1.0, False), (10.0, False)]
                    for lease, kill in [*(arms if r % 2 == 0 else arms[::-1]), (1.0, True)]:
                        n += 1
                        rounds.append(_round(tokens, env, base, f"w{n}", lease, kill, tmp / f"w{n}.log"))
                        print(json.dumps(rounds[-1]), flush=True)
                    for lease in (1.0, 10.0) if args.takeover else ():
                        n += 1
                        takeover.append(_takeover(session, tokens, env, base, lease, f"t{n}", tmp))
                        print(json.dumps(takeover[-1]), flush=True)
        finally:
            interrupt(router)

    def median(lease: float, sig: str, field: str) -> float | None:
        xs = [x[field] for x in rounds if x["lease_s"] == lease and x["signal"] == sig and x[field] is not None]
        return statistics.median(xs) if xs else None

    arms_out = {
        f"{sig} lease {lease:g} s": {
            f: median(lease, sig, f) for f in ("token_withdrawn_after_s", "token_back_after_sigcont_s")
        }
        for lease, sig in ((1.0, "SIGSTOP"), (10.0, "SIGSTOP"), (1.0, "SIGKILL"))
    }
    doc = {
        "benchmark": "a hung monitor worker's token (bench/bench_worker_lease.py)",
        "command": f".venv/bin/python bench/bench_worker_lease.py --rounds {args.rounds}"
        + (" --takeover" if args.takeover else ""),
        "machine": machine(load),
        "median": arms_out,
        "rounds": rounds,
        "takeover": takeover,
    }
    print(json.dumps(arms_out, indent=2))
    write_results(RESULTS, doc)


if __name__ == "__main__":
    main()
