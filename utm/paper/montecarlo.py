"""Monte Carlo study of formula 1's gap and formula 2's guarantees (``utm paper montecarlo``).

Arms (:data:`ARMS`; each ``n`` encounters from
:func:`utm.paper.encounters.sample_encounters`; arms built from the same
set share every encounter draw and, where the link model is the same, every
loss and noise realisation):

- ``f1_iid`` / ``f1_lossless`` / ``f1_ge``: the controller at formula 1's
  radius (the paper's Theorem 2) with i.i.d. loss, the same encounters with
  no loss (the control), and with Gilbert-Elliott loss of the same mean;
- ``f2_fixed_iid`` / ``f2_fixed_ge``: formula 2's fixed radius (Theorem B)
  with ``n_max`` from :func:`utm.core.n_max_for_risk` at the risk target,
  i.i.d. and bursty loss (the certificate's run bound then fails more often);
- ``f2_age_iid`` / ``f2_age_ge``: Theorem C's age-aware controller radius;
- ``coop_f2_fixed`` / ``coop_f2_age_ge``: cooperative pairs (both avoid),
  formula 2 each way.

On every arm three judges watch the same flights (:mod:`utm.paper.batch`):
truth, formula 1's fixed-radius check ``||e_o|| < r_s + r_o`` and the
age-aware monitor of Theorem A'.  Summaries (:mod:`utm.paper.mc_summary`)
are over the encounters whose start meets the controller's premise
``||e_o(0)|| >= R(0)``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from utm.paper.batch import EncounterSet, fly
from utm.paper.encounters import sample_encounters, with_age_aware, with_gilbert_elliott
from utm.paper.mc_summary import ArmResult, predicted_run_over, summarise

__all__ = ["ARMS", "ArmSpec", "StudyResult", "build_arms", "run_study"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ArmSpec:
    """One arm: which encounter set (``kind``, ``design``), which loss, which controller."""

    name: str
    title: str
    kind: str
    design: str
    loss: str  # "iid", "none" or "ge"
    controller: str  # "fixed" or "age_aware"


ARMS: tuple[ArmSpec, ...] = (
    ArmSpec("f1_iid", "formula 1 radius, i.i.d. loss", "certified", "formula1", "iid", "fixed"),
    ArmSpec("f1_lossless", "formula 1 radius, same encounters, no loss", "certified", "formula1", "none", "fixed"),
    ArmSpec("f1_ge", "formula 1 radius, Gilbert-Elliott loss (same mean)", "certified", "formula1", "ge", "fixed"),
    ArmSpec("f2_fixed_iid", "formula 2 fixed radius (Theorem B), i.i.d.", "certified", "formula2", "iid", "fixed"),
    ArmSpec("f2_fixed_ge", "formula 2 fixed radius (Theorem B), G-E", "certified", "formula2", "ge", "fixed"),
    ArmSpec("f2_age_iid", "age-aware controller (Theorem C), i.i.d.", "certified", "formula2", "iid", "age_aware"),
    ArmSpec("f2_age_ge", "age-aware controller (Theorem C), G-E", "certified", "formula2", "ge", "age_aware"),
    ArmSpec("coop_f2_fixed", "cooperative pair, formula 2 fixed, i.i.d.", "cooperative", "formula2", "iid", "fixed"),
    ArmSpec("coop_f2_age_ge", "cooperative pair, age-aware, G-E", "cooperative", "formula2", "ge", "age_aware"),
)
"""Every arm of the study, in report order."""


@dataclass
class StudyResult:
    """Everything the study measured; :meth:`as_dict` is what ``docs/results/montecarlo.json`` holds."""

    seed: int
    encounters: int
    h: float
    duration: float
    risk_per_hour: float
    wall_s: float = 0.0
    arms: list[ArmResult] = field(default_factory=list)
    per_encounter: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def arm(self, name: str) -> ArmResult:
        """The result of arm ``name``."""
        for a in self.arms:
            if a.arm == name:
                return a
        raise KeyError(name)

    def as_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "encounters_per_arm": self.encounters,
            "step_s": self.h,
            "duration_s": self.duration,
            "risk_per_hour": self.risk_per_hour,
            "wall_s": round(self.wall_s, 1),
            "arms": [a.as_dict() for a in self.arms],
        }


def build_arms(
    encounters: int,
    seed: int,
    *,
    h: float = 0.01,
    duration: float = 40.0,
    risk_per_hour: float = 1e-6,
    names: tuple[str, ...] | None = None,
) -> list[tuple[ArmSpec, EncounterSet]]:
    """The encounter set of every arm (or of ``names``), in :data:`ARMS` order."""
    bases: dict[tuple[str, str], EncounterSet] = {}
    out = []
    for spec in ARMS:
        if names is not None and spec.name not in names:
            continue
        key = (spec.kind, spec.design)
        if key not in bases:
            bases[key] = sample_encounters(
                spec.kind, encounters, seed, h=h, duration=duration, design=spec.design, risk_per_hour=risk_per_hour
            )
        enc = bases[key]
        if spec.loss == "none":
            enc = replace(enc, theta=np.zeros_like(enc.theta))
        elif spec.loss == "ge":
            enc = with_gilbert_elliott(enc)
        if spec.controller == "age_aware":
            enc = with_age_aware(enc)
        out.append((spec, enc))
    return out


def run_study(
    encounters: int,
    seed: int,
    *,
    h: float = 0.01,
    duration: float = 40.0,
    risk_per_hour: float = 1e-6,
    names: tuple[str, ...] | None = None,
    progress: Callable[[str], None] | None = None,
) -> StudyResult:
    """Fly every arm (module docstring); ``encounters`` per arm, reproducible from ``seed``."""
    say = progress or log.info
    t0 = time.perf_counter()
    result = StudyResult(seed=seed, encounters=encounters, h=h, duration=duration, risk_per_hour=risk_per_hour)
    for spec, enc in build_arms(encounters, seed, h=h, duration=duration, risk_per_hour=risk_per_hour, names=names):
        t = time.perf_counter()
        out = fly(enc)
        expected = predicted_run_over(enc, spec.loss)
        summary, per = summarise(spec.name, spec.title, enc, out, expected)
        result.arms.append(summary)
        result.per_encounter[spec.name] = per
        say(
            f"{spec.name}: {summary.collisions.k}/{summary.n} collisions, {summary.silent.k} silent, "
            f"monitor precision {summary.monitor_precision.k}/{summary.monitor_precision.n}, "
            f"runs > n_max {summary.run_over.k} ({time.perf_counter() - t:.0f} s)"
        )
    result.wall_s = time.perf_counter() - t0
    return result
