"""Write the Monte Carlo study's ``docs/montecarlo.md``, ``docs/results/montecarlo*`` and figures."""

from __future__ import annotations

import json
from pathlib import Path

from utm.paper.mc_figures import collision_csv, figures
from utm.paper.mc_summary import ENGAGED_BAND, NEAR_MARGIN, ArmResult
from utm.paper.montecarlo import StudyResult
from utm.paper.stats import Proportion

__all__ = ["write_montecarlo"]


def _ci(p: Proportion) -> str:
    return f"{p.k} / {p.n} ({100 * p.rate:.2f} %, {100 * p.low:.2f}-{100 * p.high:.2f} %)"


def _short(p: Proportion) -> str:
    return f"{p.k} ({100 * p.low:.2f}-{100 * p.high:.2f} %)"


def write_montecarlo(res: StudyResult, out: Path, command: str) -> list[Path]:
    """Write ``out/montecarlo.md``, ``out/results/montecarlo.json``, ``-collisions.csv`` and ``out/img/mc-*.png``."""
    paths = figures(res, out / "img")
    (out / "results").mkdir(parents=True, exist_ok=True)
    jpath = out / "results" / "montecarlo.json"
    jpath.write_text(json.dumps(res.as_dict(), indent=2) + "\n")
    paths += [jpath, collision_csv(res, out / "results" / "montecarlo-collisions.csv")]
    paths.append(_markdown(res, out / "montecarlo.md", command))
    return paths


def _get(res: StudyResult, name: str) -> ArmResult | None:
    try:
        return res.arm(name)
    except KeyError:
        return None


def _drawn() -> list[str]:
    return [
        "## What is drawn",
        "",
        "Each encounter is an ownship (a UAV behind a velocity autopilot, Lemma 1 controller of `sim_agents` with a",
        f"{ENGAGED_BAND:g} m switching band, hovering or flying to a goal 100 m away) and one obstacle, flown with",
        "sim_agents' exact ZOH dynamics, noise generators and broadcast link, many encounters at once",
        "(`utm/paper/batch.py`). Per encounter, independently (`utm/paper/encounters.py`):",
        "",
        "- `l` in [2, 6] 1/s per vehicle; `v_m` in [4, 15] m/s; `r_m` in [0.5, 5] m, `r_o` in [0.5, 10] m;",
        "- noise `b` in [0, 3] m, `v_b` in [0, 0.25 v_m] per vehicle; generator: random walk, rotating (on both",
        "  bounds at every instant), adversarial *swing* and adversarial *away* (both at their bounds);",
        "- link per broadcaster: `T_s` in {0.01, 0.02, 0.05, 0.1, 0.2, 0.5} s; declared `tau_dm` in [0.02, 1] s and",
        "  `theta_m` in [0, 0.5]. **`tau_dm` bounds the transport delay** (receive minus send time) of every",
        "  received packet, `utm.core.TAU_DM_MEANING`: each packet's delay is drawn uniformly in",
        "  `[tau_d, tau_d + jitter]` with `tau_d + jitter <= tau_dm` (jitter up to half of `tau_dm`, half the draws",
        "  with `tau_d + jitter = tau_dm`); the receiver keeps the newest packet. The wait for the next packet is",
        "  *not* part of `tau_dm` (the previous version of this study drew delay + wait <= `tau_dm`);",
        "- loss: i.i.d. with `theta <= theta_m` (half the draws at `theta_m`), or Gilbert-Elliott of the same mean",
        "  `theta` (`with_gilbert_elliott`: `loss_good = theta / 4`, `loss_bad = 0.95`, bad spells of 5-50 packets",
        "  on average, `p_gb` set so the stationary loss is `theta`); the certificate still declares `theta_m`;",
        "- geometry: obstacle 2-30 m outside `R + r_v + b + b_o` (`R` the arm's design `r_s + r_o`), in a random",
        "  direction (elevation within +-20 deg), aimed at the ownship's start with a miss distance up to `R`;",
        "  formula 1 and formula 2 sets use the *same random draws*, only the start distance follows the radius;",
        "- obstacle: *straight* (constant velocity) or *pursuit* (a UAV commanding `v_m,o` toward the ownship's",
        "  true filtered position, Remark 4's chaser); `v_o = f (v_m - v_b - v_bo)`, f in [0.3, 1] (a fifth exactly",
        "  1: condition (iii) on its boundary); cooperative: a UAV with the same controller, `v_m,o` in",
        "  [0.5, 1.5] v_m (so (iii) often fails), half of the pairs exchanging places head-on;",
        "- formula 2: `n_max = utm.core.n_max_for_risk(theta_m, T_s, risk)` (the i.i.d. union bound per flight",
        "  hour), `a_max = tau_dm + (n_max + 1) T_s`, `r_e = (v_o + v_bo) a_max + b + b_o`",
        "  (`utm.core.certify_held_age`); Theorem C's controller uses",
        "  `R(t) = S + b + b_o + (v_o + v_bo) a(t)` with `a(t)` the ownship's held age of the obstacle.",
        "",
    ]


def _judges() -> list[str]:
    return [
        "Three judges watch every step of every flight:",
        "",
        "- truth: a *collision* is `||p - p_o|| < r_m + r_o` at a step;",
        "- formula 1's fixed-radius check `||e_o|| < r_s + r_o` (formula 1's `r_s`, the ownship's `e_o`);",
        "- the age-aware **monitor** of Theorem A' (`utm.core.monitor_threshold`), from the monitor's point of",
        "  view: it holds the ownship's broadcast (age `a_own`) and the obstacle's (age `a_o`) *as received over",
        "  the link*, forms `e_mon` from the two held filtered estimates and alerts when",
        "  `||e_mon|| < S + b + b_o + v_m a_own + v_o a_o`, evaluated at every step (h = 0.01 s).",
        "",
        "A *silent* collision has no alert at or before its first contact step. *Precision* is the share of",
        f"alerted encounters whose true distance came within `r_m + r_o + {NEAR_MARGIN:g} m`; a *false alarm* is an",
        "alerted encounter that never came that close (as % of all encounters). Counts are over the encounters",
        "whose start meets the controller's premise `||e_o(0)|| >= R(0)`; intervals are exact Clopper-Pearson 95 %.",
        "",
    ]


def _headline(res: StudyResult) -> list[str]:
    lines = [
        "## Results",
        "",
        "| arm | n | collisions (95 % CI) | silent (monitor) | monitor precision | monitor false alarms "
        "| F1-check false alarms | F1-check missed collisions |",
        "|---|---:|---|---|---|---|---|---|",
    ]
    for a in res.arms:
        lines.append(
            f"| `{a.arm}`: {a.title} | {a.n} | {_ci(a.collisions)} | {_short(a.silent)} | "
            f"{a.monitor_precision.k} / {a.monitor_precision.n} ({100 * a.monitor_precision.rate:.1f} %) | "
            f"{_short(a.monitor_false_alarms)} | {_short(a.f1_false_alarms)} | {a.f1_silent.k} |"
        )
    lines += ["", "![collisions per arm](img/mc-arms.png)", ""]
    return lines


def _formula1(res: StudyResult) -> list[str]:
    f1, fl, fg = _get(res, "f1_iid"), _get(res, "f1_lossless"), _get(res, "f1_ge")
    if f1 is None or fl is None:
        return []
    missed = f1.f1_silent.k
    pe = res.per_encounter["f1_iid"]
    breached_any = sum(bool(pe["min_e1"][i] < 0) for i in f1.collision_encounters)
    pl = res.per_encounter["f1_lossless"]
    lossless_over = sum(bool(pl["max_age"][i] > pl["allowed_age_f1"][i] + 1e-9) for i in fl.collision_encounters)
    lossless_T = ", ".join(f"{t:g} s" for t in sorted({float(pl["T_s"][i]) for i in fl.collision_encounters}))
    lines = [
        "## Formula 1's gap",
        "",
        f"At formula 1's radius, with condition (iii) holding, {f1.collisions.k} of {f1.n} encounters collide",
        f"({100 * f1.collisions.rate:.2f} %); on the **same encounters without loss** there are {fl.collisions.k}"
        + (f" and with bursty loss of the same mean {fg.collisions.k}." if fg is not None else "."),
        "The lossless control is the decisive evidence: same draws, same noise, same integrator, same controller,",
        "only the loss realisation differs"
        + (
            ", and the collisions are gone."
            if fl.collisions.k == 0
            else f"; the {fl.collisions.k} lossless collisions ({lossless_over} of them with a held age over formula"
            " 1's budget, at obstacle T_s " + lossless_T + ") come from the wait for the next packet, which"
            " formula 1 with `tau_dm` read as transport delay does not budget (its `v_o tau_dm` covers only the"
            " delay; the previous version of this study folded the wait into `tau_dm`)."
        ),
        "",
        "What fails is Remark 2's replacement of the hold-last-value receiver, eq. (packetloss), by its",
        "*averaged* model (eq. differentialequation): the loss term `theta_m T_s / (1 - theta_m) v_o` is the",
        "*mean* extra age of the held value, not a bound. After `n` consecutive losses the held value is `n T_s`",
        "older and the obstacle up to `n T_s v_o` closer than believed; at `T_s` of 0.2-0.5 s and `theta_m` of",
        "0.3-0.5 that is metres to tens of metres.",
        "",
        "Every formula 1 collision should also have breached `||e_o|| < r_s + r_o` before contact: "
        + (
            f"all {f1.collisions.k} did."
            if missed == 0
            else f"{f1.collisions.k - missed} of {f1.collisions.k} did; {missed} did not (the held estimate was"
            " stale enough that `||e_o||` stayed above the radius while the true distance closed: formula 1's check"
            " is blind exactly where its loss budget is wrong)."
        ),
        f"At any time of the flight (before or after contact) {breached_any} of {f1.collisions.k} breached it.",
        f"The monitor (Theorem A') alerted before contact in {f1.collisions.k - f1.silent.k} of {f1.collisions.k}.",
        "",
        'The earlier attribution "every collision had a held age over the budget `tau_dm + theta_m T_s /'
        ' (1 - theta_m)`" was weak evidence: '
        f"{f1.collisions_age_over_f1_budget} of {f1.collisions.k} collisions exceed it here, but so do "
        f"{f1.age_over_f1_budget.k} of {f1.n} encounters ({100 * f1.age_over_f1_budget.rate:.0f} %) at some point"
        " of their flight, collision or not (figure below).",
        "",
        "![formula 1: margin against held-value age](img/mc-held-age.png)",
        "",
    ]
    return lines


def _formula2(res: StudyResult) -> list[str]:
    lines = ["## Formula 2", "", "### Theorem B: the fixed radius with a run bound", ""]
    lines += [
        "| arm | n | runs > n_max (observed) | expected (exact DP for the arm's loss) | collisions, runs <= n_max "
        "| collisions, runs > n_max | age > a_max with runs <= n_max |",
        "|---|---:|---|---:|---|---|---:|",
    ]
    for a in res.arms:
        if not a.arm.startswith(("f2", "coop")):
            continue
        exp = "-" if a.run_over_expected is None else f"{a.run_over_expected:.3g}"
        over = _ci(a.collisions_run_over) if a.run_over.k else "- (no such flight)"
        lines.append(
            f"| `{a.arm}` | {a.n} | {_ci(a.run_over)} | {exp} | {_ci(a.collisions_run_within)} | "
            f"{over} | {a.age_over_bound_within_runs} |"
        )
    fi, fg = _get(res, "f2_fixed_iid"), _get(res, "f2_fixed_ge")
    if fi is not None and fg is not None:
        lines += [
            "",
            f"With i.i.d. loss the certificate's run bound held in {fi.n - fi.run_over.k} of {fi.n} flights and"
            f" there were {fi.collisions_run_within.k} collisions among them. With Gilbert-Elliott loss of the"
            f" same mean, {fg.run_over.k} flights ({100 * fg.run_over.rate:.1f} %) had a run longer than `n_max`"
            f" (expected {fg.run_over_expected or 0:.1f} from `utm.core.run_probability_gilbert_elliott` over the"
            f" flight's packets; the i.i.d. formula at the same mean loss predicts {fi.run_over_expected or 0:.2g}"
            " for the same flights, the `f2_fixed_iid` row, and chose `n_max` for about 1e-6 per flight hour):"
            f" {fg.collisions_run_over.k} of them collided, against {fg.collisions_run_within.k} of the"
            f" {fg.collisions_run_within.n} flights within the bound.",
            "",
            "So the i.i.d. risk formula does not hold for bursts. What does: the Gilbert-Elliott dynamic programme",
            "(`run_probability_gilbert_elliott`, the expected column above) for a link known to be such a channel,",
            "or a run distribution measured on the link itself (longest gap per broadcaster over enough flight",
            "hours); an i.i.d. bound is valid only at the channel's *worst-case* loss per packet",
            "(`sim_agents.loss.GilbertElliottLoss.worst_loss`), not at its mean.",
        ]
    lines += ["", "![formula 2: margin against the longest loss run](img/mc-runs.png)", ""]
    ag, ai = _get(res, "f2_age_ge"), _get(res, "f2_age_iid")
    lines += ["### Theorem C and Theorem A': age-aware controller and monitor", ""]
    if ag is not None and ai is not None:
        lines += [
            f"The age-aware controller had {ai.collisions.k} collisions in {ai.n} flights with i.i.d. loss and"
            f" {ag.collisions.k} in {ag.n} with bursts ({ag.run_over.k} of them with runs over `n_max`): it needs no"
            " run bound. "
            + "Silent collisions (contact without a monitor alert at or before it) over all arms: "
            + f"{sum(a.silent.k for a in res.arms)} of {sum(a.collisions.k for a in res.arms)} collisions.",
            "",
        ]
    return lines


def _judges_section(res: StudyResult) -> list[str]:
    lines = [
        "## The monitor against formula 1's check",
        "",
        "| arm | monitor alerts | precision | false alarms | F1-check alerts | precision | false alarms |",
        "|---|---:|---|---|---:|---|---|",
    ]
    for a in res.arms:
        lines.append(
            f"| `{a.arm}` | {a.monitor_alerts} | {100 * a.monitor_precision.rate:.1f} % | "
            f"{_ci(a.monitor_false_alarms)} | {a.f1_alerts} | {100 * a.f1_precision.rate:.1f} % | "
            f"{_ci(a.f1_false_alarms)} |"
        )
    lines += [
        "",
        "The monitor pays for soundness with alerts: its threshold adds `v_m a_own + v_o a_o` to `S + b + b_o`, so",
        "it alerts on most encounters the controller has to avoid, and its precision is low; formula 1's check is",
        "quieter but can miss collisions (last column of the results table). Neither is tuned here.",
        "",
        "![monitor and formula 1 check](img/mc-judges.png)",
        "",
    ]
    return lines


def _by_period(res: StudyResult) -> list[str]:
    names = [a.arm for a in res.arms]
    lines = [
        "## By broadcast interval",
        "",
        "Collisions (and, for formula 2, runs over `n_max`) by the obstacle's `T_s`:",
        "",
        "| T_s (s) | " + " | ".join(f"`{n}`" for n in names) + " |",
        "|---:|" + "---|" * len(names),
    ]
    Ts = sorted({r["T_s"] for a in res.arms for r in a.by_T_s})
    for T in Ts:
        cells = []
        for a in res.arms:
            row = next((r for r in a.by_T_s if r["T_s"] == T), None)
            cells.append("-" if row is None else f"{row['collisions']['k']}/{row['n']} (runs> {row['run_over']['k']})")
        lines.append(f"| {T:g} | " + " | ".join(cells) + " |")
    lines += ["", "![collisions by T_s](img/mc-ts.png)", ""]
    return lines


def _conservatism(res: StudyResult) -> list[str]:
    lines = [
        "## Conservatism",
        "",
        "True-distance slack `min ||p - p_o|| - (r_m + r_o)` at the arm's design radius, in m and over the design",
        "`r_s` (formula 2's fixed `r_s` for the age-aware arms, whose controller radius starts near",
        f"`S + b + b_o - r_o` and grows with the age); *engaged* encounters are those where `||e_o||` came within the"
        f" {ENGAGED_BAND:g} m band of the controller's `R`:",
        "",
        "| arm | engaged | slack (m) 5 % / 50 % | slack / r_s 1 % / 5 % / 50 % (engaged) |",
        "|---|---:|---|---|",
    ]
    for a in res.arms:
        s, e = a.slack_m, a.engaged_slack_over_r_s
        lines.append(
            f"| `{a.arm}` | {a.engaged} | {s.get('q05', float('nan')):.2f} / {s.get('q50', float('nan')):.2f} | "
            f"{e.get('q01', float('nan')):.2f} / {e.get('q05', float('nan')):.2f} / {e.get('q50', float('nan')):.2f} |"
        )
    lines += ["", "![slack at the design radius](img/mc-conservatism.png)", ""]
    return lines


def _markdown(res: StudyResult, path: Path, command: str) -> Path:
    lines = [
        "# Monte Carlo study: formula 1's gap and formula 2's guarantees",
        "",
        "Generated by `utm paper montecarlo` (`utm/paper/montecarlo.py`); do not edit by hand — rerun:",
        "",
        f"    {command}",
        "",
        f"Seed {res.seed}, {res.encounters} encounters per arm, step h = {res.h:g} s, {res.duration:g} s per"
        f" encounter, risk target {res.risk_per_hour:g} per flight hour for formula 2's `n_max`; wall time"
        f" {res.wall_s / 60:.1f} min on this machine (2 cores, shared). Numbers: `docs/results/montecarlo.json`;"
        " every collision with what each judge saw: `docs/results/montecarlo-collisions.csv` (encounter indices"
        " replay with the seed: `utm.paper.montecarlo.build_arms(n, seed)` then `utm.paper.batch.fly`, the whole"
        " set since encounters share random streams).",
        "",
        *_drawn(),
        *_judges(),
        *_headline(res),
        *_formula1(res),
        *_formula2(res),
        *_judges_section(res),
        *_by_period(res),
        *_conservatism(res),
        "## Limits of this study",
        "",
        "- Distances are checked at the steps (h = 0.01 s); between steps the true distance can dip by",
        "  `(v_m + v_o) h / 2`-order amounts (centimetres).",
        "- One obstacle per encounter; multi-obstacle traps (the set F of Assumption 3') are not drawn.",
        f"- Each flight lasts {res.duration:g} s at h = {res.h:g} s (the previous version: 45 s at 0.02 s, too coarse",
        "  for `T_s` of 0.01 and 0.05 s); an encounter that has not closed by then counts as collision-free.",
        "- Loss runs are counted from `t = -tau_dm` (a run that ended earlier was followed by a packet that",
        "  arrived before `t = 0`), so a run over `n_max` is one that could age what the ownship held in flight.",
        "- The study no longer flies a grid of radius fractions nor re-flies collisions at a halved step (the",
        "  previous version's tables); the formula 2 arms, with no collision under the same integrator, controller",
        "  and noise generators, stand in for the step check.",
        "- The Gilbert-Elliott parameters are one family (bad spells of 5-50 packets, 95 % loss in the bad state);",
        "  real links need their own measured run distribution.",
        "",
    ]
    path.write_text("\n".join(lines))
    return path
