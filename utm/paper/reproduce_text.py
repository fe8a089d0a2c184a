"""The text of ``docs/reproduction.md``, generated from a :class:`~utm.paper.reproduce.Reproduction`.

Tables come from the measured numbers; the explanations that depend on an
outcome are chosen by that outcome, so a rerun that changes a result cannot
leave a stale sentence behind.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from utm.core import certify_held_age, n_max_for_risk

if TYPE_CHECKING:
    from utm.paper.reproduce import Reproduction

__all__ = ["markdown"]


def _t(x: float | None) -> str:
    return "never" if x is None else f"{x:.2f} s"


def _inputs(d: dict[str, float]) -> str:
    keys = ("r_m", "r_o", "l", "v_m", "v_o", "b", "b_o", "v_b", "v_bo", "T_s", "tau_dm", "theta_m")
    return ", ".join(f"{k}={d[k]:g}" for k in keys)


def _radii(rep: Reproduction) -> list[str]:
    lines = [
        "## 1. Every radius the paper reports (Theorem 2)",
        "",
        "`r_s = sqrt((r_m + r_o)^2 + r_v^2) + r_e - r_o`, `r_v = (v_m + v_o) / l`,",
        "`r_e = theta_m T_s / (1 - theta_m) v_o + v_o tau_dm + b + b_o`, computed by `utm.core.certify`",
        "(also `utm paper radii`). Agreement = equal at the paper's two decimals.",
        "",
        "| case | section | inputs (m, s, m/s) | computed r_s (m) | paper (m) | agreement | condition (iii) |",
        "|---|---|---|---:|---:|---|---|",
    ]
    for r in rep.radii:
        inputs = {k: float(v) for k, v in vars(r.published.inputs).items()}
        lines.append(
            f"| {r.published.name} | {r.published.section} | {_inputs(inputs)} | {r.computed:.4f} | "
            f"{r.published.paper:.2f} | {'yes' if r.matches else '**no**'} | "
            f"{'holds' if r.condition_iii else 'fails'} |"
        )
    lines.append("")
    for r in rep.radii:
        if not r.matches:
            lines += [f"**{r.published.name}** does not follow from the formula: {r.published.note}", ""]
    for r in rep.radii:
        if r.matches and r.published.note:
            lines += [f"*{r.published.name}*: {r.published.note}", ""]
    return lines + _formula2(rep)


def _formula2(rep: Reproduction) -> list[str]:
    risk = 1e-6
    lines = [
        "The paper's numbers are formula 1's (`quan-fu-cai-2022/theorem-2`), and stay so. On a hold-last-value",
        "link formula 1 is not a bound ([formula2.md](formula2.md)); the same cases under formula 2",
        f"(`utm/held-age-bound`, `n_max` from a risk of {risk:g} per flight hour at the printed `theta_m`, `T_s`):",
        "",
        "| case | formula 1 r_s (m) | n_max | age bound (s) | formula 2 r_s (m) |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rep.radii:
        i = r.published.inputs
        n, _ = n_max_for_risk(np.asarray(i.theta_m).item(), np.asarray(i.T_s).item(), risk)
        f2 = certify_held_age(i, n)
        lines.append(
            f"| {r.published.name} | {r.computed:.4f} | {n} | {float(f2.age_bound):.3f} | {float(f2.r_s):.4f} |"
        )
    return [*lines, ""]


def _flights(rep: Reproduction) -> list[str]:
    lines = [
        "## 2. The Section IV simulations",
        "",
        "Flown by `sim_agents.Engine` from the packaged scenario files `sim_agents/scenarios/paper_*.toml`",
        "(every choice the paper leaves open is stated at the top of each file: controller gains, goals, noise",
        "generator, the three obstacles' headings). Step 0.01 s = T_s. Radii come from `utm.core` (the UAV uses",
        "one r_s against all obstacles, the largest, as Theorem 4's single r_s). For several obstacles the",
        "minimum over the obstacles is used, as in the paper's figures. 'first below' is the first recorded step",
        "at which the quantity is below its threshold.",
        "",
        "| run | r_s (m) | cond. (iii) | `||e_o||` < r_s + r_o: measured | paper | true distance < r_m + r_o |"
        " `||xi - xi_o||` < r_s + r_o: measured / paper | min `||e_o||` margin (m) | min true margin (m) | agreement |",
        "|---|---:|---|---|---|---|---|---:|---:|---|",
    ]
    for f in rep.flights:
        paper_e = "never" if f.run.paper_e_o_first_below is None else f"about {f.run.paper_e_o_first_below:g} s"
        paper_xi = "—" if f.run.paper_xi_first_below is None else f"about {f.run.paper_xi_first_below:g} s"
        lines.append(
            f"| {f.run.section} {f.run.key} | {f.r_s:.2f} | {'holds' if f.condition_iii else 'fails'} | "
            f"{_t(f.e_o_first_below)} | {paper_e} | {_t(f.true_first_below)} | {_t(f.xi_first_below)} / {paper_xi} | "
            f"{f.min_e_o_margin:.2f} | {f.min_true_margin:.2f} | {f.agreement} |"
        )
    differs = [f for f in rep.flights if f.agreement == "differs"]
    collided = [f for f in rep.flights if f.true_first_below is not None]
    lines += [
        "",
        "**Reading.** "
        + (
            "The qualitative results all agree with the paper: with condition (iii) (cases A and B, one and three "
            "obstacles) `||e_o||` never goes below `r_s + r_o`; in case C, where (iii) fails, it does; and the "
            "cooperative run keeps `||e_o|| >= r_s + r_o` although (iii) fails, as Remark 6 expects. "
            if not differs
            else "Runs whose qualitative outcome differs from the paper: "
            + ", ".join(f.run.key for f in differs)
            + ". "
        )
        + (
            "No run has a true collision (the true distance stays above `r_m + r_o` in every run, also in case C: "
            "the radius has slack beyond what the violated `||e_o||` claim costs here)."
            if not collided
            else "True collisions in: " + ", ".join(f"{f.run.key} at {_t(f.true_first_below)}" for f in collided) + "."
        ),
        "",
        "**Timing differences, and why they are not tuned away.** The time of the first violation in case C",
        "(and the time the true filtered distance first dips below `r_s + r_o` in case B) depends on things the",
        "paper does not print: its controller (only 'an obstacle avoidance controller'; ours is sim_agents' Lemma 1",
        "controller with a 3 m switching band and a keep-right term), the noise realisation (ours: a rotating",
        "vector on both bounds of Assumption 1, random plane and phase from the scenario seed; the paper's is",
        "unspecified), the loss realisation, and for three obstacles their headings (the paper gives only speeds;",
        "ours converge on the UAV's start). The violation in case C comes from the noise rates exceeding the",
        "UAV's speed margin (`v_b + v_bo = 11 > v_m - v_o = 5`), so *when* it first happens is when the noise",
        "phase first lines up with the escape direction — a property of the realisation, not of the method.",
        "`||xi - xi_o|| < r_s + r_o` in case B (the paper: 'after t = 5 s' / 'about 10 s') is expected whenever",
        "uncertainty is present: the controller keeps the *estimate* on the sphere, so the truth is inside it",
        "by up to `r_e`.",
        "",
    ]
    for f in rep.flights:
        lines.append(f"![{f.run.key}](img/paper-{f.run.key}.png)")
        if f.run.case in ("B", None):
            lines.append(f"![{f.run.key} tracks](img/paper-{f.run.key}-tracks.png)")
    lines.append("")
    return lines


def _assumption(rep: Reproduction) -> list[str]:
    lines = [
        "## 3. Assumption verification (Case B): hold-last-value against the averaged model",
        "",
        "The same input `xi_o(t)` drives eq. (packetloss) — sim_agents' `BroadcastLink` (loss drawn per packet,",
        "delay line, hold-last-value) — and eq. (differentialequation), integrated exactly;",
        "`eps_o = xi_hat_o - xi_bar_o`. Case B: T_s = 0.01 s, tau_d = 1 s, theta = 10 %, b_o = 1 m, v_bo = 1 m/s.",
        "Two inputs: the paper's (the constant-velocity obstacle, 5 m/s) and a manoeuvring one (the Case B UAV's",
        "filtered position, v_o bound 10 m/s).",
        "",
        "| input | samples | max `||eps_o||` (m) | b_o (m) | loss term `theta T_s/(1-theta) v_o` (m) |"
        " longest loss streak | max step rate `||d eps_o|| / T_s` (m/s) | v_bo (m/s) | distinct values | KS D |"
        " p (plain KS, fitted) | p (Lilliefors) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in rep.checks:
        lines.append(
            f"| {c.name} | {c.samples} | {c.max_norm:.3f} | {c.b_o:g} | {c.loss_term:.4f} | {c.longest_streak} | "
            f"{c.max_rate:.1f} | {c.v_bo:g} | {c.distinct_values} | {c.ks_statistic:.3f} | {c.ks_p_naive:.3g} | "
            f"{c.ks_p_lilliefors:.3g} |"
        )
    normal = [c for c in rep.checks if c.ks_p_lilliefors >= 0.05]
    bound = all(c.max_norm <= c.b_o for c in rep.checks)
    rate = all(c.max_rate <= c.v_bo for c in rep.checks)
    lines += [
        "",
        "- **Normality "
        + (
            "does not reproduce.** The Kolmogorov-Smirnov test against a normal with fitted mean and standard "
            "deviation rejects it for every input"
            if not normal
            else "reproduces for " + ", ".join(c.name for c in normal) + ".** The Kolmogorov-Smirnov test accepts it"
            " there and rejects it elsewhere"
        )
        + " (Lilliefors p-values in the table). The plain `scipy.stats.kstest` p-value is not valid when the "
        "parameters are fitted from the same data (it is too large, i.e. too lenient); the Lilliefors p-value "
        "(`scipy.stats.goodness_of_fit`, parameters refitted on each of 999 Monte Carlo samples, so 0.001 is its "
        "floor) is the honest one. For the paper's input the error is lattice-valued: with constant velocity the "
        "held value lags by a whole number of packets, so `eps_o` takes a handful of values "
        "`v_o T_s (n - theta/(1-theta))` (`distinct values` above) with most mass on one of them — no continuous "
        "distribution fits it; with the manoeuvring input it is not lattice-valued but still far from normal.",
        "- **Position bound "
        + ("holds" if bound else "fails")
        + "**: `max ||eps_o|| <= b_o = 1 m`. But the loss term of `r_e`, `theta T_s/(1-theta) v_o`, is the *mean* "
        "lag; the largest lag is set by the longest loss streak (`(streak + 1) T_s v_o`), a multiple of it. Here "
        "`b_o` absorbs the difference; with larger `T_s` it does not (see docs/montecarlo.md).",
        "- **Rate bound "
        + ("holds" if rate else "does not hold pointwise")
        + "**: each held value is a step, so `eps_o` jumps by about `v_o T_s` per lost packet when the next one "
        "arrives, a rate of `n v_o` m/s after `n` losses, far above `v_bo` (in continuous time the derivative of a "
        "step is unbounded). Assumption 2's `||eps_o'|| <= v_bo` is a property of the smoothed model only.",
        "",
    ]
    for c in rep.checks:
        key = "obstacle" if "obstacle" in c.name else "uav"
        lines.append(f"![assumption {key}](img/paper-assumption-{key}.png)")
    lines.append("")
    return lines


def _discussion(rep: Reproduction) -> list[str]:
    lines = [
        "## 4. Section IV.C: formation control under delay, and deadlock",
        "",
        "**Formation control.** The paper prints the four start positions, `l = 5`, `v_m = 10 m/s`, and a figure;",
        "not the topology, the desired shape, the gain or the delay. Chosen here: ring 1-2-3-4-1, a 20 m square,",
        "`v_c,i = sat(k sum_j ((p_j - p_i) - (d_j - d_i)))` with `k = 1/s`, flown with sim_agents' exact dynamics.",
        "Two ways the delay can enter: relative data equally old (`p_j(t - tau) - p_i(t - tau)`, the setting of",
        "Olfati-Saber and Murray 2004 that the paper cites) or the own position current.",
        "",
        "| tau (s) | relative data equally old | settles within 1 m at | max error over the last 10 s (m) |",
        "|---:|---|---|---:|",
    ]
    for row in rep.formation:
        lines.append(
            f"| {row['tau_s']:g} | {'yes' if row['relative_data_equally_old'] else 'no (own position current)'} | "
            f"{_t(row['settling_time_1m_s'])} | {row['error_last_10s_max_m']:.3g} |"
        )
    slow = [r for r in rep.formation if r["relative_data_equally_old"] and r["settling_time_1m_s"] is None]
    lines += [
        "",
        "Reproduced in the paper's sense: with equally old relative data the formation settles more slowly as the"
        " delay grows and "
        + (
            f"does not settle at all from tau = {min(r['tau_s'] for r in slow):g} s (sustained oscillation),"
            if slow
            else "still settles at every delay tried,"
        )
        + " as the delay-stability bound of the cited consensus result predicts. With the own position current the "
        "same law is insensitive to the delay: the paper's conclusion depends on how the controller uses its data.",
        "",
        "![formation](img/paper-formation.png)",
        "",
        "**Deadlock.** The trapezoid tunnel needs walls, which the simulator does not model: not reproduced.",
        "Measurable instead: two identical cooperative UAVs (r = 5 m, l = 5, v_m = 10 m/s) exchanging places",
        "head-on along the x axis with sim_agents' Lemma 1 controller, with and without its keep-right term",
        "(`k_t`), and without uncertainty or with Case B's (rotating noise b = v_b = 3, tau_d = 1 s, theta = 10 %).",
        "Arrival: within 1 m + b of the goal.",
        "",
        "| k_t | uncertainty | r_s (m) | arrival UAV 1 / 2 | time both stalled (s) | deadlock |"
        " min `||e_o||` margin (m) | min true margin (m) |",
        "|---:|---|---:|---|---:|---|---:|---:|",
    ]
    for h in rep.head_on:
        lines.append(
            f"| {h.k_t:g} | {'case B' if h.uncertain else 'none'} | {h.r_s:.2f} | "
            f"{_t(h.arrival[0])} / {_t(h.arrival[1])} | {h.stalled_s:.1f} | {'**yes**' if h.deadlock else 'no'} | "
            f"{h.min_e_o_margin:.2f} | {h.min_true_margin:.2f} |"
        )
    dead = [h for h in rep.head_on if h.deadlock]
    lines += [
        "",
        (
            "The perfectly symmetric encounter deadlocks when nothing breaks the symmetry: "
            + ", ".join(f"k_t = {h.k_t:g} with {'case B' if h.uncertain else 'no'} uncertainty" for h in dead)
            + " — both UAVs stop on each other's sphere, the radial escape exactly cancelling goal seeking. "
            if dead
            else "No run deadlocks. "
        )
        + "The keep-right term removes it; uncertainty (noise that differs per vehicle) also breaks the symmetry "
        "in this run, which is luck rather than design. The paper's point that the larger safety radius prevents"
        " deadlock is a tunnel-geometry argument that this free-space encounter cannot test. In the uncertain runs "
        "condition (iii) fails (`v_m = v_o`), and `||e_o||` dips slightly below `r_s + r_o` (cooperative, Remark 6 is "
        "not a proof) while the true distance keeps a large margin.",
        "",
        "![head-on](img/paper-head-on.png)",
        "",
    ]
    return lines


def markdown(rep: Reproduction, command: str) -> str:
    """The whole of ``docs/reproduction.md``."""
    lines = [
        "# Reproduction of Quan, Fu, Cai (IEEE T-ITS 2022), Section IV",
        "",
        "Generated by `utm paper reproduce` (`utm/paper/reproduce.py`); do not edit by hand — rerun:",
        "",
        f"    {command}",
        "",
        f"It takes about {rep.wall_s / 60:.1f} min on this machine (2 shared cores) and writes this file,",
        "`docs/results/reproduction.json` and `docs/img/paper-*.png`. Every number below comes from that run:",
        "radii from `utm.core`, flights from `sim_agents` and its scenario files. Nothing is fitted to the paper.",
        "The Monte Carlo study of the guarantee is in [montecarlo.md](montecarlo.md).",
        "",
    ]
    lines += _radii(rep) + _flights(rep) + _assumption(rep) + _discussion(rep)
    return "\n".join(lines)
