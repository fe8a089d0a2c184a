"""Matplotlib (Agg) figures in the paper's style: distances against their thresholds over time.

Figures are written as PNG at a modest dpi so each committed file stays
well under 200 KB.  Nothing here runs at import: the Agg backend is chosen
when a figure is made.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sim_agents.dynamics import FloatArray

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["DPI", "distance_figure", "new_figure", "save"]

DPI = 90


def new_figure(width: float = 7.0, height: float = 3.2, ncols: int = 1, nrows: int = 1) -> tuple[Figure, np.ndarray]:
    """A figure with an array of axes, on the Agg canvas (no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(np.asarray(fig.subplots(nrows, ncols, squeeze=False)).ravel())
    return fig, axes


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as PNG at :data:`DPI` and return the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def distance_figure(
    t: FloatArray,
    true_distance: FloatArray,
    e_o: FloatArray,
    r_m_plus_r_o: float,
    r_s_plus_r_o: float,
    title: str,
    path: Path,
    *,
    xi_tilde: FloatArray | None = None,
    minimum: bool = False,
) -> Path:
    """True distance and ``||e_o||`` (m) against ``r_m + r_o`` and ``r_s + r_o`` over ``t`` (s), as Fig. mindistance."""
    fig, (ax,) = new_figure()
    pre = "min " if minimum else ""
    ax.plot(t, true_distance, color="tab:blue", lw=1.2, label=f"{pre}true distance ||p - p_o||")
    ax.plot(t, e_o, color="tab:red", lw=1.0, label=f"{pre}||e_o|| (estimated filtered)")
    if xi_tilde is not None:
        ax.plot(t, xi_tilde, color="tab:gray", lw=0.8, ls=":", label=f"{pre}||xi - xi_o|| (true filtered)")
    ax.axhline(r_s_plus_r_o, color="tab:red", ls="--", lw=0.9, label=f"r_s + r_o = {r_s_plus_r_o:.2f} m")
    ax.axhline(r_m_plus_r_o, color="tab:blue", ls="--", lw=0.9, label=f"r_m + r_o = {r_m_plus_r_o:.2f} m")
    below = np.flatnonzero(e_o < r_s_plus_r_o)
    if below.size:
        ax.axvline(t[below[0]], color="k", lw=0.6, ls="-.", label=f"first ||e_o|| < r_s + r_o: {t[below[0]]:.2f} s")
    top = float(np.nanmax(np.concatenate([true_distance, e_o])))
    ax.set_ylim(0, min(top, 4 * r_s_plus_r_o) * 1.05)
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    return save(fig, path)
