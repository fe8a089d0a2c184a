"""Benchmark: states/s through a secured router (TLS, mutual TLS, ACL deny by default) against a plain one.

Both arms in the same run, after one uncounted warm-up round each,
alternating rounds (A B, B A, ...) so the shared machine's load falls on
both alike; the figures are the medians over rounds:

- **secured**: ``utm router --bus DIR`` (a separate process) listening on
  ``tls/127.0.0.1``, mutual TLS with the bus CA, the ``access_control``
  generated from the registry (an operator credential that may put its own
  state keys, a service credential that may read everything);
- **plain**: ``utm router --listen tcp/127.0.0.1:...`` (a separate process),
  no TLS, no ACL: the baseline;
- **tls_only** (attribution): ``utm router --config`` with the same TLS and
  mutual TLS but no ACL, so the cost splits into TLS and ACL.

Then the **reload gap**: a secured router checking the registry every
0.5 s, a publisher putting one state per millisecond; a credential is issued
(the ACL changes, the router closes and reopens its session) and the
longest silence at the subscriber is the gap; repeated ``--reloads`` times.

As in ``bench/bench_wire.py``, the publisher and the subscriber are two
Zenoh client sessions in this process (the operator's and the service's);
pre-encoded ``VehicleState`` payloads are put one per sample on
``utm/v2/bench/state/opA/uav-1`` (per vehicle) and 1,000 per ``StateBatch``
on ``.../batch/opA/fleet``, timed until the subscriber has them all.

    .venv/bin/python bench/bench_bus.py [--n 30000] [--batches 100] [--rounds 6]

Writes bench/results/bus.json: ``ratio_secured_over_plain`` (medians' ratio) and its median over
rounds of the within-round ratio (target >= 0.8), the TLS-only ratio, and the reload gaps.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from _common import machine, write_results  # bench/ is on sys.path when a script runs

from utm.bus.deployment import init_bus, issue_credential
from utm.loopback import free_port
from utm.registry import operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings
from utm.transport import ZenohBus, build_config, open_session, tls_from_settings, wait_for_subscribers
from utm.wire import StateBatch, VehicleState, encode

RESULTS = Path(__file__).parent / "results" / "bus.json"
STATE_KEY = "utm/v2/bench/state/opA/uav-1"
BATCH_KEY = "utm/v2/bench/batch/opA/fleet"


def _wait_listening(port: int, proc: subprocess.Popen[bytes], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"router exited with {proc.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise SystemExit("router did not listen in time")


@contextlib.contextmanager
def _router(args: list[str], port: int) -> Iterator[None]:
    cmd = [sys.executable, "-m", "utm", "router", *args, "--for", "3600"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_listening(port, proc)
        yield
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _round(pub_conf: Any, sub_conf: Any, state: bytes, batch: bytes, n: int, n_batches: int) -> dict[str, float]:
    out: dict[str, float] = {}
    with open_session(sub_conf) as sub_session, open_session(pub_conf) as pub_session:
        sub = ZenohBus(sub_session).subscribe("utm/v2/bench/**", capacity=2 * n)
        single = ZenohBus(pub_session).publisher(STATE_KEY)
        many = ZenohBus(pub_session).publisher(BATCH_KEY)
        if not (wait_for_subscribers(single, 20) and wait_for_subscribers(many, 20)):
            raise SystemExit("no subscriber matched")
        for name, pub, payload, count, per_sample in (
            ("per_vehicle", single, state, n, 1),
            ("batch1000", many, batch, n_batches, 1000),
        ):
            t0 = time.perf_counter()
            for _ in range(count):
                pub.put(payload)
            got = 0
            while got < count and time.perf_counter() - t0 < 120:
                chunk = sub.drain()
                got += len(chunk)
                if not chunk:
                    time.sleep(0.0005)
            if got < count:
                raise SystemExit(f"{name}: received {got} of {count}")
            out[f"{name}_states_per_s"] = count * per_sample / (time.perf_counter() - t0)
        out["subscriber_dropped"] = sub.dropped
        sub.close()
        single.close()
        many.close()
    return out


def _reload_gaps(pub_conf: Any, sub_conf: Any, payload: bytes, bus: Any, url: str, reloads: int) -> dict[str, Any]:
    """Longest silence at a subscriber while the router reloads (a credential issued), per reload."""
    out: dict[str, Any] = {"gaps_s": [], "lost": []}
    engine = create_engine_for(url)
    try:
        with open_session(sub_conf) as sub_session, open_session(pub_conf) as pub_session:
            sub = ZenohBus(sub_session).subscribe(STATE_KEY)
            pub = ZenohBus(pub_session).publisher(STATE_KEY)
            if not wait_for_subscribers(pub, 20):
                raise SystemExit("no subscriber matched")
            for _ in range(reloads):
                sent = received = 0
                last_ns: int | None = None
                longest_ns = 0
                t0 = time.monotonic()
                issued_at: float | None = None
                t_end: float | None = None
                while t_end is None or time.monotonic() < t_end:
                    pub.put(payload)
                    sent += 1
                    for r in sub.drain():
                        received += 1
                        if last_ns is not None and issued_at is not None:
                            longest_ns = max(longest_ns, r.received_at_ns - last_ns)
                        last_ns = r.received_at_ns
                    if issued_at is None and time.monotonic() - t0 > 1.0:
                        with unit_of_work(session_factory(engine)) as s:
                            issue_credential(bus, s, role="auditor", label="reload gap")
                        issued_at = time.monotonic()
                    if t_end is None and longest_ns > 100_000_000:  # the gap happened and samples flow again
                        t_end = time.monotonic() + 1.0
                    if time.monotonic() - t0 > 30:
                        break
                    time.sleep(0.001)
                out["gaps_s"].append(longest_ns / 1e9)
                out["lost"].append(sent - received - len(sub.samples))
            sub.close()
            pub.close()
    finally:
        engine.dispose()
    gaps = [g for g in out["gaps_s"] if g is not None]
    out["median_gap_s"] = statistics.median(gaps) if gaps else None
    out["max_gap_s"] = max(gaps) if gaps else None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=30_000, help="per-vehicle samples per round")
    parser.add_argument("--batches", type=int, default=100, help="1,000-state batches per round")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--reloads", type=int, default=3, help="reload-gap measurements")
    args = parser.parse_args()
    load = list(os.getloadavg())

    now = time.time_ns()
    state = VehicleState("uav-1", 1, now, 47.39, 8.54, 500.0, 1.0, 2.0, 0.0, "HA3m")
    payload = encode(state)
    batch = encode(StateBatch(fleet="fleet", states=[state] * 1000))

    with tempfile.TemporaryDirectory(prefix="utm-bench-bus-") as tmp_:
        tmp = Path(tmp_)
        url = f"sqlite:///{(tmp / 'registry.sqlite3').as_posix()}"
        upgrade_to_head(url)
        bus = init_bus(tmp / "bus", hosts=["127.0.0.1"])
        engine = create_engine_for(url)
        with unit_of_work(session_factory(engine)) as s:
            operators.create_operator(s, id="opA", name="bench")
            pub_cred = issue_credential(bus, s, role="operator", operator_id="opA")
            sub_cred = issue_credential(bus, s, role="service")
        engine.dispose()
        ports: set[int] = set()
        while len(ports) < 4:
            ports.add(free_port())
        secured_port, plain_port, tls_port, reload_port = sorted(ports)
        secured_ep, plain_ep = f"tls/127.0.0.1:{secured_port}", f"tcp/127.0.0.1:{plain_port}"
        tls_ep, reload_ep = f"tls/127.0.0.1:{tls_port}", f"tls/127.0.0.1:{reload_port}"

        def tls(cred_path: Path) -> Any:
            return tls_from_settings(Settings(bus_credential=cred_path))

        tls_conf = tmp / "router-tls-only.json"
        tls_conf.write_text(
            json.dumps(
                {
                    "mode": "router",
                    "listen": {"endpoints": [tls_ep]},
                    "scouting": {"multicast": {"enabled": False}},
                    "transport": {
                        "link": {
                            "tls": {
                                "root_ca_certificate": str(bus.ca_cert),
                                "listen_certificate": str(bus.router / "cert.pem"),
                                "listen_private_key": str(bus.router / "key.pem"),
                                "enable_mtls": True,
                            }
                        }
                    },
                }
            )
        )
        arms = {
            "secured": (
                build_config(mode="client", connect=[secured_ep], tls=tls(pub_cred.path)),
                build_config(mode="client", connect=[secured_ep], tls=tls(sub_cred.path)),
            ),
            "plain": (
                build_config(mode="client", connect=[plain_ep]),
                build_config(mode="client", connect=[plain_ep]),
            ),
            "tls_only": (
                build_config(mode="client", connect=[tls_ep], tls=tls(pub_cred.path)),
                build_config(mode="client", connect=[tls_ep], tls=tls(sub_cred.path)),
            ),
        }
        rounds: dict[str, list[dict[str, float]]] = {arm: [] for arm in arms}
        secured_args = ["--bus", str(bus.path), "--registry", url, "--listen", secured_ep, "--reload-s", "60"]
        with (
            _router(secured_args, secured_port),
            _router(["--listen", plain_ep], plain_port),
            _router(["--config", str(tls_conf)], tls_port),
        ):
            for arm in arms:  # warm-up, not counted: first TLS handshakes, ACL caches, allocator
                _round(*arms[arm], payload, batch, args.n // 10, max(1, args.batches // 10))
            order = list(arms)
            for r in range(args.rounds):
                for arm in order if r % 2 == 0 else reversed(order):
                    got = _round(*arms[arm], payload, batch, args.n, args.batches)
                    rounds[arm].append(got)
                    print(f"round {r} {arm}: {json.dumps(got)}", flush=True)
        reload_args = ["--bus", str(bus.path), "--registry", url, "--listen", reload_ep, "--reload-s", "0.5"]
        with _router(reload_args, reload_port):
            gaps = _reload_gaps(
                build_config(mode="client", connect=[reload_ep], tls=tls(pub_cred.path)),
                build_config(mode="client", connect=[reload_ep], tls=tls(sub_cred.path)),
                payload,
                bus,
                url,
                args.reloads,
            )

    def median(arm: str, field: str) -> float:
        return statistics.median(x[field] for x in rounds[arm])

    fields = ("per_vehicle_states_per_s", "batch1000_states_per_s")
    summary = {arm: {f: median(arm, f) for f in fields} for arm in rounds}
    ratio = {f: summary["secured"][f] / summary["plain"][f] for f in fields}
    ratio_tls_only = {f: summary["tls_only"][f] / summary["plain"][f] for f in fields}
    # Each round runs the arms back to back: their ratio within a round is less exposed to the machine's drift.
    paired = {
        f: statistics.median(s_[f] / p_[f] for s_, p_ in zip(rounds["secured"], rounds["plain"], strict=True))
        for f in fields
    }
    doc = {
        "benchmark": "states/s through a utm router: TLS + mutual TLS + ACL (secured) vs plain TCP without ACL",
        "command": "bench/bench_bus.py " + " ".join(sys.argv[1:]),
        "n_per_vehicle": args.n,
        "n_batches": args.batches,
        "rounds": args.rounds,
        "bytes_per_state": len(payload),
        "median": summary,
        "ratio_secured_over_plain": ratio,
        "ratio_tls_only_over_plain": ratio_tls_only,
        "ratio_secured_over_plain_paired_median": paired,
        "target_ratio": 0.8,
        "reload": gaps,
        "all_rounds": rounds,
        "machine": machine(load),
    }
    write_results(RESULTS, doc)
    print(json.dumps({"median": summary, "ratio": ratio, "paired": paired, "tls_only": ratio_tls_only}, indent=2))
    print(json.dumps({"reload": gaps}))


if __name__ == "__main__":
    main()
