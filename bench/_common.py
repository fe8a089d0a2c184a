"""What every benchmark records beside its figures: the machine, its load, and the results file."""

from __future__ import annotations

import json
import os
import platform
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
