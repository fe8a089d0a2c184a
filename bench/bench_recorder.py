"""Benchmark: the MCAP audit recorder's throughput and what it costs the process that feeds it.

Targets (issue 5): 200,000 messages/s written; under 10 % of one core at
100,000 messages/s.  Three measurements, each with its baseline in the same
run (real files, zstd chunks, fsync every flush, Foxglove scene on):

1. ``throughput``: producers push pre-encoded VehicleState payloads of
   1,000 vehicles as fast as they can; messages written per second of wall
   time, from the first ``record()`` until the file is finished.
2. ``paced_per_message``: 100,000 individual messages/s for ``--seconds``;
   process CPU time with the recorder minus the same paced loop feeding a
   no-op sink (the baseline), as a fraction of one core; and the writer
   thread's own CPU time.
3. ``paced_batched``: the same 100,000 states/s as a fleet gateway sends
   them (StateBatch of 100 states, 1,000 messages/s).

    .venv/bin/python bench/bench_recorder.py [--seconds 3] [--throughput-n 400000]

Writes bench/results/recorder.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from utm.audit import Recorder, RecorderConfig
from utm.wire import StateBatch, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame

RESULTS = Path(__file__).parent / "results" / "recorder.json"
AIR = "bench"
FRAME = EnuFrame(47.0, 8.0, 400.0)
T0 = 1_800_000_000_000_000_000

Item = tuple[str, bytes, int, int]


def state_items(n_vehicles: int, ticks: int) -> list[Item]:
    """``ticks`` rounds of one broadcast per vehicle, pre-encoded (the recorder never encodes them)."""
    out = []
    for k in range(ticks):
        for v in range(n_vehicles):
            vid = f"v{v:05d}"
            send = T0 + k * 100_000_000 + v
            s = VehicleState(
                vid, k, send, 47.0 + v * 1e-5, 8.0 + k * 1e-6, 420.0, 5.0, 0.0, 0.0, "HA3m", None, "SA1mps"
            )
            out.append((keys.state_key(AIR, vid), encode(s, validate=False), send + 5_000_000, send))
    return out


def batch_items(n_vehicles: int, per_batch: int, ticks: int) -> list[Item]:
    out = []
    for k in range(ticks):
        for f in range(n_vehicles // per_batch):
            states = [
                VehicleState(f"f{f}-{i}", k, T0 + k * 100_000_000, 47.0 + i * 1e-5, 8.0, 420.0, 5.0, 0.0, 0.0)
                for i in range(per_batch)
            ]
            payload = encode(StateBatch(f"f{f}", states), validate=False)
            out.append((keys.batch_key(AIR, f"f{f}"), payload, T0 + k * 100_000_000 + 5_000_000, T0 + k * 100_000_000))
    return out


def config(out: Path) -> RecorderConfig:
    return RecorderConfig(out_dir=out, airspace=AIR, frame=FRAME, flush_interval_s=1.0, queue_max=2_000_000)


def throughput(items: list[Item], out: Path) -> dict[str, Any]:
    rec = Recorder(config(out))
    rec.start()
    record = rec.record
    t0 = time.perf_counter()
    for item in items:
        record(*item)
    t_fed = time.perf_counter()
    stats = rec.stop(timeout_s=300)
    t1 = time.perf_counter()
    size = sum(p.stat().st_size for p in stats.files)
    return {
        "messages": stats.written,
        "dropped": stats.dropped,
        "feed_seconds": t_fed - t0,
        "seconds": t1 - t0,
        "messages_per_s": stats.written / (t1 - t0),
        "writer_thread_cpu_s": rec.writer_cpu_s,
        "writer_cpu_us_per_message": 1e6 * rec.writer_cpu_s / max(1, stats.written),
        "bytes": size,
        "bytes_per_message": size / max(1, stats.written),
    }


def paced(
    items: list[Item], rate_hz: float, seconds: float, sink: Callable[[str, bytes, int, int], bool]
) -> dict[str, float]:
    """Feed ``items`` (cycled) at ``rate_hz`` messages/s for ``seconds``, in 10 ms bursts; CPU and wall time.

    Log times are the wall clock at each burst, as a live recorder stamps them.
    """
    per_burst = max(1, int(rate_hz / 100))
    n_bursts = int(seconds * 100)
    n = len(items)
    i = 0
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for b in range(n_bursts):
        now = time.time_ns()  # the receive time, as a live recorder stamps it
        for _ in range(per_burst):
            topic, payload, _, pub = items[i % n]
            sink(topic, payload, now, pub)
            i += 1
        delay = wall0 + (b + 1) * 0.01 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    return {"messages": i, "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0}


def paced_pair(items: list[Item], rate_hz: float, seconds: float, out: Path) -> dict[str, Any]:
    def noop(topic: str, payload: bytes, log_ns: int, pub_ns: int) -> bool:
        return True

    base = paced(items, rate_hz, seconds, noop)
    rec = Recorder(config(out))
    rec.start()
    cpu0 = time.process_time()
    run = paced(items, rate_hz, seconds, rec.record)
    stats = rec.stop(timeout_s=300)
    cpu_total = time.process_time() - cpu0  # includes writing the backlog and the summary at stop
    extra_cpu = cpu_total - base["cpu_s"]
    return {
        "target_messages_per_s": rate_hz,
        "achieved_messages_per_s": run["messages"] / run["wall_s"],
        "baseline_cpu_s": base["cpu_s"],
        "recorder_cpu_s": cpu_total,
        "seconds": run["wall_s"],
        "recorder_core_fraction": extra_cpu / run["wall_s"],
        "writer_thread_cpu_s": rec.writer_cpu_s,
        "writer_thread_core_fraction": rec.writer_cpu_s / run["wall_s"],
        "written": stats.written,
        "dropped": stats.dropped,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--throughput-n", type=int, default=400_000)
    parser.add_argument("--vehicles", type=int, default=1000)
    args = parser.parse_args()
    ticks = max(1, args.throughput_n // args.vehicles)
    items = state_items(args.vehicles, ticks)
    batches = batch_items(10_000, 100, 3)
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as tmp:
        root = Path(tmp)
        result = {
            "benchmark": "recorder",
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpus": __import__("os").cpu_count(),
            "payload_bytes": len(items[0][1]),
            "throughput": throughput(items, root / "t"),
            "paced_per_message": paced_pair(items, 100_000.0, args.seconds, root / "p"),
            "paced_batched": paced_pair(batches, 1_000.0, args.seconds, root / "b")
            | {"states_per_message": 100, "states_per_s": 100_000},
        }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
