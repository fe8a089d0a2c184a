"""Benchmark: how long a router restart and a failover between routers interrupt the bus, and what comes back.

Secured routers (``utm router --bus``, TLS, mutual TLS, the generated ACL), each its own process; the
publisher (the service's credential) and the subscribers (an operator's) are client sessions in this
process.  The publisher puts a stream of alerts, one per millisecond, on one key; the subscribers take
them on ``alerts/opA/**``.  Per round:

- **restart** (one router; the baseline): the router is killed (SIGKILL, a crash) and started again at once
  on the same port, as ``Restart=always`` does (``ops/systemd``).  Right after the kill an
  ``assumption_violated`` alert is put on another key through a cached publisher (``cache=1``, what the
  monitor uses).  Measured: the router's own start (process start to session open), the longest silence
  of the stream at the subscriber (the outage as a client sees it), and when the alert put during the
  outage reached a subscriber with history (and whether a plain subscriber got it: never).
- **failover** (two routers in a mesh): the publisher is on R1, the subscriber lists [R2, R1]; R2 is killed
  and not restarted.  Measured: the silence until the stream flows again through R1, and when the alert put
  right after the kill reached the subscriber.
- **the command's start** (the baseline in the same run): ``utm.cli`` imports a sub-command's module only when
  it is invoked; the *eager* variant imports every sub-command module first, as ``utm.cli`` did before.
  Measured, alternating: the wall time of ``python -m utm router --help`` both ways, and a router's own start
  (process start to session open) both ways.

    .venv/bin/python bench/bench_failover.py [--rounds 3]

Writes bench/results/failover.json (medians and every round).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from _common import machine, write_results  # bench/ is on sys.path when a script runs

from utm.bus.deployment import BusDir, Credential, init_bus, issue_credential
from utm.loopback import free_port
from utm.registry import operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings
from utm.transport import Subscription, ZenohBus, build_config, open_session, tls_from_settings
from utm.wire import keys

RESULTS = Path(__file__).parent / "results" / "failover.json"
STREAM = keys.alert_key("bench", "opA", "uav-1", "uav-2")
CACHED = keys.alert_key("bench", "opA", "uav-1", "uav-3")
ALERTS = keys.alerts_for_operator("bench", "opA")


EAGER = (
    "import importlib; from utm.cli.main import COMMANDS, main; "
    "[importlib.import_module(module) for module, _ in COMMANDS.values()]; main()"
)
"""``python -c EAGER ARGS``: the ``utm`` command importing every sub-command module first (``utm.cli`` before it
went lazy), the baseline of the start-up figures."""
UTM = {"lazy": [sys.executable, "-m", "utm"], "eager": [sys.executable, "-c", EAGER]}


class Router:
    def __init__(self, bus: BusDir, url: str, tmp: Path, port: int, peers: list[int], cli: str = "lazy") -> None:
        self.cmd = [*UTM[cli], "router", "--bus", str(bus.path), "--registry", url]
        self.cmd += ["--listen", f"tls/127.0.0.1:{port}", "--reload-s", "60", "--for", "3600"]
        for p in peers:
            self.cmd += ["--connect", f"tls/127.0.0.1:{p}"]
        self.status = tmp / f"router-{port}.json"
        self.cmd += ["--status-file", str(self.status)]
        self.endpoint = f"tls/127.0.0.1:{port}"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> float:
        """Start; seconds from the process start to the router's session open (its status file)."""
        self.status.unlink(missing_ok=True)
        t0 = time.monotonic()
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while not self.status.exists():
            if self.proc.poll() is not None or time.monotonic() - t0 > 60:
                raise SystemExit(f"router {self.endpoint} did not start")
            time.sleep(0.005)
        return time.monotonic() - t0

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=30)


def _client(endpoints: list[str], cred: Credential) -> Any:
    return build_config(mode="client", connect=endpoints, tls=tls_from_settings(Settings(bus_credential=cred.path)))


def _pump(stream: Subscription, seen: list[int], stop: threading.Event) -> None:
    while not stop.is_set():
        r = stream.get(0.01)
        if r is not None:
            seen.append(r.received_at_ns)


def _interrupt(pub_cfg: Any, sub_cfg: Any, kill: Any, after_kill: Any, timeout: float = 30.0) -> dict[str, Any]:
    """Stream through the routers, ``kill()``, put the cached alert, ``after_kill()``; what the subscribers saw."""
    with open_session(pub_cfg) as ps, open_session(sub_cfg) as ss:
        pub_bus, sub_bus = ZenohBus(ps), ZenohBus(ss)
        stream_pub = pub_bus.publisher(STREAM)
        cached_pub = pub_bus.publisher(CACHED, cache=1)
        history = sub_bus.subscribe(ALERTS, history=True)
        plain = sub_bus.subscribe(CACHED)
        stream = sub_bus.subscribe(STREAM)
        seen: list[int] = []
        stop = threading.Event()
        puts = threading.Event()

        def put_loop() -> None:
            n = 0
            while not stop.is_set():
                stream_pub.put(str(n).encode())
                n += 1
                time.sleep(0.001)

        threads = [threading.Thread(target=put_loop), threading.Thread(target=_pump, args=(stream, seen, stop))]
        for t in threads:
            t.start()
        try:
            deadline = time.monotonic() + timeout
            while len(seen) < 200:  # flowing
                if time.monotonic() > deadline:
                    raise SystemExit("the stream did not flow before the kill")
                time.sleep(0.01)
            t_kill_ns = time.time_ns()
            kill()
            cached_pub.put(b'{"kind": "assumption_violated"}')  # no router now: only the cache holds it
            puts.set()
            extra = after_kill()
            got_ns = None
            while time.monotonic() < deadline and got_ns is None:
                for r in history.drain():
                    if r.key == CACHED:
                        got_ns = r.received_at_ns
                time.sleep(0.005)
            time.sleep(0.5)  # the stream flows again; the plain subscriber has had its chance
            after = [t for t in seen if t > t_kill_ns]
            gaps = [b - a for a, b in itertools.pairwise(seen) if b > t_kill_ns]
            return {
                "outage_s": max(gaps) / 1e9 if gaps else None,
                "stream_back_after_kill_s": (after[0] - t_kill_ns) / 1e9 if after else None,
                "cached_alert_after_kill_s": None if got_ns is None else (got_ns - t_kill_ns) / 1e9,
                "plain_subscriber_got_it": any(r.key == CACHED for r in plain.drain()),
                **extra,
            }
        finally:
            stop.set()
            for t in threads:
                t.join()
            for s in (history, plain, stream):
                s.close()
            stream_pub.close()
            cached_pub.close()


def _cli_start(bus: BusDir, url: str, tmp: Path) -> dict[str, float]:
    """One round of each start-up figure, lazy and eager alternating."""
    out: dict[str, float] = {}
    for cli in ("eager", "lazy"):
        t0 = time.monotonic()
        subprocess.run([*UTM[cli], "router", "--help"], check=True, stdout=subprocess.DEVNULL)
        out[f"help_{cli}_s"] = time.monotonic() - t0
        r = Router(bus, url, tmp, free_port(), [], cli)
        try:
            out[f"router_start_{cli}_s"] = r.start()
        finally:
            r.stop()
    return out


def _median(rounds: list[dict[str, Any]], field: str) -> float | None:
    values = [r[field] for r in rounds if r.get(field) is not None]
    return statistics.median(values) if values else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    load = list(os.getloadavg())
    with tempfile.TemporaryDirectory(prefix="utm-bench-failover-") as tmp_:
        tmp = Path(tmp_)
        url = f"sqlite:///{(tmp / 'registry.sqlite3').as_posix()}"
        upgrade_to_head(url)
        bus = init_bus(tmp / "bus", hosts=["127.0.0.1"])
        engine = create_engine_for(url)
        with unit_of_work(session_factory(engine)) as s:
            operators.create_operator(s, id="opA", name="bench")
            service = issue_credential(bus, s, role="service")
            owner = issue_credential(bus, s, role="operator", operator_id="opA")
        engine.dispose()

        restart: list[dict[str, Any]] = []
        failover: list[dict[str, Any]] = []
        start: list[dict[str, Any]] = []
        for i in range(args.rounds):
            start.append(_cli_start(bus, url, tmp))
            print(f"start round {i + 1}: {json.dumps(start[-1])}", flush=True)
            port = free_port()
            r = Router(bus, url, tmp, port, [])
            r.start()
            try:
                restart.append(
                    _interrupt(
                        _client([r.endpoint], service),
                        _client([r.endpoint], owner),
                        r.kill,
                        lambda r=r: {"router_start_s": r.start()},
                    )
                )
            finally:
                r.stop()
            print(f"restart round {i + 1}: {json.dumps(restart[-1])}", flush=True)

            p1, p2 = free_port(), free_port()
            r1, r2 = Router(bus, url, tmp, p1, [p2]), Router(bus, url, tmp, p2, [p1])
            r1.start()
            r2.start()
            try:
                failover.append(
                    _interrupt(
                        _client([r1.endpoint], service),
                        _client([r2.endpoint, r1.endpoint], owner),
                        r2.kill,
                        dict,
                    )
                )
            finally:
                r1.stop()
                r2.stop()
            print(f"failover round {i + 1}: {json.dumps(failover[-1])}", flush=True)

    fields = ("outage_s", "stream_back_after_kill_s", "cached_alert_after_kill_s")
    doc = {
        "benchmark": "router restart and failover (bench/bench_failover.py)",
        "command": f".venv/bin/python bench/bench_failover.py --rounds {args.rounds}",
        "machine": machine(load),
        "restart": {
            "median": {f: _median(restart, f) for f in (*fields, "router_start_s")},
            "rounds": restart,
        },
        "failover": {"median": {f: _median(failover, f) for f in fields}, "rounds": failover},
        "cli_start": {
            "what": "wall time of `python -m utm router --help` and a router's start (process start to session "
            "open), lazy utm.cli vs every sub-command module imported first (eager, as before), alternating",
            "median": {f: _median(start, f) for f in start[0]} if start else {},
            "rounds": start,
        },
    }
    print(json.dumps({k: doc[k]["median"] for k in ("restart", "failover", "cli_start")}, indent=2))  # type: ignore[index]
    write_results(RESULTS, doc)


if __name__ == "__main__":
    main()
