"""Figures and the collision table of the Monte Carlo study (``docs/img/mc-*.png``, ``docs/results/``)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from utm.paper.figures import new_figure, save
from utm.paper.montecarlo import StudyResult

__all__ = ["collision_csv", "figures"]


def _pct(p: object) -> tuple[float, float, float]:
    rate, low, high = (100 * float(getattr(p, k)) for k in ("rate", "low", "high"))
    return rate, rate - low, high - rate


def _arms_figure(res: StudyResult, img: Path) -> Path:
    fig, (ax,) = new_figure(8.0, 0.45 * len(res.arms) + 1.2)
    y = np.arange(len(res.arms))[::-1]
    for yi, a in zip(y, res.arms, strict=True):
        rate, lo, hi = _pct(a.collisions)
        color = "tab:red" if a.arm.startswith("f1") else "tab:blue"
        ax.errorbar(rate, yi, xerr=[[lo], [hi]], fmt="o", color=color, capsize=3, ms=4)
        ax.annotate(
            f"{a.collisions.k}/{a.n}, silent {a.silent.k}",
            (rate + hi, yi),
            xytext=(4, -3),
            textcoords="offset points",
            fontsize=7,
        )
    ax.set_yticks(y, [a.arm for a in res.arms], fontsize=8)
    ax.set_xlabel("% of encounters with a collision (95 % Clopper-Pearson)")
    ax.set_title("collisions per arm (silent = no monitor alert at or before contact)", fontsize=10)
    ax.grid(alpha=0.3)
    return save(fig, img / "mc-arms.png")


def _margin_scatter(ax: Any, pe: dict[str, np.ndarray], x: np.ndarray, xlabel: str, title: str, top: float) -> None:
    """True-distance margin of each encounter against ``x``; collisions marked (the ratio 1 dashed)."""
    ok = pe["premise"].astype(bool)
    col = pe["min_true"] < 0
    ax.scatter(x[ok & ~col], pe["min_true"][ok & ~col], s=3, alpha=0.3, color="tab:blue", label="no collision")
    ax.scatter(x[ok & col], pe["min_true"][ok & col], s=14, color="tab:red", marker="x", label="collision")
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("min true distance - (r_m + r_o) (m)")
    ax.set_title(title, fontsize=9)
    ax.set_ylim(-15, top)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _held_age_figure(res: StudyResult, img: Path) -> Path:
    fig, axes = new_figure(10.0, 3.6, ncols=2)
    for ax, arm in zip(axes, ("f1_iid", "f1_lossless"), strict=True):
        pe = res.per_encounter.get(arm)
        if pe is not None:
            x = pe["max_age"] / pe["allowed_age_f1"]
            label = "largest held age / (tau_dm + theta_m T_s / (1 - theta_m))"
            _margin_scatter(ax, pe, x, label, f"{arm}: formula 1's budget for the held age", 40)
    return save(fig, img / "mc-held-age.png")


def _runs_figure(res: StudyResult, img: Path) -> Path:
    fig, axes = new_figure(10.0, 3.6, ncols=2)
    for ax, arm in zip(axes, ("f2_fixed_iid", "f2_fixed_ge"), strict=True):
        pe = res.per_encounter.get(arm)
        if pe is not None:
            x = (pe["run_max"] + 0.5) / (pe["n_max"] + 0.5)
            label = "(longest flown loss run + 0.5) / (n_max + 0.5)"
            _margin_scatter(ax, pe, x, label, f"{arm}: Theorem B holds while run <= n_max", 60)
    return save(fig, img / "mc-runs.png")


def _judges_figure(res: StudyResult, img: Path) -> Path:
    fig, axes = new_figure(10.0, 3.6, ncols=2)
    x = np.arange(len(res.arms))
    for ax, what, label in (
        (axes[0], "precision", "precision: alerted encounters within r_m + r_o + 1 m (%)"),
        (axes[1], "false_alarms", "false alarms (% of encounters)"),
    ):
        mon = [_pct(getattr(a, f"monitor_{what}"))[0] for a in res.arms]
        f1 = [_pct(getattr(a, f"f1_{what}"))[0] for a in res.arms]
        ax.bar(x - 0.2, mon, width=0.4, color="tab:green", label="age-aware monitor (Theorem A')")
        ax.bar(x + 0.2, f1, width=0.4, color="tab:gray", label="formula 1 check ||e_o|| < r_s + r_o")
        ax.set_xticks(x, [a.arm for a in res.arms], rotation=60, fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7)
    return save(fig, img / "mc-judges.png")


def _ts_figure(res: StudyResult, img: Path) -> Path:
    fig, (ax,) = new_figure(7.0, 3.6)
    for arm, color in (
        ("f1_iid", "tab:red"),
        ("f1_ge", "darkred"),
        ("f1_lossless", "tab:orange"),
        ("f2_fixed_ge", "tab:purple"),
        ("f2_age_ge", "tab:blue"),
    ):
        try:
            a = res.arm(arm)
        except KeyError:
            continue
        T = [r["T_s"] for r in a.by_T_s]
        rate = np.array([100 * r["collisions"]["rate"] for r in a.by_T_s])
        hi = np.array([100 * r["collisions"]["high"] for r in a.by_T_s])
        ax.errorbar(T, rate, yerr=[np.zeros_like(rate), hi - rate], marker="o", ms=3, capsize=2, color=color, label=arm)
    ax.set_xscale("log")
    ax.set_xlabel("obstacle's broadcast interval T_s (s)")
    ax.set_ylabel("% collisions (bar: 95 % upper end)")
    ax.set_title("collisions by T_s", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, img / "mc-ts.png")


def _slack_figure(res: StudyResult, img: Path) -> Path:
    fig, (ax,) = new_figure(7.0, 3.6)
    for arm, color in (("f1_lossless", "tab:orange"), ("f2_fixed_iid", "tab:purple"), ("f2_age_iid", "tab:blue")):
        pe = res.per_encounter.get(arm)
        if pe is None:
            continue
        sel = pe["engaged"].astype(bool)
        slack = pe["min_true"][sel] / pe["r_s"][sel]
        ax.hist(np.clip(slack, -0.5, 3.0), bins=70, alpha=0.5, color=color, label=f"{arm} (engaged: {sel.sum()})")
    ax.set_xlabel("(min true distance - (r_m + r_o)) / design r_s, engaged encounters (clipped to [-0.5, 3])")
    ax.set_ylabel("encounters")
    ax.set_title("conservatism: true-distance slack at the design radius", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, img / "mc-conservatism.png")


def figures(res: StudyResult, img: Path) -> list[Path]:
    """Write every ``mc-*.png`` figure into ``img``."""
    return [
        f(res, img) for f in (_arms_figure, _held_age_figure, _runs_figure, _judges_figure, _ts_figure, _slack_figure)
    ]


_CSV_COLS = (
    "T_s",
    "behaviour",
    "r_s",
    "n_max",
    "run_max",
    "max_age",
    "allowed_age_f1",
    "min_true",
    "min_e1",
    "min_mon",
    "t_collision",
    "t_alert",
    "t_f1",
)


def collision_csv(res: StudyResult, path: Path) -> Path:
    """One row per collision of every arm: encounter index and what each judge saw."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["arm", "encounter", *_CSV_COLS])
        for a in res.arms:
            pe = res.per_encounter[a.arm]
            for i in a.collision_encounters:
                w.writerow([a.arm, i, *(f"{pe[c][i]:.6g}" for c in _CSV_COLS)])
    return path
