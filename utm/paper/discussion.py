"""Section IV.C: formation control under delay, and deadlock of a symmetric cooperative encounter.

The paper shows (figures only, no gains, topology or delay values printed)
that a displacement-based formation controller does not converge "in a short
time" under delay, and argues that uncompensated uncertainty can deadlock
two UAVs in a tunnel.  What can be measured here:

- :func:`formation_run`: the paper's four UAVs (l = 5, v_m = 10 m/s, corners
  of the 80 m square) under the classical displacement-based law
  ``v_c,i = sat(k sum_j ((p_j(t - tau) - p_i) - (d_j - d_i)))`` on a ring,
  flown with sim_agents' exact dynamics; the formation error over time for
  several delays.  The topology, desired shape and gain are choices (stated).
- :func:`head_on_run`: two identical cooperative UAVs exchanging places
  head-on with the Lemma 1 controller of sim_agents (scenario built in
  code), with and without its keep-right term and with and without Case B
  uncertainty: does either stop short of its goal (deadlock)?

The trapezoid tunnel needs walls, which the simulator does not model; it is
not reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_agents import Engine
from sim_agents.controller import ControllerGains
from sim_agents.dynamics import FloatArray, propagate, saturate
from sim_agents.spec import LinkSpec, NoiseSpec, ScenarioSpec, VehicleSpec
from utm.paper.figures import new_figure, save

__all__ = ["FORMATION_DELAYS", "HeadOn", "formation_run", "head_on_run", "head_on_spec", "settling_time"]

FORMATION_DELAYS = (0.0, 0.2, 0.5, 0.8, 1.0)
"""Delays (s) of the formation study."""

_CORNERS = np.array([[-40.0, 40.0, 100.0], [40.0, 40.0, 100.0], [40.0, -40.0, 100.0], [-40.0, -40.0, 100.0]])


def formation_run(
    tau: float,
    *,
    own_delayed: bool = True,
    k: float = 1.0,
    side: float = 20.0,
    l: float = 5.0,
    v_m: float = 10.0,
    h: float = 0.01,
    T: float = 40.0,
) -> tuple[FloatArray, FloatArray]:
    """Formation error ``max_i ||(p_i - p_bar) - (d_i - d_bar)||`` (m) over time for delay ``tau`` (s).

    Ring topology 1-2-3-4-1, desired shape a square of side ``side`` (m)
    (displacements ``d_i``), gain ``k`` (1/s); neighbours' positions are
    received ``tau`` late.  ``own_delayed``: the relative displacement is
    formed from equally old data, ``p_j(t - tau) - p_i(t - tau)`` (the setting
    of Olfati-Saber and Murray 2004, stable only for ``tau < pi / (2 k
    lambda_max)``, ``lambda_max = 4`` for this ring); otherwise the own
    position is current (a delay-independent-stable variant).  Returns ``(t, error)``.
    """
    d = np.array([[-1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0]]) * side / 2
    nbrs = [(1, 3), (0, 2), (1, 3), (2, 0)]
    lag = round(tau / h)
    steps = round(T / h)
    hist = np.repeat(_CORNERS[None], lag + 1, axis=0)  # p at t - lag h .. t (start at rest before t = 0)
    p, v = _CORNERS.copy(), np.zeros((4, 3))
    l_arr, vm_arr = np.full(4, l), np.full(4, v_m)
    err = np.empty(steps + 1)
    for s in range(steps + 1):
        rel = (p - p.mean(axis=0)) - (d - d.mean(axis=0))
        err[s] = np.linalg.norm(rel, axis=1).max()
        old = hist[0]
        v_c = np.zeros((4, 3))
        for i, (a, b) in enumerate(nbrs):
            for j in (a, b):
                mine = old[i] if own_delayed else p[i]
                v_c[i] += k * ((old[j] - mine) - (d[j] - d[i]))
        v_c = saturate(v_c, vm_arr)
        p, v = propagate(p, v, v_c, l_arr, h)
        hist = np.concatenate([hist[1:], p[None]], axis=0)
    return np.arange(steps + 1, dtype=np.float64) * h, err


def settling_time(t: FloatArray, err: FloatArray, tol: float = 1.0) -> float | None:
    """First time after which ``err`` stays below ``tol`` (m) to the end, or ``None`` if it ends above."""
    above = np.flatnonzero(err >= tol)
    if above.size == 0:
        return float(t[0])
    if above[-1] == err.size - 1:
        return None
    return float(t[above[-1] + 1])


def head_on_spec(*, k_t: float, uncertain: bool, duration: float = 60.0, step: float = 0.01) -> ScenarioSpec:
    """Two identical cooperative UAVs (paper's l = 5, v_m = 10, r = 5 m) swapping [-40, 0, 100] and [40, 0, 100]."""
    noise = NoiseSpec("rotating", 3.0, 3.0) if uncertain else NoiseSpec()
    T_s = max(0.01, step)  # the paper's 0.01 s, or one step of a coarser test run
    link = LinkSpec(T_s=T_s, tau_d=1.0, theta=0.10) if uncertain else LinkSpec(T_s=T_s)
    a, b = (-40.0, 0.0, 100.0), (40.0, 0.0, 100.0)
    vehicles = tuple(
        VehicleSpec(id=i, kind="uav", p0=p, goal=g, radius=5.0, l=5.0, v_m=10.0, noise=noise, link=link)
        for i, p, g in (("uav-1", a, b), ("uav-2", b, a))
    )
    return ScenarioSpec(
        name="head_on",
        vehicles=vehicles,
        step=step,
        duration=duration,
        seed=2024,
        controller=ControllerGains(k_p=1.0, band=3.0, k_t=k_t),
    )


@dataclass(frozen=True)
class HeadOn:
    """Outcome of one head-on run: arrival times (s, ``None`` = never within ``1 m + b`` of the goal)."""

    k_t: float
    uncertain: bool
    r_s: float
    arrival: tuple[float | None, float | None]
    stalled_s: float
    final_gap_to_goal: float
    min_e_o_margin: float
    min_true_margin: float

    @property
    def deadlock(self) -> bool:
        return any(a is None for a in self.arrival)

    def as_dict(self) -> dict[str, Any]:
        return {**vars(self), "deadlock": self.deadlock}


def head_on_run(k_t: float, uncertain: bool, *, duration: float = 60.0, step: float = 0.01) -> tuple[HeadOn, Any]:
    """Fly :func:`head_on_spec`.

    Arrival: within ``1 m + b`` of the goal (the controller steers the noisy
    estimate, so a vehicle hovers up to ``b`` off).  "Stalled": time during
    which both speeds were below 0.1 m/s more than 5 m from their goals.
    """
    spec = head_on_spec(k_t=k_t, uncertain=uncertain, duration=duration, step=step)
    res = Engine(spec).run()
    goal = np.array([v.target for v in spec.vehicles])
    gap = np.linalg.norm(res.p - goal[None], axis=2)  # (steps, 2)
    arrival: list[float | None] = []
    for i in range(2):
        hit = np.flatnonzero(gap[:, i] < 1.0 + spec.vehicles[i].noise.b)
        arrival.append(float(res.t[hit[0]]) if hit.size else None)
    speed = np.linalg.norm(res.v, axis=2)
    stalled = np.all((speed < 0.1) & (gap > 5.0), axis=1)
    pairs = np.arange(res.pairs.own.size)
    out = HeadOn(
        k_t=k_t,
        uncertain=uncertain,
        r_s=float(res.pairs.r_s_plus_r_o[0] - 5.0),
        arrival=(arrival[0], arrival[1]),
        stalled_s=float(stalled.sum() * spec.step),
        final_gap_to_goal=float(gap[-1].max()),
        min_e_o_margin=float(np.nanmin(res.margin_e_o(pairs))),
        min_true_margin=float(np.min(res.margin_true(pairs))),
    )
    return out, res


def formation_figure(runs: dict[tuple[float, bool], tuple[FloatArray, FloatArray]], path: Path) -> Path:
    """Formation error against time for each delay and variant (cf. Fig. formationcontrol(b))."""
    fig, (ax,) = new_figure(6.5, 3.2)
    for (tau, own_delayed), (t, err) in runs.items():
        if own_delayed or tau == max(FORMATION_DELAYS):
            style = "-" if own_delayed else ":"
            label = f"tau = {tau:g} s" + ("" if own_delayed else " (own position current)")
            ax.plot(t, np.maximum(err, 1e-3), lw=1.0, ls=style, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("formation error (m)")
    ax.set_title("displacement-based formation, ring of 4, k = 1/s, 20 m square", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, path)


def head_on_figure(runs: list[tuple[HeadOn, Any]], path: Path) -> Path:
    """Ground tracks of the head-on runs."""
    fig, axes = new_figure(9.0, 5.0, ncols=2, nrows=2)
    for ax, (ho, res) in zip(axes, runs, strict=True):
        for i in range(2):
            line = ax.plot(res.p[:, i, 0], res.p[:, i, 1], lw=1.0, label=f"UAV {i + 1}")[0]
            ax.plot(res.p[0, i, 0], res.p[0, i, 1], "o", ms=3, color=line.get_color())
            ax.plot(res.p[-1, i, 0], res.p[-1, i, 1], "s", ms=3, color=line.get_color())
        ax.set_title(
            f"k_t = {ho.k_t:g}, {'case B' if ho.uncertain else 'no'} uncertainty: "
            + ("deadlock" if ho.deadlock else f"both arrive by {max(a or 0 for a in ho.arrival):.1f} s"),
            fontsize=8,
        )
        ax.set_xlim(-45, 45)
        ax.set_ylim(-20, 20)  # same scale in every panel; a deadlock is a straight line that stops short
        ax.set_xlabel("east (m)", fontsize=8)
        ax.set_ylabel("north (m)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, title="dot: start, square: end", title_fontsize=7)
    return save(fig, path)
