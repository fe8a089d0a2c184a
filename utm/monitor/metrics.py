"""Prometheus text exposition (format 0.0.4) of the monitor's counters and gauges."""

from __future__ import annotations

import bisect
import threading
from collections.abc import Mapping

__all__ = ["CONTENT_TYPE", "Histogram", "render"]

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


class Histogram:
    """Cumulative histogram with fixed upper bounds (s), as Prometheus expects."""

    def __init__(self, bounds: tuple[float, ...] = (0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0)) -> None:
        self.bounds = bounds
        self.counts = [0] * (len(bounds) + 1)
        self.total = 0.0
        self.n = 0
        self._lock = threading.Lock()

    def observe(self, value: float) -> None:
        with self._lock:
            self.counts[bisect.bisect_left(self.bounds, value)] += 1
            self.total += value
            self.n += 1

    def lines(self, name: str) -> list[str]:
        with self._lock:
            out, acc = [], 0
            for bound, c in zip(self.bounds, self.counts, strict=False):
                acc += c
                out.append(f'{name}_bucket{{le="{bound:g}"}} {acc}')
            out.append(f'{name}_bucket{{le="+Inf"}} {self.n}')
            out.append(f"{name}_sum {self.total:.9g}")
            out.append(f"{name}_count {self.n}")
        return out


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def render(
    counters: Mapping[str, tuple[str, Mapping[str, float] | float]],
    gauges: Mapping[str, tuple[str, Mapping[str, float] | float]],
    histograms: Mapping[str, tuple[str, Histogram]],
    label: str = "kind",
) -> str:
    """Text of every metric.  Labelled families map a label value (of ``label``) to a number."""
    lines: list[str] = []
    for kind, family in (("counter", counters), ("gauge", gauges)):
        for name, (help_text, value) in sorted(family.items()):
            lines.append(f"# HELP {name} {help_text}")
            lines.append(f"# TYPE {name} {kind}")
            if isinstance(value, Mapping):
                for lv, v in sorted(value.items()):
                    lines.append(f'{name}{{{label}="{_escape(lv)}"}} {v:.10g}')
            else:
                lines.append(f"{name} {value:.10g}")
    for name, (help_text, hist) in sorted(histograms.items()):
        lines.append(f"# HELP {name} {help_text}")
        lines.append(f"# TYPE {name} histogram")
        lines.extend(hist.lines(name))
    return "\n".join(lines) + "\n"
