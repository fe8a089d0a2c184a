"""Benchmark: what an altitude conversion (utm.wire.datum) costs a bridge, against PROJ called bare.

- MSL -> ellipsoid, one state at a time (``Geoid.msl_to_ellipsoid``, what a
  bridge calls per message), against the baseline in the same run: the same
  PROJ pipeline's ``Transformer.transform`` on scalars with no validation.
- The geoid height on arrays (``Geoid.heights``, 100,000 points) against the
  bare transform on the same arrays.
- Barometric -> ellipsoid with the aircraft's own difference (pure Python).

Rounds alternate between the measured call and its baseline; medians are
reported.  The budget: a bridge at 20,000 messages/s has 50 us per message.

    .venv/bin/python bench/bench_datum.py [--n 20000] [--rounds 5]

Writes bench/results/datum.json.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _common import machine, write_results  # bench/ is on sys.path when a script runs

from utm.wire.datum import baro_to_ellipsoid, load_geoid

RESULTS = Path(__file__).parent / "results" / "datum.json"


def _per_call_us(fn: Callable[[], None], n: int) -> float:
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) / n * 1e6


def main(n: int, rounds: int) -> dict[str, object]:
    load = list(os.getloadavg())
    geoid = load_geoid()
    bare = geoid._transformer  # the same pipeline, called without utm's checks
    rng = np.random.default_rng(1)
    lat = rng.uniform(45.8, 47.8, n)  # Switzerland and around: where the default airspace is
    lon = rng.uniform(5.9, 10.5, n)
    alt = rng.uniform(300.0, 3000.0, n)
    pts = list(zip(lat.tolist(), lon.tolist(), alt.tolist(), strict=True))
    big_lat, big_lon = rng.uniform(-89.0, 89.0, 100_000), rng.uniform(-179.0, 179.0, 100_000)

    def utm_scalar() -> None:
        for la, lo, h in pts:
            geoid.msl_to_ellipsoid(la, lo, h)

    def bare_scalar() -> None:
        for la, lo, h in pts:
            bare.transform(lo, la, h)

    def utm_arrays() -> None:
        geoid.heights(big_lat, big_lon)

    def bare_arrays() -> None:
        bare.transform(big_lon, big_lat, np.zeros_like(big_lat))

    def baro() -> None:
        for _, _, h in pts:
            baro_to_ellipsoid(h, geo_minus_baro=45.0, difference_age_s=1.0)

    runs: dict[str, list[float]] = {k: [] for k in ("utm_scalar", "bare_scalar", "utm_arrays", "bare_arrays", "baro")}
    for _ in range(rounds):
        runs["utm_scalar"].append(_per_call_us(utm_scalar, n))
        runs["bare_scalar"].append(_per_call_us(bare_scalar, n))
        runs["utm_arrays"].append(_per_call_us(utm_arrays, 100_000))
        runs["bare_arrays"].append(_per_call_us(bare_arrays, 100_000))
        runs["baro"].append(_per_call_us(baro, n))
    med = {k: statistics.median(v) for k, v in runs.items()}
    doc: dict[str, object] = {
        "command": f"python bench/bench_datum.py --n {n} --rounds {rounds}",
        "grid": str(geoid.path),
        "machine": machine(load),
        "per_call_us_median": {k: round(v, 3) for k, v in med.items()},
        "per_call_us_all": {k: [round(x, 3) for x in v] for k, v in runs.items()},
        "msl_to_ellipsoid_vs_bare_proj": round(med["utm_scalar"] / med["bare_scalar"], 2),
        "heights_arrays_vs_bare_proj": round(med["utm_arrays"] / med["bare_arrays"], 2),
        "msl_conversions_per_s": round(1e6 / med["utm_scalar"]),
        "share_of_a_20000_msg_per_s_budget": round(med["utm_scalar"] / 50.0, 3),
    }
    return doc


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20_000)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    result = main(a.n, a.rounds)
    for k, v in result.items():
        if k not in ("per_call_us_all", "machine"):
            print(f"{k}: {v}")
    write_results(RESULTS, result)
