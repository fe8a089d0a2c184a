"""Monte Carlo safety study of Theorem 2's radius (``utm paper montecarlo``).

Arms (each ``n`` random encounters from :func:`utm.paper.encounters.sample_encounters`):

- ``certified``: condition (iii) holds, flown at ``r_s`` and at the fractions
  :data:`FRACTIONS` of it (same encounters, same random streams);
- ``certified_lossless``: the same encounters with the loss probability set
  to 0 (everything else equal) — isolates what packet loss does;
- ``violated``: condition (iii) fails (the obstacle is too fast);
- ``cooperative``: both vehicles avoid (Remark 6).

Counted per arm, over the encounters whose initial condition satisfies the
theorems' premise ``||e_o(0)|| >= r_s + r_o``: true collisions
(``||p - p_o|| < r_m + r_o`` at a step) and ``||e_o||`` violations
(``||e_o|| < r_s + r_o`` at a step), with exact 95 % intervals.

Conservatism: for each certified encounter, the smallest fraction ``f`` of
the grid such that the flight at ``f r_s`` and at every larger grid value
was collision-free, and the true-distance slack at ``r_s`` as a fraction of
``r_s`` — over all encounters and over the "engaged" ones (:data:`ENGAGED_BAND`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sim_agents.dynamics import FloatArray
from utm.paper.batch import COOPERATIVE, NOISE_CHOICES, BatchOutcome, EncounterSet, fly
from utm.paper.encounters import sample_encounters
from utm.paper.stats import Proportion, clopper_pearson

__all__ = ["FRACTIONS", "ArmResult", "StudyResult", "run_study", "smallest_safe_fraction"]

log = logging.getLogger(__name__)

FRACTIONS: tuple[float, ...] = (1.0, 0.9, 0.75, 0.6, 0.5, 0.4, 0.25, 0.0)
"""Fractions of ``r_s`` flown in the certified arms (1.0 first)."""

ENGAGED_BAND = 3.0
"""An encounter is "engaged" when ``min ||e_o|| - (r_s + r_o)`` at ``r_s`` fell inside the controller's
switching band (m): the ownship actually had to avoid.  Conservatism is also reported for these alone."""


@dataclass(frozen=True)
class ArmResult:
    """One arm at one radius fraction: counts over the encounters meeting the premise."""

    arm: str
    fraction: float
    n_drawn: int
    n: int
    collisions: Proportion
    violations: Proportion
    min_true_q: dict[str, float]
    min_e_q: dict[str, float]

    def as_dict(self) -> dict[str, Any]:
        return {
            "arm": self.arm,
            "fraction": self.fraction,
            "n_drawn": self.n_drawn,
            "n": self.n,
            "collisions": self.collisions.as_dict(),
            "e_o_violations": self.violations.as_dict(),
            "min_true_margin_m": self.min_true_q,
            "min_e_o_margin_m": self.min_e_q,
        }


@dataclass
class StudyResult:
    """Everything the study measured; :meth:`as_dict` is what ``docs/results/montecarlo.json`` holds."""

    seed: int
    encounters: int
    h: float
    duration: float
    wall_s: float = 0.0
    arms: list[ArmResult] = field(default_factory=list)
    breakdown: list[dict[str, Any]] = field(default_factory=list)
    conservatism: dict[str, dict[str, Any]] = field(default_factory=dict)
    per_encounter: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    step_check: dict[str, Any] = field(default_factory=dict)

    def arm(self, name: str, fraction: float = 1.0) -> ArmResult:
        """The result of arm ``name`` at radius fraction ``fraction``."""
        for a in self.arms:
            if a.arm == name and a.fraction == fraction:
                return a
        raise KeyError((name, fraction))

    def as_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "encounters_per_arm": self.encounters,
            "step_s": self.h,
            "duration_s": self.duration,
            "wall_s": round(self.wall_s, 1),
            "fractions": list(FRACTIONS),
            "arms": [a.as_dict() for a in self.arms],
            "certified_breakdown": self.breakdown,
            "conservatism": self.conservatism,
            "step_check": self.step_check,
        }


_QS = (0.0, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)


def _quantiles(x: FloatArray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {}
    return {f"q{round(q * 100):02d}": float(v) for q, v in zip(_QS, np.quantile(x, _QS), strict=True)}


def _premise(enc: EncounterSet, out: BatchOutcome) -> np.ndarray:
    return np.asarray(out.premise & np.isfinite(out.min_true))


def _summarise(arm: str, fraction: float, enc: EncounterSet, out: BatchOutcome) -> ArmResult:
    ok = _premise(enc, out)
    viol = out.min_e < 0
    coop = enc.behaviour == COOPERATIVE
    viol = viol | (coop & (np.nan_to_num(out.min_e_rev, nan=np.inf) < 0))
    n = int(ok.sum())
    return ArmResult(
        arm=arm,
        fraction=fraction,
        n_drawn=enc.M,
        n=n,
        collisions=clopper_pearson(int((out.min_true[ok] < 0).sum()), max(n, 1)),
        violations=clopper_pearson(int(viol[ok].sum()), max(n, 1)),
        min_true_q=_quantiles(out.min_true[ok]),
        min_e_q=_quantiles(out.min_e[ok]),
    )


def smallest_safe_fraction(collided: np.ndarray, fractions: tuple[float, ...] = FRACTIONS) -> FloatArray:
    """Per encounter, the smallest grid fraction ``f`` with no collision at ``f`` nor at any larger grid value.

    ``collided`` is ``(len(fractions), M)`` booleans with ``fractions``
    descending from 1.0.  NaN where the flight at ``fractions[0]`` collided.
    """
    order = np.argsort(fractions)[::-1]
    f = np.asarray(fractions, dtype=np.float64)[order]
    c = np.asarray(collided, dtype=bool)[order]
    safe_prefix = np.cumprod(~c, axis=0).astype(bool)  # safe at this and every larger fraction
    last = safe_prefix.sum(axis=0) - 1  # index of the smallest such fraction
    out = np.where(last >= 0, f[np.clip(last, 0, None)], np.nan)
    return np.asarray(out, dtype=np.float64)


def _allowed_age(enc: EncounterSet) -> FloatArray:
    """Age of a held value the radius budgets for: ``tau_dm + theta_m T_s / (1 - theta_m)`` (s).

    Reconstructed from the encounter's link (``tau_dm`` = delay + period - 1 steps at most).
    """
    return np.asarray(enc.tau_dm[:, 1] + enc.theta_m[:, 1] * enc.T_s[:, 1] / (1 - enc.theta_m[:, 1]))


def _breakdown(enc: EncounterSet, out: BatchOutcome) -> list[dict[str, Any]]:
    ok = _premise(enc, out)
    col, viol = out.min_true < 0, out.min_e < 0
    over = out.max_age > _allowed_age(enc) + 1e-9
    rows: list[dict[str, Any]] = []

    def add(group: str, value: str, sel: np.ndarray) -> None:
        sel = sel & ok
        n = int(sel.sum())
        if n:
            rows.append(
                {
                    "group": group,
                    "value": value,
                    "n": n,
                    "collisions": clopper_pearson(int(col[sel].sum()), n).as_dict(),
                    "e_o_violations": clopper_pearson(int(viol[sel].sum()), n).as_dict(),
                }
            )

    for per in np.unique(enc.period[:, 1]):
        add("T_s (s)", f"{per * enc.h:g}", enc.period[:, 1] == per)
    add("obstacle", "straight", enc.behaviour == 0)
    add("obstacle", "pursuit", enc.behaviour == 1)
    for code, (model, options) in enumerate(NOISE_CHOICES):
        add("noise", model + ("-" + str(dict(options)["mode"]) if options else ""), enc.noise == code)
    add("held-value age", "<= tau_dm + theta_m T_s/(1-theta_m)", ~over)
    add("held-value age", "> tau_dm + theta_m T_s/(1-theta_m) (loss streak)", over)
    return rows


def _step_check(enc: EncounterSet, out: BatchOutcome, say: Callable[[str], None]) -> dict[str, Any]:
    """Re-fly the certified arm's collisions with the step halved: are they integration artefacts?"""
    hit = np.flatnonzero(_premise(enc, out) & (out.min_true < 0))
    if hit.size == 0:
        return {"collisions": 0}
    fine = fly(enc.refined(2))  # the whole set, so every random stream is consumed as before
    random_walk = np.array([NOISE_CHOICES[c][0] == "random_walk" for c in enc.noise[hit]])
    kept = fine.min_true[hit] < 0
    say(f"step check: {int(kept.sum())}/{hit.size} collisions persist at h = {enc.h / 2:g} s")
    return {
        "collisions": int(hit.size),
        "h_fine_s": enc.h / 2,
        "persist_at_fine_step": int(kept.sum()),
        "persist_excluding_random_walk": int(kept[~random_walk].sum()),
        "excluding_random_walk": int((~random_walk).sum()),
        "min_true_coarse_m": [float(x) for x in out.min_true[hit]],
        "min_true_fine_m": [float(x) for x in fine.min_true[hit]],
        "collisions_at_fine_step": int((_premise(enc, fine) & (fine.min_true < 0)).sum()),
    }


def run_study(
    encounters: int,
    seed: int,
    *,
    fractions: tuple[float, ...] = FRACTIONS,
    h: float = 0.02,
    duration: float = 45.0,
    progress: Callable[[str], None] | None = None,
) -> StudyResult:
    """Run every arm (see the module docstring); ``encounters`` per arm, reproducible from ``seed``."""
    say = progress or log.info
    t0 = time.perf_counter()
    result = StudyResult(seed=seed, encounters=encounters, h=h, duration=duration)
    cert = sample_encounters("certified", encounters, seed, h=h, duration=duration)
    lossless = replace(cert, theta=np.zeros_like(cert.theta))
    for arm, enc in (("certified", cert), ("certified_lossless", lossless)):
        collided, slack = [], None
        for f in fractions:
            t = time.perf_counter()
            out = fly(enc.with_radius_scale(f))
            summary = _summarise(arm, f, enc, out)
            result.arms.append(summary)
            collided.append(out.min_true < 0)
            say(
                f"{arm} f={f:.2f}: {summary.collisions.k}/{summary.n} collisions, "
                f"{summary.violations.k} e_o violations ({time.perf_counter() - t:.0f} s)"
            )
            if f == 1.0:
                ok = _premise(enc, out)
                slack = np.where(ok, out.min_true / enc.r_s, np.nan)
                result.per_encounter[arm] = {
                    "r_s": enc.r_s,
                    "min_true": out.min_true,
                    "min_e": out.min_e,
                    "max_age": out.max_age,
                    "allowed_age": _allowed_age(enc),
                    "premise": ok.astype(np.float64),
                    "T_s": enc.T_s[:, 1],
                    "behaviour": enc.behaviour.astype(np.float64),
                }
                if arm == "certified":
                    result.breakdown = _breakdown(enc, out)
                    result.step_check = _step_check(enc, out, say)
        ok = result.per_encounter[arm]["premise"].astype(bool)
        sf = smallest_safe_fraction(np.array(collided), fractions)
        sf = np.where(ok, sf, np.nan)
        result.per_encounter[arm]["smallest_safe_fraction"] = sf
        assert slack is not None
        # Engaged: the controller was inside its switching band at r_s, i.e. the encounter needed avoiding.
        engaged = ok & (result.per_encounter[arm]["min_e"] < ENGAGED_BAND)
        result.per_encounter[arm]["engaged"] = engaged.astype(np.float64)
        result.conservatism[arm] = {
            "smallest_safe_fraction": _quantiles(sf),
            "share_safe_at": {f"{f:g}": float(np.mean(sf[np.isfinite(sf)] <= f)) for f in fractions},
            "slack_over_r_s": _quantiles(slack),
            "engaged": int(engaged.sum()),
            "engaged_smallest_safe_fraction": _quantiles(np.where(engaged, sf, np.nan)),
            "engaged_slack_over_r_s": _quantiles(np.where(engaged, slack, np.nan)),
        }
    for arm in ("violated", "cooperative"):
        t = time.perf_counter()
        enc = sample_encounters(arm, encounters, seed, h=h, duration=duration)
        out = fly(enc)
        summary = _summarise(arm, 1.0, enc, out)
        result.arms.append(summary)
        say(
            f"{arm}: {summary.collisions.k}/{summary.n} collisions, {summary.violations.k} e_o violations "
            f"({time.perf_counter() - t:.0f} s)"
        )
    result.wall_s = time.perf_counter() - t0
    return result
