"""Benchmark: one conflict-monitor evaluation cycle for N vehicles, against an all-pairs numpy baseline.

Scenario (same for every N): a constant density of ``--density`` vehicles
per km^2 (default 25, a busy urban UTM layer) spread over a square whose
side grows with N, altitudes 30-150 m, 90 % UAVs (``l`` in {2, 5} 1/s,
``v_m`` 10-15 m/s) and 10 % non-cooperative obstacles, horizontal speeds up
to 15 m/s.  Policy ``recompute``: every candidate pair's radius comes from
:func:`utm.core.certify_pairs`; the uncertified proximity is 100 m, so the
k-d tree query radius is about 105 m.

Measured per N, median of ``--repeat`` cycles:

- ``ingest_s``: validating and applying one fresh state per vehicle;
- ``evaluate_s``: the cycle itself (tree, candidates, both directions, radii, states), wall time;
  ``evaluate_cpu_s`` the process CPU time of the same cycles (less sensitive to other load on
  the machine; numpy here is single-threaded, so CPU ~ wall on an idle machine);
- ``baseline_s``: the all-pairs approach of BlueSky's ``statebased.py``: N x N
  matrices of relative position and velocity, ``||e_o||`` for every directed
  pair, then the radius of the pairs under the largest threshold.  It needs
  several N x N float64 matrices (about 4 x 8 N^2 bytes at its peak), so it
  runs only for N <= ``--baseline-max`` (default 10,000: ~3.2 GB).

    .venv/bin/python bench/bench_monitor.py [--n 1000 3000 10000 100000] [--repeat 5]

Writes bench/results/monitor.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from utm.core import certify_pairs
from utm.monitor import Airspace, MonitorConfig, MonitorEngine, Observations, RegistrySnapshot, VehicleParams

RESULTS = Path(__file__).parent / "results" / "monitor.json"
S = 1_000_000_000
T0 = 1_800_000_000 * S


def fleet(n: int, density_per_km2: float, seed: int = 1) -> tuple[RegistrySnapshot, np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n / density_per_km2) * 1000.0)
    is_uav = rng.random(n) < 0.9
    vehicles = []
    for k in range(n):
        link = {"T_s": 0.1, "tau_dm": 0.2, "theta_m": 0.05, "b_o": 1.0, "v_bo": 0.5}
        if is_uav[k]:
            vehicles.append(
                VehicleParams(
                    f"v{k}",
                    True,
                    radius=1.0,
                    l=float(rng.choice([2.0, 5.0])),
                    v_m=float(rng.uniform(10, 15)),
                    b=1.0,
                    v_b=0.5,
                    **link,
                )
            )
        else:
            vehicles.append(VehicleParams(f"v{k}", False, radius=5.0, v_o=10.0, **link))
    pos = np.column_stack([rng.uniform(-side / 2, side / 2, (n, 2)), rng.uniform(30, 150, n)])
    heading = rng.uniform(0, 2 * np.pi, n)
    speed = rng.uniform(0, 15, n)
    vel = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), np.zeros(n)])
    return RegistrySnapshot(tuple(vehicles)), pos, vel, side


def batch(ids: list[str], seq: int, pos: np.ndarray, vel: np.ndarray) -> Observations:
    n = len(ids)
    t = T0 + seq * S // 10
    return Observations(
        ids, np.full(n, seq, np.int64), np.full(n, t, np.int64), np.full(n, t + S // 20, np.int64), pos, vel
    )


def all_pairs_baseline(engine: MonitorEngine, max_threshold: float) -> tuple[float, int]:
    """BlueSky-style: N x N matrices, every directed pair, then radii of those under the threshold."""
    n = len(engine.tracks)
    p, v = engine.tracks.pos[:n], engine.tracks.vel[:n]
    params = engine.params
    t0 = time.perf_counter()
    has_l = params.is_uav[:n] & params.complete[:n]
    inv_l = np.where(has_l, 1.0 / np.where(has_l, params.values["l"][:n], 1.0), 0.0)
    e2 = np.zeros((n, n))
    for axis in range(3):
        d = p[:, axis][:, None] - p[:, axis][None, :]
        d += (v[:, axis][:, None] - v[:, axis][None, :]) * inv_l[:, None]
        e2 += d * d
        del d
    np.fill_diagonal(e2, np.inf)
    e2[~params.is_uav[:n], :] = np.inf  # non-cooperative obstacles are never ownships
    own, obs = np.nonzero(e2 < max_threshold * max_threshold)
    if own.size:
        certify_pairs(params.fleet(n), own, obs)
    return time.perf_counter() - t0, int(own.size)


def run(n: int, repeat: int, density: float, baseline_max: int) -> dict[str, object]:
    snap, pos, vel, side = fleet(n, density)
    half = side / 2 + 1000
    cfg = MonitorConfig(policy="recompute", min_dwell_s=0.0, airspace=Airspace((-half, half), (-half, half), (0, 1000)))
    engine = MonitorEngine(cfg, snap)
    ids = [v.vehicle_id for v in snap.vehicles]
    ingest, evaluate, evaluate_cpu, candidates, pairs = [], [], [], [], []
    for k in range(repeat + 1):
        p = pos + vel * 0.1 * k
        obs = batch(ids, k, p, vel)
        t0 = time.perf_counter()
        engine.ingest(obs)
        t1, c1 = time.perf_counter(), time.process_time()
        res = engine.evaluate(T0 + k * S // 10 + S // 10)
        t2, c2 = time.perf_counter(), time.process_time()
        if k:  # the first cycle builds the tables
            ingest.append(t1 - t0)
            evaluate.append(t2 - t1)
            evaluate_cpu.append(c2 - c1)
            candidates.append(res.candidates)
            pairs.append(res.directed_pairs)
    out: dict[str, object] = {
        "n": n,
        "side_km": side / 1000,
        "ingest_s": float(np.median(ingest)),
        "evaluate_s": float(np.median(evaluate)),
        "evaluate_max_s": float(np.max(evaluate)),
        "evaluate_cpu_s": float(np.median(evaluate_cpu)),
        "candidates": int(np.median(candidates)),
        "directed_pairs": int(np.median(pairs)),
        "query_radius_m": res.query_radius_m,
    }
    if n <= baseline_max:
        times = []
        for _ in range(max(1, min(repeat, 3))):
            dt, hits = all_pairs_baseline(engine, res.query_radius_m)
            times.append(dt)
        out["baseline_s"] = float(np.median(times))
        out["baseline_pairs_under_threshold"] = hits
        out["speedup"] = out["baseline_s"] / out["evaluate_s"]  # type: ignore[operator]
    else:
        out["baseline_s"] = None
        out["baseline_note"] = f"not run: N x N float64 matrices need ~{4 * 8 * n * n / 1e9:.0f} GB"
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1000, 3000, 10000, 100000])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--density", type=float, default=25.0, help="vehicles per km^2")
    parser.add_argument("--baseline-max", type=int, default=10000)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    load_before = list(os.getloadavg())
    rows = []
    for n in args.n:
        row = run(n, args.repeat, args.density, args.baseline_max)
        rows.append(row)
        base = f"{row['baseline_s']:.4f} s, x{row['speedup']:.0f}" if row.get("baseline_s") else "not run"
        print(
            f"N={n:>7}: evaluate {row['evaluate_s'] * 1000:8.2f} ms  ingest {row['ingest_s'] * 1000:7.2f} ms  "
            f"candidates {row['candidates']:>7}  baseline {base}"
        )
    doc = {
        "benchmark": "monitor evaluation cycle vs all-pairs numpy (BlueSky statebased.py style)",
        "density_per_km2": args.density,
        "policy": "recompute",
        "repeat": args.repeat,
        "targets": {"evaluate_s_at_100000": 0.25, "speedup_at_3000": 30},
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "load_average_at_start": load_before,
            "load_average_at_end": list(os.getloadavg()),
        },
        "results": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
