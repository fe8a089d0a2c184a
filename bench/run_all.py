"""Run every benchmark one after the other (``make bench``); each writes its own bench/results/*.json.

    .venv/bin/python bench/run_all.py [--skip registry ...]

They run in sequence because the machine has two cores and the benchmarks measure it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent

# script name -> arguments (the figures quoted in the README)
BENCHMARKS: dict[str, list[str]] = {
    "core": [],
    "wire": [],
    "api": ["--duration", "6"],
    "monitor": ["--repeat", "5"],
    "monitor-thresholds": ["--thresholds", "--repeat", "15"],
    "monitor-guards": ["--guards", "--repeat", "15"],
    "monitor-ingest": ["--ingest", "--vehicles", "10000", "--seconds", "15"],
    "sim": [],
    "monitor-recording": ["--ingest", "--record", "--vehicles", "10000", "--seconds", "15"],
    "recorder": ["--seconds", "6", "--rounds", "5", "--throughput-n", "300000"],
    "web": [],
    "registry": ["--n", "1000"],
    "fleet_job": ["--n", "1000"],
    "bus": ["--rounds", "10"],
    "adsb": [],
    "mavlink": [],
    "ulog": [],
    "rid": [],
    "linkstats": [],
    "tiles": ["--seconds", "15"],
    "size": ["--vehicles", "25000", "50000", "100000", "200000", "--all"],
    "size-profile": ["--profile", "100000"],
    "size-subscriptions": ["--subscriptions", "1", "10", "100", "1000", "3000"],
    "size-link-rows": ["--link-rows", "3000"],  # PostgreSQL too with UTM_TEST_POSTGRES_URL
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip", nargs="*", default=[], choices=sorted(BENCHMARKS))
    args = parser.parse_args()
    failed = []
    for name, extra in BENCHMARKS.items():
        if name in args.skip:
            continue
        script = HERE / f"bench_{name.split('-')[0]}.py"
        print(f"== {name}: {script.name} {' '.join(extra)}", flush=True)
        t0 = time.monotonic()
        if subprocess.run([sys.executable, str(script), *extra]).returncode != 0:
            failed.append(name)
        print(f"== {name}: {time.monotonic() - t0:.0f} s", flush=True)
    if failed:
        print("failed: " + ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
