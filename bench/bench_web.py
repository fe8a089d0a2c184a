"""Benchmark: what the live page costs the service per broadcast tick, for N vehicles, against a JSON baseline.

Fleet as in ``bench/bench_monitor.py`` (25 vehicles per km^2, 90 % UAVs,
``recompute`` policy), one state per vehicle ingested and one cycle
evaluated, then per N, median of ``--repeat``:

- ``picture_s``: :func:`utm.monitor.picture.take_picture`, i.e. what the
  monitor thread spends per tick while a page watches (at most once per
  monitor period; nothing when nobody watches);
- ``frame_s`` / ``frame_bytes``: encoding the binary track frame
  (:class:`utm.web.protocol.FrameEncoder`, once per tick for all read-all viewers);
- ``json_s`` / ``json_bytes``: the **baseline**, the same per-vehicle data as
  a JSON array of objects (id, position, velocity, radii, age, flags), the
  usual way a dashboard stream is written, encoded with ``msgspec`` (a fast encoder);
- ``status_s``: the JSON status message (open conflicts) for that picture.

    .venv/bin/python bench/bench_web.py [--n 1000 10000 100000] [--repeat 7]

Writes bench/results/web.json.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_results  # bench/ is on sys.path when a script runs
from bench_monitor import T0, batch, fleet

from utm.api.auth import Principal
from utm.monitor import Airspace, MonitorConfig, MonitorEngine
from utm.monitor.picture import take_picture
from utm.web.access import Viewer
from utm.web.protocol import FrameEncoder, status_message

RESULTS = Path(__file__).parent / "results" / "web.json"
S = 1_000_000_000


def _median(fn: Any, repeat: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _json_baseline(pic: Any) -> bytes:
    ids = pic.ids
    rows = [
        {
            "id": ids[int(r)],
            "x": float(p[0]),
            "y": float(p[1]),
            "z": float(p[2]),
            "vx": float(v[0]),
            "vy": float(v[1]),
            "vz": float(v[2]),
            "radius": float(rad),
            "r_s": None if np.isnan(rs) else float(rs),
            "age": float(a),
            "flags": int(f),
        }
        for r, p, v, rad, rs, a, f in zip(
            pic.rows, pic.pos, pic.vel, pic.radius, pic.r_s_max, pic.age_s, pic.flags, strict=True
        )
    ]
    return msgspec.json.encode(rows)


def run(n: int, repeat: int, density: float) -> dict[str, Any]:
    snap, pos, vel, side = fleet(n, density)
    half = side / 2 + 1000
    cfg = MonitorConfig(policy="recompute", airspace=Airspace((-half, half), (-half, half), (-500, 10_000)))
    engine = MonitorEngine(cfg, snap)
    ids = [v.vehicle_id for v in snap.vehicles]
    engine.ingest(batch(ids, 1, pos, vel))
    now = T0 + S // 10 + S // 10
    engine.evaluate(now)
    picture_s, pic = _median(lambda: take_picture(engine, now), repeat)
    viewer = Viewer(Principal("bench", "auditor", None), None)
    frame_s, frame = _median(lambda: FrameEncoder().frame(pic, viewer, seq=0), repeat)
    json_s, doc = _median(lambda: _json_baseline(pic), repeat)
    status_s, status = _median(lambda: msgspec.json.encode(status_message(pic, viewer, None)), repeat)
    return {
        "n": n,
        "tracks_in_picture": len(pic),
        "open_conflicts": len(pic.conflicts.kind),
        "picture_s": picture_s,
        "frame_s": frame_s,
        "frame_bytes": len(frame),
        "json_s": json_s,
        "json_bytes": len(doc),
        "encode_speedup": json_s / frame_s,
        "size_ratio": len(doc) / len(frame),
        "status_s": status_s,
        "status_bytes": len(status),
        "tick_cost_at_10_hz_cpu_fraction": 10 * (picture_s + frame_s + status_s),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1000, 10_000, 100_000])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--density", type=float, default=25.0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    load_before = list(os.getloadavg())
    rows = []
    for n in args.n:
        row = run(n, args.repeat, args.density)
        rows.append(row)
        print(
            f"N={n:>7}: picture {row['picture_s'] * 1e3:7.2f} ms  frame {row['frame_s'] * 1e3:6.2f} ms "
            f"({row['frame_bytes'] / 1e3:8.1f} kB)  json baseline {row['json_s'] * 1e3:8.2f} ms "
            f"({row['json_bytes'] / 1e3:8.1f} kB)  status {row['status_s'] * 1e3:6.2f} ms"
        )
    doc = {
        "benchmark": "live page per tick: monitor picture, binary frame vs JSON objects baseline, status",
        "density_per_km2": args.density,
        "repeat": args.repeat,
        "machine": machine(load_before),
        "results": rows,
    }
    write_results(args.out, doc)


if __name__ == "__main__":
    main()
