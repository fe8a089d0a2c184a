"""``utm paper reproduce``: every reproducible number and figure of the paper's Section IV, in one run.

Writes ``<out>/reproduction.md``, ``<out>/results/reproduction.json`` and
``<out>/img/paper-*.png``.  Parts: the published radii
(:mod:`utm.paper.published`), the simulations (:mod:`utm.paper.flights`),
the assumption verification (:mod:`utm.paper.assumption`) and the
Section IV.C discussion (:mod:`utm.paper.discussion`).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim_agents.result import SimResult
from utm.paper import assumption, discussion, flights
from utm.paper.published import Reproduced, reproduce
from utm.paper.reproduce_text import markdown

__all__ = ["Reproduction", "run_reproduction", "write_reproduction"]

log = logging.getLogger(__name__)


@dataclass
class Reproduction:
    """Everything :func:`run_reproduction` measured."""

    radii: list[Reproduced] = field(default_factory=list)
    flights: list[flights.FlightSummary] = field(default_factory=list)
    checks: list[assumption.AssumptionCheck] = field(default_factory=list)
    formation: list[dict[str, Any]] = field(default_factory=list)
    head_on: list[discussion.HeadOn] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "wall_s": round(self.wall_s, 1),
            "radii": [
                {
                    "name": r.published.name,
                    "section": r.published.section,
                    "inputs": {k: float(v) for k, v in vars(r.published.inputs).items()},
                    "computed": r.computed,
                    "paper": r.published.paper,
                    "matches": r.matches,
                    "condition_iii": r.condition_iii,
                    "note": r.published.note,
                }
                for r in self.radii
            ],
            "simulations": [f.as_dict() for f in self.flights],
            "assumption_verification": [c.as_dict() for c in self.checks],
            "formation": self.formation,
            "head_on": [h.as_dict() for h in self.head_on],
        }


def _xi_series(res: SimResult, vehicle: str, l_own: float, pad: int) -> tuple[np.ndarray, int]:
    """Filtered position of ``vehicle`` (built with ``l_own``) per step, ``pad`` steps back at constant velocity."""
    i = res.ids.index(vehicle)
    xi = res.p[:, i] + res.v[:, i] / l_own
    h = float(res.t[1] - res.t[0])
    back = xi[0] + res.v[0, i] * (np.arange(-pad, 0) * h)[:, None]
    return np.concatenate([back, xi]), -pad


def run_reproduction(img: Path, *, progress: Callable[[str], None] | None = None) -> Reproduction:
    """Fly and compute every part; figures go to ``img``."""
    say = progress or log.info
    t0 = time.perf_counter()
    rep = Reproduction(radii=reproduce())
    case_b: SimResult | None = None
    for run in flights.RUNS:
        t = time.perf_counter()
        res = flights.fly_run(run)
        summary = flights.summarise(run, res)
        rep.flights.append(summary)
        rep.figures += flights.figures(run, res, img)
        if run.key == "one-B":
            case_b = res
        say(
            f"{run.key}: ||e_o|| first below r_s + r_o at {summary.e_o_first_below} s ({time.perf_counter() - t:.0f} s)"
        )
    assert case_b is not None
    link = dict(T_s=0.01, tau_d=1.0, theta=0.10, b_o=1.0, v_bo=1.0)
    for name, vehicle, v_o, seed in (
        ("Case B obstacle (constant velocity)", "obstacle", 5.0, 11),
        ("Case B UAV (manoeuvring input)", "uav", 10.0, 12),
    ):
        xi, k0 = _xi_series(case_b, vehicle, 5.0, 200)
        check = assumption.check_assumption(name, xi, k0, 0.01, v_o=v_o, seed=seed, **link)  # type: ignore[arg-type]
        rep.checks.append(check)
        rep.figures.append(assumption.assumption_figure(check, img / f"paper-assumption-{vehicle}.png"))
        say(f"assumption ({vehicle}): KS D = {check.ks_statistic:.3f}, p = {check.ks_p_lilliefors:.3g}")
    runs = {}
    for own_delayed in (True, False):
        for tau in discussion.FORMATION_DELAYS:
            t_f, err = discussion.formation_run(tau, own_delayed=own_delayed)
            runs[(tau, own_delayed)] = (t_f, err)
            tail = err[t_f >= t_f[-1] - 10.0]
            rep.formation.append(
                {
                    "tau_s": tau,
                    "relative_data_equally_old": own_delayed,
                    "settling_time_1m_s": discussion.settling_time(t_f, err),
                    "error_last_10s_max_m": float(tail.max()),
                }
            )
    rep.figures.append(discussion.formation_figure(runs, img / "paper-formation.png"))
    head = []
    for k_t in (0.25, 0.0):
        for uncertain in (False, True):
            head.append(discussion.head_on_run(k_t, uncertain))
    rep.head_on = [h for h, _ in head]
    rep.figures.append(discussion.head_on_figure(head, img / "paper-head-on.png"))
    rep.wall_s = time.perf_counter() - t0
    return rep


def write_reproduction(rep: Reproduction, out: Path, command: str) -> list[Path]:
    """Write ``out/reproduction.md`` and ``out/results/reproduction.json``."""
    (out / "results").mkdir(parents=True, exist_ok=True)
    jpath = out / "results" / "reproduction.json"
    jpath.write_text(json.dumps(rep.as_dict(), indent=2) + "\n")
    md = out / "reproduction.md"
    md.write_text(markdown(rep, command))
    return [jpath, md]
