"""Benchmark: the MCAP audit recorder's throughput and what it costs the process that feeds it.

Targets (issue 5): 200,000 messages/s written; under 10 % of one core at
100,000 messages/s.  Real files, zstd chunks, fsync every flush, the
Foxglove scene on; each measurement has its baseline in the same run:

1. ``writers``: the file writer alone, the ``mcap`` package's ``Writer``
   (one ``add_message`` per message, what the recorder used before) against
   :class:`utm.audit.mcapbatch.BatchWriter` (batches of 5,000) on the same
   messages: CPU per message and the ratio.
2. ``throughput``: producers push pre-encoded VehicleState payloads of
   1,000 vehicles as fast as they can, one ``record()`` call per message;
   messages written per second of wall time, from the first call until
   the file is finished.
3. ``paced_monitor_cycles``: 100,000 messages/s as ``utm serve`` hands them
   over: every 100 ms the monitor's cycle of 10,000 received samples with
   the send times it decoded (``record_received``) and its clock marker.
   Process CPU with the recorder minus the same loop feeding a no-op sink
   (the baseline), as a fraction of one core over the wall time; the
   median over ``--rounds`` baseline/recorder pairs run back to back.
4. ``paced_per_message``: 100,000 messages/s as the standalone ``utm
   record`` gets them: one ``record()`` per Zenoh sample, in 10 ms bursts,
   send time left to the writer thread to read from the payload.
5. ``paced_batched``: 100,000 states/s as a fleet gateway sends them
   (StateBatch of 100 states, 1,000 messages/s).

    .venv/bin/python bench/bench_recorder.py [--seconds 3] [--rounds 3] [--throughput-n 400000]

Writes bench/results/recorder.json.
"""

from __future__ import annotations

import argparse
import io
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from _common import machine, write_results  # bench/ is on sys.path when a script runs
from mcap.writer import CompressionType, IndexType, Writer

from utm.audit import Recorder, RecorderConfig
from utm.audit.mcapbatch import BatchWriter
from utm.transport import Received
from utm.wire import StateBatch, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame

RESULTS = Path(__file__).parent / "results" / "recorder.json"
AIR = "bench"
FRAME = EnuFrame(47.0, 8.0, 400.0)
T0 = 1_800_000_000_000_000_000

Item = tuple[str, bytes, int, int]
Feeder = Callable[[Recorder | None, int, int], int]
"""``feed(recorder_or_None, burst_index, now_ns) -> messages``: one burst; ``None`` = the no-op baseline."""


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
            out.append((keys.state_key(AIR, "op", vid), encode(s, validate=False), send + 5_000_000, send))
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
            out.append(
                (keys.batch_key(AIR, "op", f"f{f}"), payload, T0 + k * 100_000_000 + 5_000_000, T0 + k * 100_000_000)
            )
    return out


def config(out: Path) -> RecorderConfig:
    return RecorderConfig(out_dir=out, airspace=AIR, frame=FRAME, flush_interval_s=1.0, queue_max=2_000_000)


def writers(items: list[Item], batch: int = 5000) -> dict[str, Any]:
    """CPU per message of the mcap package's Writer and of BatchWriter on the same messages (no recorder)."""
    channels = {t: i + 1 for i, t in enumerate(dict.fromkeys(t for t, _, _, _ in items))}

    def reference() -> bytes:
        out = io.BytesIO()
        w = Writer(out, compression=CompressionType.ZSTD, index_types=IndexType.ALL)
        w.start(library="bench")
        for topic in channels:
            w.register_channel(topic, "json", 0)
        for topic, payload, log, pub in items:
            w.add_message(channels[topic], log, payload, pub, 0)
        w.finish()  # type: ignore[no-untyped-call]
        return out.getvalue()

    def batched() -> bytes:
        out = io.BytesIO()
        w = BatchWriter(out)  # zstd level 3, as Writer
        w.start(library="bench")
        for topic in channels:
            w.register_channel(topic, "json", 0)
        for i in range(0, len(items), batch):
            rows = items[i : i + batch]
            ids = np.fromiter((channels[t] for t, _, _, _ in rows), np.uint16, len(rows))
            w.add_messages(
                ids,
                np.fromiter((r[2] for r in rows), np.uint64, len(rows)),
                np.fromiter((r[3] for r in rows), np.uint64, len(rows)),
                np.zeros(len(rows), np.uint32),
                [r[1] for r in rows],
            )
        w.finish()
        return out.getvalue()

    def cpu(fn: Callable[[], bytes]) -> tuple[float, bytes]:
        c0 = time.process_time()
        data = fn()
        return time.process_time() - c0, data

    ref_s, ref_data = cpu(reference)
    new_s, new_data = cpu(batched)
    n = len(items)
    return {
        "messages": n,
        "mcap_writer_us_per_message": 1e6 * ref_s / n,
        "batch_writer_us_per_message": 1e6 * new_s / n,
        "speedup": ref_s / new_s,
        "bytes": len(new_data),
        "identical_files": ref_data == new_data,
        "note": "BatchWriter's input columns are built per batch inside the timed part; no scene, sequences 0",
    }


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


def paced(feed: Feeder, burst_s: float, seconds: float, rec: Recorder | None) -> dict[str, float]:
    """Call ``feed`` every ``burst_s`` for ``seconds``; messages, process CPU and wall time."""
    n_bursts = int(seconds / burst_s)
    sent = 0
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for b in range(n_bursts):
        sent += feed(rec, b, time.time_ns())
        delay = wall0 + (b + 1) * burst_s - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    return {"messages": sent, "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0}


def paced_pair(feed: Feeder, burst_s: float, seconds: float, out: Path, rounds: int) -> dict[str, Any]:
    """``rounds`` pairs of runs, each the no-op baseline then the recorder, back to back; medians over the pairs.

    The machine is shared: one pair can land on a busy second and a single
    difference of two process CPU times swings by several points.  Pairing
    each recorder run with a baseline just before it, and taking the median
    over the pairs, is what holds.
    """
    pairs = []
    for k in range(rounds):
        base = paced(feed, burst_s, seconds, None)
        rec = Recorder(config(out / str(k)))
        rec.start()
        cpu0 = time.process_time()
        run = paced(feed, burst_s, seconds, rec)
        stats = rec.stop(timeout_s=300)
        cpu_total = time.process_time() - cpu0  # includes writing the backlog and the summary at stop
        size = sum(p.stat().st_size for p in stats.files)
        pairs.append(
            {
                "achieved_messages_per_s": run["messages"] / run["wall_s"],
                "baseline_cpu_s": base["cpu_s"],
                "recorder_cpu_s": cpu_total,
                "seconds": run["wall_s"],
                "recorder_core_fraction": (cpu_total - base["cpu_s"]) / run["wall_s"],
                "writer_thread_cpu_s": rec.writer_cpu_s,
                "writer_thread_core_fraction": rec.writer_cpu_s / run["wall_s"],
                "written": stats.written,
                "dropped": stats.dropped,
                "bytes_per_message": size / max(1, stats.written),
            }
        )
    median = {key: float(np.median([p[key] for p in pairs])) for key in pairs[0]}
    return median | {
        "rounds": rounds,
        "recorder_core_fractions": [p["recorder_core_fraction"] for p in pairs],
        "writer_thread_core_fractions": [p["writer_thread_core_fraction"] for p in pairs],
        "dropped": sum(p["dropped"] for p in pairs),
        "note": "medians over the rounds; each round is a baseline run then a recorder run, back to back",
    }


def monitor_cycles(items: list[Item], per_cycle: int) -> Feeder:
    """The in-service hand-off: a cycle's received samples (as the Zenoh bus makes them) plus its clock marker."""
    clock_topic = f"utm/v2/{AIR}/audit/clock"
    n = len(items)

    def feed(rec: Recorder | None, b: int, now: int) -> int:
        start = (b * per_cycle) % n
        # what the bus delivers: a fresh bytes copy of each payload (zenoh's to_bytes()) and the receive time
        rows = [Received(t, bytes(memoryview(p)), now) for t, p, _, _ in items[start : start + per_cycle]]
        send = [s for _, _, _, s in items[start : start + per_cycle]]  # what the monitor's decode read
        if rec is not None:
            rec.record_received(rows, send)
            rec.record(clock_topic, b'{"at_ns":%d,"samples":%d,"index":%d}' % (now, len(rows), b), now, now)
        return len(rows) + 1

    return feed


def per_message(items: list[Item], per_burst: int) -> Feeder:
    """The standalone recorder's Zenoh callback, one call per sample, send time left to the writer thread."""
    n = len(items)

    def feed(rec: Recorder | None, b: int, now: int) -> int:
        start = (b * per_burst) % n
        burst = items[start : start + per_burst]
        if rec is None:
            for topic, payload, _, _ in burst:
                _noop(topic, payload, now, None)
        else:
            record = rec.record
            for topic, payload, _, _ in burst:
                record(topic, payload, now, None)
        return len(burst)

    return feed


def _noop(topic: str, payload: bytes, log_ns: int, pub_ns: int | None) -> bool:
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--rounds", type=int, default=3, help="baseline/recorder pairs per paced arm")
    parser.add_argument("--throughput-n", type=int, default=400_000)
    parser.add_argument("--vehicles", type=int, default=1000)
    args = parser.parse_args()
    load = list(os.getloadavg())
    ticks = max(10, args.throughput_n // args.vehicles)
    items = state_items(args.vehicles, ticks)
    batches = batch_items(10_000, 100, 3)
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as tmp:
        root = Path(tmp)
        result: dict[str, Any] = {
            "benchmark": "recorder",
            "payload_bytes": len(items[0][1]),
            "writers": writers(items[:200_000]),
            "throughput": throughput(items, root / "t"),
            "paced_monitor_cycles": paced_pair(
                monitor_cycles(items, 10_000), 0.1, args.seconds, root / "m", args.rounds
            )
            | {"target_messages_per_s": 100_000, "samples_per_cycle": 10_000, "cycle_s": 0.1},
            "paced_per_message": paced_pair(per_message(items, 1000), 0.01, args.seconds, root / "p", args.rounds)
            | {"target_messages_per_s": 100_000},
            "paced_batched": paced_pair(per_message(batches, 10), 0.01, args.seconds, root / "b", args.rounds)
            | {"target_messages_per_s": 1000, "states_per_message": 100, "states_per_s": 100_000},
        }
    result.update(machine(load))  # after the runs: the load average at the end is the one after them
    write_results(RESULTS, result)
    for name in ("paced_monitor_cycles", "paced_per_message", "paced_batched"):
        r = result[name]
        print(
            f"{name}: {r['achieved_messages_per_s']:,.0f} msg/s, {100 * r['recorder_core_fraction']:.1f} % of a core"
            f" (writer thread {100 * r['writer_thread_core_fraction']:.1f} %), median of {r['rounds']}"
        )
    print(f"throughput: {result['throughput']['messages_per_s']:,.0f} msg/s")


if __name__ == "__main__":
    main()
