"""What every benchmark records beside its figures: the machine, its load, the results file; latency percentiles."""

from __future__ import annotations

import json
import os
import platform
import signal
import statistics
import subprocess
from pathlib import Path
from typing import Any


def machine(load_before: Any) -> dict[str, Any]:
    """Python, cores, platform and the load average before and now (the machine is shared)."""
    return {
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "load_average_at_start": load_before,
        "load_average_at_end": list(os.getloadavg()),
    }


def write_results(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {path}")


def latency_percentiles_ms(xs: list[float]) -> dict[str, float]:
    """Count, median, p90, p99 and max of latencies already in ms (the bridges' benches report these)."""
    xs = sorted(xs)
    return {
        "n": len(xs),
        "median_ms": round(statistics.median(xs), 3),
        "p90_ms": round(xs[int(0.9 * (len(xs) - 1))], 3),
        "p99_ms": round(xs[int(0.99 * (len(xs) - 1))], 3),
        "max_ms": round(xs[-1], 3),
    }


def interrupt(proc: subprocess.Popen[Any], timeout: float = 20.0) -> None:
    """Stop a child we started: SIGINT (a clean stop), then SIGKILL if it has not exited after ``timeout`` s."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
