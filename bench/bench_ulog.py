"""Benchmark: the PX4 ULog bridge on the two real logs of tests/bridge/data/ulog (pyulog's test data).

Per log, interleaved and the best of ``--repeat`` kept (the machine is shared):

- baseline: pyulog alone, ``ULog(file, message_name_filter_list=TOPICS)``
  (the same topics the bridge reads);
- the bridge: load + :func:`~utm.bridge.ulog.decode_ulog` + publish into the
  in-memory bus (map, validate, encode), and the decode + publish part alone;
- replay at ``--speed`` (log s per wall s) in real time: how late each state
  is published after its due time (the pacing; a log has no live source
  stamp, so this is the bridge's whole latency for a recording).

    .venv/bin/python bench/bench_ulog.py [--repeat 5] [--speed 4]

Writes bench/results/ulog.json.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

from _common import machine, write_results  # bench/ is on sys.path when a script runs
from pyulog import ULog

from utm.bridge.publish import StatePublisher
from utm.bridge.ulog import TOPICS, Drop, decode_ulog, load_ulog, run_bridge
from utm.transport.bus import InMemoryBus

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "bridge" / "data" / "ulog"
LOGS = ("sample_px4_events.ulg", "sample_log_small.ulg")
RESULTS = ROOT / "bench" / "results" / "ulog.json"


def _timed(fn: Any) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def rates(path: Path, repeat: int) -> dict[str, Any]:
    def baseline() -> None:
        with open(path, "rb") as f:
            ULog(f, message_name_filter_list=list(TOPICS))

    published = [0]

    def publish(decoded: Any) -> None:
        with StatePublisher(InMemoryBus(), airspace="bench", operator_id="op-1") as pub:
            run_bridge(decoded, pub, threading.Event())
        published[0] = pub.published

    def bridge() -> None:
        publish(decode_ulog(load_ulog(path), "drone-a"))

    log = load_ulog(path)
    b, w, m = [], [], []
    for _ in range(repeat):
        b.append(_timed(baseline))
        w.append(_timed(bridge))
        m.append(_timed(lambda: publish(decode_ulog(log, "drone-a"))))
    n = len(decode_ulog(log, "drone-a").records)
    return {
        "file_bytes": path.stat().st_size,
        "position_records": n,
        "states": published[0],
        "baseline_pyulog_load_s": round(min(b), 4),
        "bridge_whole_s": round(min(w), 4),
        "bridge_whole_records_per_s": round(n / min(w)),
        "decode_and_publish_only_records_per_s": round(n / min(m)),
        "bridge_share_of_time_pct": round(100 * (min(w) - min(b)) / min(w), 1),
    }


def pacing(path: Path, speed: float) -> dict[str, Any]:
    decoded = decode_ulog(load_ulog(path), "drone-a")
    stamps = [t for t, out in decoded.records if not isinstance(out, Drop)]
    late_ms: list[float] = []
    t0: list[float] = []

    with StatePublisher(InMemoryBus(), airspace="bench", operator_id="op-1") as pub:
        done = [0]

        def on_progress(_pct: float) -> None:  # called after each record is handled
            if pub.published > done[0]:
                now = time.monotonic()
                if not t0:
                    t0.append(now)
                due = t0[0] + (stamps[done[0]] - stamps[0]) / 1e6 / speed
                late_ms.append((now - due) * 1e3)
                done[0] = pub.published

        run_bridge(decoded, pub, threading.Event(), speed=speed, on_progress=on_progress)
    late_ms = late_ms[1:]  # the first state defines the clock
    late_ms.sort()
    return {
        "speed": speed,
        "n": len(late_ms),
        "median_ms": round(statistics.median(late_ms), 3),
        "p99_ms": round(late_ms[int(0.99 * (len(late_ms) - 1))], 3),
        "max_ms": round(late_ms[-1], 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--speed", type=float, default=4.0)
    args = parser.parse_args()
    load = list(os.getloadavg())
    out: dict[str, Any] = {}
    for name in LOGS:
        out[name] = rates(DATA / name, args.repeat)
        print(name, out[name])
    pace = pacing(DATA / LOGS[0], args.speed)
    print("pacing", pace)
    write_results(
        RESULTS,
        {
            "benchmark": "ulog",
            "command": " ".join(["bench/bench_ulog.py", *sys.argv[1:]]),
            "logs": out,
            "pacing_lateness": pace,
            "machine": machine(load),
        },
    )


if __name__ == "__main__":
    main()
