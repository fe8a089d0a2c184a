"""Benchmark: thousands of pairs opening in one cycle, each alert key needing its cached (advanced) publisher.

A Zenoh router (in this process, on loopback), the monitor's session and a subscriber's session as its
clients.  The monitor's ``_publish_alerts`` (what a cycle calls) is handed ``--pairs`` new uncertified
alerts at once, each on its own pair's key, as when a dense crowd enters the uncertified proximity or a
worker re-announces a taken-over region.  Two arms, same run, alternating per round:

- **inline**: every publisher declared and every put made in the cycle's thread (the monitor before the
  outbox, and ``Monitor.start(thread=False)`` today);
- **outbox**: the cycle queues the puts on new keys; the outbox's own thread declares and puts them, in
  order (``utm/monitor/outbox.py``, what a started monitor does); a key with a publisher is put at once;
- **outbox, 4 sessions**: the same, its publishers spread over 4 sessions (what ``utm monitor`` does,
  ``UTM_MONITOR_ALERT_SESSIONS``).

Measured per arm: how long the cycle was held (``cycle_blocked_s``), when a plain subscriber had every alert
(``all_delivered_s``), when an escalation of an already open pair, handed over right after the burst, reached
it, the mean declaration time per publisher, and, as the guarantee check, how many of the
open conflicts a subscriber with history that joins afterwards gets from the caches (must be all).

    .venv/bin/python bench/bench_alert_publishers.py [--pairs 5000] [--rounds 2]

Writes bench/results/alert_publishers.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

from _common import machine, write_results  # bench/ is on sys.path when a script runs

from utm.loopback import free_port
from utm.monitor import MonitorConfig, MonitorEngine
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.monitor.snapshot import RegistrySnapshot
from utm.transport import Subscription, ZenohBus, build_config, open_session
from utm.wire import Alert, keys
from utm.wire.geodesy import EnuFrame

RESULTS = Path(__file__).parent / "results" / "alert_publishers.json"
SESSIONS = {"inline": 1, "outbox": 1, "outbox-4-sessions": 4}
"""Sessions the monitor's publishers are spread over, per arm."""


def _alerts(n: int, t_ns: int) -> list[Alert]:
    return [
        Alert(f"u{i}", "uncertified", f"own{i}", f"obs{i}", 3.0, None, None, None, 0.1, 0.1, t_ns)  # type: ignore[arg-type]
        for i in range(n)
    ]


def _count(
    sub: Subscription, n: int, timeout: float, watch: str = "", t0: float | None = None
) -> tuple[int, float, float | None]:
    """Alerts received until ``n`` distinct keys or ``timeout`` s: (keys, seconds since ``t0`` (default: now),
    seconds since ``t0`` when ``watch`` was first seen)."""
    seen: set[str] = set()
    t0 = time.perf_counter() if t0 is None else t0
    watched = None
    while len(seen) < n and time.perf_counter() - t0 < timeout:
        got = sub.get(0.05)
        if got is not None:
            seen.add(got.key)
            if got.key == watch and watched is None:
                watched = time.perf_counter() - t0
    return len(seen), time.perf_counter() - t0, watched


def _arm(endpoint: str, arm: str, airspace: str, n: int) -> dict[str, Any]:
    cfg = ServiceConfig(airspace, EnuFrame(47.0, 8.0, 0.0), max_publishers=2 * n + 10)
    with (
        open_session(build_config(mode="client", connect=[endpoint])) as mon_session,
        open_session(build_config(mode="client", connect=[endpoint])) as sub_session,
        contextlib.ExitStack() as stack,
    ):
        extra = [
            ZenohBus(stack.enter_context(open_session(build_config(mode="client", connect=[endpoint]))))
            for _ in range(SESSIONS[arm] - 1)
        ]
        registry = StaticRegistry(RegistrySnapshot())
        mon = Monitor(MonitorEngine(MonitorConfig()), ZenohBus(mon_session), registry, cfg, alert_buses=extra)
        mon.engine.operator_of = lambda vid: "op"  # type: ignore[method-assign]
        if arm != "inline":
            mon.outbox.start()
        sub_bus = ZenohBus(sub_session)
        plain = sub_bus.subscribe(keys.alerts_all(airspace), capacity=4 * n)
        warm = Alert("w", "advisory", "warm", "up", 3.0, 2.0, 2.0, None, 0.1, 0.1, 1)  # type: ignore[arg-type]
        deadline = time.monotonic() + 30
        while plain.get(0.1) is None and time.monotonic() < deadline:  # the route to the subscriber exists
            mon._publish_alerts([warm])
        alerts = _alerts(n, time.time_ns())
        declared0, declare0 = mon.outbox.declared, mon.outbox.declare_s
        plain.drain()
        t0 = time.perf_counter()
        mon._publish_alerts(alerts)
        blocked = time.perf_counter() - t0
        # then the open warm-up pair escalates: its key has a publisher already
        mon._publish_alerts([Alert("e", "violation", "warm", "up", 1.0, 2.0, 2.0, None, 0.1, 0.1, 2)])  # type: ignore[arg-type]
        warm_key = keys.alert_key(airspace, "op", "warm", "up")
        got, delivered, escalation = _count(plain, n + 1, timeout=180, watch=warm_key, t0=t0)
        late = sub_bus.subscribe(keys.alerts_all(airspace), capacity=4 * n, history=True)
        late_got, late_s, _ = _count(late, n + 1, timeout=60)  # every open pair's key, and the warm-up's
        declared = mon.outbox.declared - declared0
        out = {
            "arm": arm,
            "pairs": n,
            "cycle_blocked_s": round(blocked, 4),
            "all_delivered_s": round(delivered, 3),
            "delivered": got - 1,
            "escalation_of_an_open_pair_delivered_s": None if escalation is None else round(escalation, 4),
            "declare_ms_per_publisher": round(1e3 * (mon.outbox.declare_s - declare0) / max(1, declared), 3),
            "late_history_subscriber_got": late_got,
            "late_history_subscriber_s": round(late_s, 3),
        }
        mon.stop()
        late.close()
        plain.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5000)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    load = list(os.getloadavg())
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rounds: list[dict[str, Any]] = []
    with open_session(build_config(mode="router", listen=[endpoint])):
        for r in range(args.rounds):
            arms = list(SESSIONS)
            for arm in arms if r % 2 == 0 else arms[::-1]:
                rounds.append(_arm(endpoint, arm, f"bench-{arm}-{r}", args.pairs))
                print(json.dumps(rounds[-1]), flush=True)

    def median(arm: str, field: str) -> float:
        return statistics.median(float(x[field]) for x in rounds if x["arm"] == arm)

    fields = (
        "cycle_blocked_s",
        "all_delivered_s",
        "escalation_of_an_open_pair_delivered_s",
        "declare_ms_per_publisher",
        "late_history_subscriber_got",
    )
    doc = {
        "benchmark": "alert publishers declared at once (bench/bench_alert_publishers.py)",
        "command": f".venv/bin/python bench/bench_alert_publishers.py --pairs {args.pairs} --rounds {args.rounds}",
        "machine": machine(load),
        "median": {arm: {f: median(arm, f) for f in fields} for arm in SESSIONS},
        "rounds": rounds,
    }
    print(json.dumps(doc["median"], indent=2))
    write_results(RESULTS, doc)


if __name__ == "__main__":
    main()
