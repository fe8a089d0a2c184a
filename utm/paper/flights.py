"""The Section IV simulations flown with sim_agents' engine and scenario files, against what the paper reports.

Each run is a packaged scenario (``sim_agents/scenarios/paper_*.toml``) and
case; its summary says whether ``min ||e_o||`` stayed above ``r_s + r_o``,
whether the true distance stayed above ``r_m + r_o``, and when each (and
the true filtered distance ``||xi - xi_o||``) first went below, next to the
paper's statement.  For several obstacles the minimum over the obstacles the
UAV avoids is used, as in the paper's figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_agents import Engine, load_scenario
from sim_agents.radii import FleetArrays
from sim_agents.result import SimResult
from utm.core import certify
from utm.paper.figures import distance_figure, new_figure, save

__all__ = ["RUNS", "FlightRun", "FlightSummary", "fly_run", "summarise"]


@dataclass(frozen=True)
class FlightRun:
    """One Section IV simulation: scenario, case, and what the paper reports for it."""

    key: str
    scenario: str
    case: str | None
    section: str
    paper_e_o_first_below: float | None
    paper_xi_first_below: float | None
    paper_text: str


RUNS: tuple[FlightRun, ...] = (
    FlightRun("one-A", "paper_one_obstacle", "A", "IV.A.1", None, None, "Assumption 3 holds (Fig. mindistance(a))"),
    FlightRun(
        "one-B",
        "paper_one_obstacle",
        "B",
        "IV.A.1",
        None,
        5.0,
        "||e_o|| >= r_s + r_o throughout; ||xi - xi_o|| < r_s + r_o after t = 5 s",
    ),
    FlightRun("one-C", "paper_one_obstacle", "C", "IV.A.1", 11.25, None, "||e_o|| < r_s + r_o at about 11.25 s"),
    FlightRun("three-A", "paper_three_obstacles", "A", "IV.A.2", None, None, "Assumption 3' holds"),
    FlightRun(
        "three-B",
        "paper_three_obstacles",
        "B",
        "IV.A.2",
        None,
        10.0,
        "min ||e_o|| >= r_s + r_o throughout; min ||xi - xi_o|| < r_s + r_o at about 10 s",
    ),
    FlightRun("three-C", "paper_three_obstacles", "C", "IV.A.2", 6.0, None, "min ||e_o|| < r_s + r_o at about 6 s"),
    FlightRun(
        "coop-B",
        "paper_cooperative",
        None,
        "IV.A.3",
        None,
        None,
        "min ||e_o|| >= r_s + r_o throughout although condition (iii) fails (v_m = v_o,3)",
    ),
)


@dataclass(frozen=True)
class FlightSummary:
    """What one run showed (times in s from the start, ``None`` = never; margins in m)."""

    run: FlightRun
    r_s: float
    r_s_plus_r_o: float
    r_m_plus_r_o: float
    condition_iii: bool
    e_o_first_below: float | None
    true_first_below: float | None
    xi_first_below: float | None
    min_e_o_margin: float
    min_true_margin: float
    duration: float

    @property
    def e_o_kept(self) -> bool:
        return self.e_o_first_below is None

    @property
    def agreement(self) -> str:
        """Does the qualitative result (violation or not) match the paper; times compared when it reports one."""
        paper_violates = self.run.paper_e_o_first_below is not None
        if paper_violates != (not self.e_o_kept):
            return "differs"
        if not paper_violates:
            return "agrees"
        ours, paper = self.e_o_first_below, self.run.paper_e_o_first_below
        assert ours is not None and paper is not None
        return f"agrees qualitatively (violation at {ours:.2f} s vs about {paper:g} s)"

    def as_dict(self) -> dict[str, Any]:
        return {
            "run": self.run.key,
            "scenario": self.run.scenario,
            "case": self.run.case,
            "section": self.run.section,
            "r_s": self.r_s,
            "r_s_plus_r_o": self.r_s_plus_r_o,
            "r_m_plus_r_o": self.r_m_plus_r_o,
            "condition_iii": self.condition_iii,
            "e_o_first_below_s": self.e_o_first_below,
            "true_first_below_s": self.true_first_below,
            "xi_first_below_s": self.xi_first_below,
            "min_e_o_margin_m": self.min_e_o_margin,
            "min_true_margin_m": self.min_true_margin,
            "paper": self.run.paper_text,
            "paper_e_o_first_below_s": self.run.paper_e_o_first_below,
            "paper_xi_first_below_s": self.run.paper_xi_first_below,
            "agreement": self.agreement,
        }


def fly_run(run: FlightRun, *, step: float | None = None, duration: float | None = None) -> SimResult:
    """Fly ``run``'s scenario (optionally with a coarser ``step`` or shorter ``duration``, for tests)."""
    spec = load_scenario(run.scenario, case=run.case)
    if step is not None or duration is not None:
        from dataclasses import replace

        spec = replace(spec, step=step or spec.step, duration=duration or spec.duration)
    return Engine(spec).run()


def summarise(run: FlightRun, res: SimResult) -> FlightSummary:
    """Thresholds, first violations and minima of the UAV's avoided pairs."""
    pairs = res.pairs_of("uav")
    me = res.margin_e_o(pairs)
    mt = res.margin_true(pairs)
    xi = np.min(res.pairs.xi_tilde[:, pairs] - res.pairs.r_s_plus_r_o[pairs], axis=1)
    spec = load_scenario(run.scenario, case=run.case)
    fleet = FleetArrays.from_spec(spec)
    own = np.full(pairs.size, res.ids.index("uav"), dtype=np.intp)
    cond = bool(np.all(certify(fleet.inputs(own, res.pairs.obs[pairs])).condition_iii))
    R = float(res.pairs.r_s_plus_r_o[pairs].max())
    return FlightSummary(
        run=run,
        r_s=R - float(fleet.radius[res.pairs.obs[pairs]].max()),
        r_s_plus_r_o=R,
        r_m_plus_r_o=float(res.pairs.r_m_plus_r_o[pairs].max()),
        condition_iii=cond,
        e_o_first_below=res.first_time_below(me),
        true_first_below=res.first_time_below(mt),
        xi_first_below=res.first_time_below(xi),
        min_e_o_margin=float(np.nanmin(me)),
        min_true_margin=float(np.min(mt)),
        duration=float(res.t[-1]),
    )


def figures(run: FlightRun, res: SimResult, img: Path) -> list[Path]:
    """Distance figure (paper style) and a ground-track figure for ``run``."""
    pairs = res.pairs_of("uav")
    many = pairs.size > 1
    title = f"{run.section} {run.scenario}" + (f" case {run.case}" if run.case else "")
    out = [
        distance_figure(
            res.t,
            np.min(res.pairs.true_distance[:, pairs], axis=1),
            np.nanmin(res.pairs.e_o[:, pairs], axis=1),
            float(res.pairs.r_m_plus_r_o[pairs].max()),
            float(res.pairs.r_s_plus_r_o[pairs].max()),
            title,
            img / f"paper-{run.key}.png",
            xi_tilde=np.min(res.pairs.xi_tilde[:, pairs], axis=1),
            minimum=many,
        )
    ]
    if run.case in ("B", None):
        fig, (ax,) = new_figure(4.6, 4.2)
        for i, vid in enumerate(res.ids):
            ax.plot(res.p[:, i, 0], res.p[:, i, 1], lw=1.0, label=vid)
            ax.plot(res.p[0, i, 0], res.p[0, i, 1], "o", ms=3, color=ax.lines[-1].get_color())
        ax.set_aspect("equal")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_title(f"{title}: ground tracks (dots: start)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        out.append(save(fig, img / f"paper-{run.key}-tracks.png"))
    return out
