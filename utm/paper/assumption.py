"""The paper's "assumption verification" (Section IV.A.1, Case B): hold-last-value against the averaged model.

The same input ``xi_o(t)`` drives

- eq. (packetloss), the real receiver: every ``T_s`` a packet carrying
  ``xi_o(t - tau_d)`` arrives unless lost (probability ``theta``, one draw per
  packet); on loss the last value is held — flown with
  :class:`sim_agents.link.BroadcastLink`, the simulator's own link;
- eq. (differentialequation), the averaged model of Assumption 2:
  ``xi_bar' = -a (xi_bar - xi_o(t - tau_d))`` with ``a = (1 - theta) / (theta T_s)``,
  ``xi_bar(0) = xi_o(-tau_d)``, integrated exactly for an input linear over
  each step (first-order hold).

``eps_o = xi_hat_o - xi_bar_o`` is what Assumption 2 calls the estimate
noise.  Checked: its bound ``||eps_o|| <= b_o``; its rate against ``v_bo``
(as the step of the sampled staircase, ``||eps_o(t + T_s) - eps_o(t)|| / T_s``);
and the Kolmogorov-Smirnov normality test the paper reports, both the plain
``scipy.stats.kstest`` with the fitted mean and standard deviation (what a
reader would run; its p-value is too large when the parameters are fitted)
and the Lilliefors-corrected version (``scipy.stats.goodness_of_fit`` with
parameters refitted on every Monte Carlo sample).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from sim_agents.dynamics import FloatArray
from sim_agents.link import BroadcastLink
from utm.paper.figures import new_figure, save

__all__ = ["AssumptionCheck", "averaged_model", "check_assumption", "hold_last_value"]


def hold_last_value(
    xi: FloatArray, k0: int, period: int, delay: int, theta: float, rng: np.random.Generator
) -> tuple[FloatArray, np.ndarray]:
    """Eq. (packetloss) on a step grid: ``xi`` is ``(K, 3)`` at steps ``k0 .. k0 + K - 1``.

    ``period`` and ``delay`` are in steps.  Returns the held values (NaN
    before the first arrival) and, per step, whether a packet arrived.
    """
    link = BroadcastLink(
        period_ticks=[period], phase_ticks=[0], delay_ns=[delay * 1000], theta=[theta], tick_ns=1000, rng=rng
    )
    out = np.empty_like(xi)
    arrived = np.zeros(xi.shape[0], dtype=bool)
    zero = np.zeros((1, 3))
    for i in range(xi.shape[0]):
        k = k0 + i
        link.send(k, xi[i : i + 1], zero)
        arrived[i] = len(link.deliver(k)) > 0
        out[i] = link.held_p[0]
    return out, arrived


def averaged_model(xi_delayed: FloatArray, h: float, a: float) -> FloatArray:
    """Eq. (differentialequation): ``x' = -a (x - y)``, ``x(0) = y(0)``, ``y`` linear between samples ``h`` apart."""
    e = np.exp(-a * h)
    g = 1.0 - (1.0 - e) / (a * h)  # weight of the input's change over a step (first-order hold)
    x = np.empty_like(xi_delayed)
    x[0] = xi_delayed[0]
    for i in range(1, xi_delayed.shape[0]):
        y0, y1 = xi_delayed[i - 1], xi_delayed[i]
        x[i] = e * x[i - 1] + (1.0 - e) * y0 + g * (y1 - y0)
    return x


@dataclass(frozen=True)
class AssumptionCheck:
    """Statistics of ``eps_o`` for one input (m, m/s); ``axis`` is the component tested for normality."""

    name: str
    T_s: float
    tau_d: float
    theta: float
    v_o: float
    b_o: float
    v_bo: float
    samples: int
    axis: int
    max_norm: float
    loss_term: float
    max_rate: float
    longest_streak: int
    distinct_values: int
    mode_share: float
    mean: float
    std: float
    ks_statistic: float
    ks_p_naive: float
    ks_p_lilliefors: float
    t: FloatArray
    eps: FloatArray

    def as_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in vars(self).items() if k not in ("t", "eps")}
        d["bound_holds"] = self.max_norm <= self.b_o
        d["rate_bound_holds"] = self.max_rate <= self.v_bo
        d["normal_at_5pct_lilliefors"] = self.ks_p_lilliefors >= 0.05
        return d


def check_assumption(
    name: str,
    xi_o: FloatArray,
    k0: int,
    h: float,
    *,
    T_s: float,
    tau_d: float,
    theta: float,
    v_o: float,
    b_o: float,
    v_bo: float,
    seed: int,
    mc_samples: int = 999,
) -> AssumptionCheck:
    """Compare the two models on ``xi_o`` (``(K, 3)`` m at steps ``k0 ..``, step ``h`` = ``T_s``) from ``t = 0``."""
    period, delay = round(T_s / h), round(tau_d / h)
    rng = np.random.default_rng(seed)
    held, arrived = hold_last_value(xi_o, k0, period, delay, theta, rng)
    start = -k0  # index of t = 0
    delayed = xi_o[start - delay :][: xi_o.shape[0] - start]
    bar = averaged_model(delayed, h, (1.0 - theta) / (theta * T_s))
    eps = held[start:] - bar
    t = np.arange(eps.shape[0], dtype=np.float64) * h
    spread = eps.std(axis=0)
    axis = int(np.argmax(spread))
    x = eps[:, axis]
    rate = np.linalg.norm(np.diff(eps[::period], axis=0), axis=1) / T_s
    lost_run = _longest_gap(arrived[start:], period)
    mean, std = float(x.mean()), float(x.std(ddof=1))
    ks = stats.kstest(x, "norm", args=(mean, std))
    lf = stats.goodness_of_fit(
        stats.norm, x, statistic="ks", n_mc_samples=mc_samples, rng=np.random.default_rng(seed + 1)
    )
    values, counts = np.unique(np.round(x, 9), return_counts=True)
    return AssumptionCheck(
        name=name,
        T_s=T_s,
        tau_d=tau_d,
        theta=theta,
        v_o=v_o,
        b_o=b_o,
        v_bo=v_bo,
        samples=int(x.size),
        axis=axis,
        max_norm=float(np.linalg.norm(eps, axis=1).max()),
        loss_term=theta * T_s / (1 - theta) * v_o,
        max_rate=float(rate.max()),
        longest_streak=lost_run,
        distinct_values=int(values.size),
        mode_share=float(counts.max() / x.size),
        mean=mean,
        std=std,
        ks_statistic=float(ks.statistic),
        ks_p_naive=float(ks.pvalue),
        ks_p_lilliefors=float(lf.pvalue),
        t=t,
        eps=eps,
    )


def _longest_gap(arrived: np.ndarray, period: int) -> int:
    """Longest run of consecutive broadcast slots (every ``period`` steps) without an arrival: lost packets."""
    best = run = 0
    for a in arrived[::period]:
        run = 0 if a else run + 1
        best = max(best, run)
    return best


def assumption_figure(check: AssumptionCheck, path: Path) -> Path:
    """Time series and histogram of ``eps_o`` with the fitted normal (cf. Fig. prodenfunction)."""
    fig, (a1, a2) = new_figure(9.0, 3.2, ncols=2)
    x = check.eps[:, check.axis]
    a1.plot(check.t, x, lw=0.6, color="tab:purple")
    a1.axhline(check.loss_term, color="k", lw=0.8, ls="--", label=f"theta T_s/(1-theta) v_o = {check.loss_term:.4f} m")
    a1.set_xlabel("t (s)")
    a1.set_ylabel(f"eps_o,{'xyz'[check.axis]} = held - averaged (m)")
    a1.set_title(check.name, fontsize=9)
    a1.legend(fontsize=7)
    a1.grid(alpha=0.3)
    a2.hist(x, bins=60, density=True, color="tab:purple", alpha=0.6, label="eps_o samples")
    grid = np.linspace(x.min(), x.max(), 300)
    a2.plot(grid, stats.norm.pdf(grid, check.mean, check.std), color="k", lw=1.0, label="normal, fitted mean/std")
    a2.set_title(
        f"KS D = {check.ks_statistic:.3f}, p (Lilliefors) = {check.ks_p_lilliefors:.3g}; "
        f"{check.distinct_values} distinct values",
        fontsize=9,
    )
    a2.set_xlabel("eps_o (m)")
    a2.legend(fontsize=7)
    a2.grid(alpha=0.3)
    return save(fig, path)
