"""Monte Carlo encounter throughput: the batched flyer against sim_agents' Engine, one encounter at a time.

Both fly the same straight-obstacle encounters (Engine: one two-vehicle
scenario per encounter, :func:`utm.paper.crosscheck.encounter_scenario`;
batch: :func:`utm.paper.batch.fly` on all at once).  Writes
``bench/results/montecarlo.json``.  Run briefly: ``python bench/bench_montecarlo.py``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from sim_agents import Engine
from utm.paper.batch import STRAIGHT, fly
from utm.paper.crosscheck import encounter_scenario
from utm.paper.encounters import sample_encounters


def main(batch_sizes: tuple[int, ...], baseline: int, duration: float, out: Path) -> dict[str, object]:
    rows = []
    for M in batch_sizes:
        enc = sample_encounters("certified", M, 1, duration=duration)
        straight = np.flatnonzero(enc.behaviour == STRAIGHT)
        enc = replace(enc, behaviour=np.full(M, STRAIGHT))  # straight obstacles only: the engine can fly them
        t = time.perf_counter()
        fly(enc)
        rows.append({"encounters": M, "batched_s": time.perf_counter() - t})
    enc = replace(sample_encounters("certified", baseline, 1, duration=duration), behaviour=np.full(baseline, STRAIGHT))
    t = time.perf_counter()
    for m in range(baseline):
        Engine(encounter_scenario(enc, m)).run()
    per_encounter = (time.perf_counter() - t) / baseline
    for row in rows:
        row["engine_one_at_a_time_s_extrapolated"] = per_encounter * int(row["encounters"])
        row["speedup"] = row["engine_one_at_a_time_s_extrapolated"] / row["batched_s"]
    result: dict[str, object] = {
        "what": "seconds to fly N two-body encounters of simulated duration_s at step step_s",
        "duration_s": duration,
        "step_s": enc.h,
        "engine_per_encounter_s": per_encounter,
        "engine_baseline_encounters": baseline,
        "rows": rows,
        "machine": platform.platform(),
        "note": f"{len(straight)} of the last batch were straight in the draw; all flown straight here",
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--baseline", type=int, default=10, help="encounters flown one at a time by the Engine")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "montecarlo.json")
    args = parser.parse_args()
    print(json.dumps(main(tuple(args.sizes), args.baseline, args.duration, args.out), indent=2))
