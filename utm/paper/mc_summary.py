"""Per-arm summary of the Monte Carlo study: counts with exact intervals, judges, loss runs, slack.

Definitions (over the encounters meeting the premise ``||e_o(0)|| >= R(0)``):

- *collision*: ``||p - p_o|| < r_m + r_o`` at a step;
- *silent collision*: a collision with no monitor alert at or before its
  first contact step (Theorem A' says there is none);
- the monitor's *precision*: among encounters it alerted on, the share
  whose true distance came within ``r_m + r_o + NEAR_MARGIN``; its *false
  alarms*: alerted encounters that never came that close.  The same for
  formula 1's fixed-radius check ``||e_o|| < r_s + r_o`` (formula 1's
  ``r_s``) on the same flights;
- *run over*: the obstacle's longest run of lost packets during the
  flight exceeded the certificate's ``n_max`` (formula 2, risk target);
- *slack*: ``min ||p - p_o|| - (r_m + r_o)`` (m), and over the arm's
  design ``r_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray
from utm.core import run_probability_gilbert_elliott, run_probability_iid
from utm.paper.batch import COOPERATIVE, BatchOutcome, EncounterSet
from utm.paper.stats import Proportion, clopper_pearson

__all__ = ["ENGAGED_BAND", "NEAR_MARGIN", "ArmResult", "predicted_run_over", "summarise"]

NEAR_MARGIN = 1.0
"""An alert is *true* when the true distance came within ``r_m + r_o + NEAR_MARGIN`` (m)."""

ENGAGED_BAND = 3.0
"""An encounter is *engaged* when ``min ||e_o|| - R`` fell inside the controller's 3 m switching band."""

_QS = (0.0, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)

BoolArray = npt.NDArray[np.bool_]


def _cp(k: int, n: int) -> Proportion:
    return clopper_pearson(int(k), max(int(n), 1))


def quantiles(x: FloatArray) -> dict[str, float]:
    """Quantiles ``q00 .. q100`` of the finite values of ``x`` (empty dict if none)."""
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {}
    return {f"q{round(q * 100):02d}": float(v) for q, v in zip(_QS, np.quantile(x, _QS), strict=True)}


@dataclass(frozen=True)
class ArmResult:
    """One arm's counts (see the module docstring); every :class:`Proportion` has a 95 % exact interval."""

    arm: str
    title: str
    n_drawn: int
    n: int
    collisions: Proportion
    silent: Proportion
    monitor_alerts: int
    monitor_precision: Proportion
    monitor_false_alarms: Proportion
    f1_alerts: int
    f1_precision: Proportion
    f1_false_alarms: Proportion
    f1_silent: Proportion
    radius_violations: Proportion
    run_over: Proportion
    run_over_expected: float | None
    collisions_run_within: Proportion
    collisions_run_over: Proportion
    age_over_bound_within_runs: int
    age_over_f1_budget: Proportion
    collisions_age_over_f1_budget: int
    engaged: int
    slack_m: dict[str, float]
    slack_over_r_s: dict[str, float]
    engaged_slack_over_r_s: dict[str, float]
    collision_encounters: list[int]
    by_T_s: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, value in self.__dict__.items():
            out[name] = value.as_dict() if isinstance(value, Proportion) else value
        return out


def predicted_run_over(enc: EncounterSet, loss: str) -> float | None:
    """Expected number of encounters whose obstacle link has a run ``> n_max`` in the flight.

    Sum over encounters of the exact probability for the arm's loss model
    (:func:`utm.core.run_probability_iid` at the injected ``theta``, or
    :func:`utm.core.run_probability_gilbert_elliott`) over the packets sent
    from ``t = -tau_dm`` to the end of the flight, ``floor((duration + tau_dm) / T_s) + 1``
    (the window :class:`utm.paper.batch.BatchOutcome` counts ``run_max`` over;
    a run already under way at its start is missed, a slight underestimate).
    ``None`` without loss or without a run bound.
    """
    if enc.n_max is None or loss == "none":
        return None
    total = 0.0
    packets = np.floor((enc.duration + enc.tau_dm[:, 1]) / enc.T_s[:, 1] + 1e-9).astype(np.int64) + 1
    for m in range(enc.M):
        n, N = int(enc.n_max[m, 0]), int(packets[m])
        if enc.ge is None:
            total += run_probability_iid(float(enc.theta[m, 1]), N, n)
        else:
            p_gb, p_bg, lg, lb = (float(x) for x in enc.ge[m, 1])
            total += run_probability_gilbert_elliott(p_gb, p_bg, lg, lb, N, n)
    return total


def _by_period(enc: EncounterSet, ok: BoolArray, flags: dict[str, BoolArray]) -> list[dict[str, Any]]:
    rows = []
    T_o = enc.T_s[:, 1]
    for T in np.unique(T_o):
        sel = ok & np.isclose(T_o, T)
        n = int(sel.sum())
        if n:
            row: dict[str, Any] = {"T_s": float(T), "n": n}
            for name, flag in flags.items():
                row[name] = _cp(int((flag & sel).sum()), n).as_dict()
            rows.append(row)
    return rows


def summarise(
    arm: str, title: str, enc: EncounterSet, out: BatchOutcome, expected_run_over: float | None
) -> tuple[ArmResult, dict[str, np.ndarray]]:
    """The :class:`ArmResult` of one flown arm and its per-encounter columns (for the CSV and figures)."""
    ok = out.premise & np.isfinite(out.min_true)
    n = int(ok.sum())
    col = ok & (out.min_true < 0)
    near = out.min_true < NEAR_MARGIN
    alert = ok & np.isfinite(out.t_alert)
    f1_alert = ok & np.isfinite(out.t_f1)
    silent = col & ~(out.t_alert <= out.t_collision)
    f1_silent = col & ~(out.t_f1 <= out.t_collision)
    viol = out.min_e < 0
    coop = enc.behaviour == COOPERATIVE
    viol = ok & (viol | (coop & (np.nan_to_num(out.min_e_rev, nan=np.inf) < 0)))
    if enc.n_max is not None:
        over = ok & (out.run_max > enc.n_max[:, 0])
        within = ok & ~over
        age_bad = int((within & (out.max_age > enc.a_max[:, 0] + 1e-9)).sum()) if enc.a_max is not None else 0
    else:
        over, within, age_bad = np.zeros_like(ok), ok, 0
    # formula 1's own budget for the held age: tau_dm + theta_m T_s / (1 - theta_m) (the old attribution)
    allowed = enc.tau_dm[:, 1] + enc.theta_m[:, 1] * enc.T_s[:, 1] / (1 - enc.theta_m[:, 1])
    age_over_f1 = ok & (out.max_age > allowed + 1e-9)
    engaged = ok & (out.min_e < ENGAGED_BAND)
    slack = np.where(ok, out.min_true, np.nan)
    slack_r = slack / enc.r_s
    res = ArmResult(
        arm=arm,
        title=title,
        n_drawn=enc.M,
        n=n,
        collisions=_cp(int(col.sum()), n),
        silent=_cp(int(silent.sum()), n),
        monitor_alerts=int(alert.sum()),
        monitor_precision=_cp(int((alert & near).sum()), int(alert.sum())),
        monitor_false_alarms=_cp(int((alert & ~near).sum()), n),
        f1_alerts=int(f1_alert.sum()),
        f1_precision=_cp(int((f1_alert & near).sum()), int(f1_alert.sum())),
        f1_false_alarms=_cp(int((f1_alert & ~near).sum()), n),
        f1_silent=_cp(int(f1_silent.sum()), n),
        radius_violations=_cp(int(viol.sum()), n),
        run_over=_cp(int(over.sum()), n),
        run_over_expected=expected_run_over,
        collisions_run_within=_cp(int((col & within).sum()), int(within.sum())),
        collisions_run_over=_cp(int((col & over).sum()), int(over.sum())),
        age_over_bound_within_runs=age_bad,
        age_over_f1_budget=_cp(int(age_over_f1.sum()), n),
        collisions_age_over_f1_budget=int((col & age_over_f1).sum()),
        engaged=int(engaged.sum()),
        slack_m=quantiles(slack),
        slack_over_r_s=quantiles(slack_r),
        engaged_slack_over_r_s=quantiles(np.where(engaged, slack_r, np.nan)),
        collision_encounters=[int(i) for i in np.flatnonzero(col)],
        by_T_s=_by_period(
            enc, ok, {"collisions": col, "silent": silent, "run_over": over, "monitor_false_alarms": alert & ~near}
        ),
    )
    per = {
        "premise": ok.astype(np.float64),
        "T_s": enc.T_s[:, 1],
        "behaviour": enc.behaviour.astype(np.float64),
        "r_s": enc.r_s,
        "n_max": np.full(enc.M, np.nan) if enc.n_max is None else enc.n_max[:, 0],
        "run_max": out.run_max.astype(np.float64),
        "max_age": out.max_age,
        "allowed_age_f1": allowed,
        "min_true": out.min_true,
        "min_e": out.min_e,
        "min_e1": out.min_e1,
        "min_mon": out.min_mon,
        "t_collision": out.t_collision,
        "t_alert": out.t_alert,
        "t_f1": out.t_f1,
        "engaged": engaged.astype(np.float64),
    }
    return res, per
