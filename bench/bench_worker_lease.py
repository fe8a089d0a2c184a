"""Benchmark: how long a hung monitor worker keeps its regions, with the worker's Zenoh lease against Zenoh's default.

A router (``utm router``) and one worker at a time (``utm monitor --worker``) are their own processes; this
process watches the workers' liveliness tokens through the router.  Per round and arm the worker is
started, its token seen, then it is **hung** with SIGSTOP (its process keeps its TCP connection open and
sends nothing: what a stopped, swapped-out or paused machine does).  Measured: the time from SIGSTOP until
its token is withdrawn (the moment the other workers take its regions over), and, after SIGCONT, whether
and when its token comes back (its session reconnects).  Arms, alternating per round: ``--lease 1``
(``utm monitor --worker``'s default) and ``--lease 10`` (Zenoh's default, what workers announced before),
plus a SIGKILL of a ``--lease 1`` worker as the baseline of a dead one.

    .venv/bin/python bench/bench_worker_lease.py [--rounds 2]

Writes bench/results/worker_lease.json.
"""

from __future__ import annotations

import argparse
import json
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

from _common import interrupt, machine, write_results  # bench/ is on sys.path when a script runs

from utm.registry.db import create_engine_for, upgrade_to_head
from utm.transport import build_config, open_session
from utm.wire import keys

RESULTS = Path(__file__).parent / "results" / "worker_lease.json"
UTM = str(Path(sys.executable).with_name("utm"))
AIR = "lease"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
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
        endpoint = f"tcp/127.0.0.1:{_free_port()}"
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
        "command": f".venv/bin/python bench/bench_worker_lease.py --rounds {args.rounds}",
        "machine": machine(load),
        "median": arms_out,
        "rounds": rounds,
    }
    print(json.dumps(arms_out, indent=2))
    write_results(RESULTS, doc)


if __name__ == "__main__":
    main()
