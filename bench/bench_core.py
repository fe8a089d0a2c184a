"""Benchmark: certify every directed pair of a 1,000-vehicle fleet (999,000 pairs).

Target (issue 2): under 0.5 s of core compute.  Baseline, in the same run:
the scalar call made pair by pair (timed on a sample and scaled), which is
what a per-row loop over a certificate table would cost.

    .venv/bin/python bench/bench_core.py [--n 1000] [--repeat 5]

Writes bench/results/core.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from utm.core import Fleet, RadiusInputs, certify, certify_fleet

RESULTS = Path(__file__).parent / "results" / "core.json"


def random_fleet(n: int, seed: int = 1) -> Fleet:
    rng = np.random.default_rng(seed)
    return Fleet(
        is_uav=np.ones(n, dtype=bool),
        radius=rng.uniform(0.2, 5.0, n),
        l=rng.uniform(1.0, 6.0, n),
        v_m=rng.uniform(2.0, 20.0, n),
        b=rng.uniform(0.0, 3.0, n),
        v_b=rng.uniform(0.0, 1.0, n),
        v_o=np.zeros(n),
        T_s=rng.choice([0.01, 0.1, 1.0], n),
        tau_dm=rng.uniform(0.0, 2.0, n),
        theta_m=rng.uniform(0.0, 0.3, n),
        b_o=rng.uniform(0.0, 3.0, n),
        v_bo=rng.uniform(0.0, 1.0, n),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--baseline-sample", type=int, default=5000)
    args = parser.parse_args()

    fleet = random_fleet(args.n)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        pairs = certify_fleet(fleet)
        times.append(time.perf_counter() - t0)
    n_pairs = int(pairs.ownship.size)

    k = min(args.baseline_sample, n_pairs)
    t0 = time.perf_counter()
    for i, j, v_o in zip(pairs.ownship[:k], pairs.obstacle[:k], pairs.v_o[:k], strict=True):
        certify(
            RadiusInputs(
                r_m=float(fleet.radius[i]),
                l=float(fleet.l[i]),
                v_m=float(fleet.v_m[i]),
                b=float(fleet.b[i]),
                v_b=float(fleet.v_b[i]),
                r_o=float(fleet.radius[j]),
                v_o=float(v_o),
                b_o=float(fleet.b_o[j]),
                v_bo=float(fleet.v_bo[j]),
                T_s=float(fleet.T_s[j]),
                tau_dm=float(fleet.tau_dm[j]),
                theta_m=float(fleet.theta_m[j]),
            )
        )
    scalar_per_pair = (time.perf_counter() - t0) / k

    result = {
        "benchmark": "certify_fleet",
        "machine": platform.processor() or platform.machine(),
        "vehicles": args.n,
        "pairs": n_pairs,
        "vectorised_s_min": min(times),
        "vectorised_s_median": float(np.median(times)),
        "target_s": 0.5,
        "baseline": "scalar certify() per pair, timed on a sample and scaled",
        "baseline_sample_pairs": k,
        "baseline_s_estimated": scalar_per_pair * n_pairs,
        "speedup": scalar_per_pair * n_pairs / min(times),
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
