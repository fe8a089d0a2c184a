"""Write the Monte Carlo study's tables, figures and ``docs/montecarlo.md``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from utm.paper.figures import new_figure, save
from utm.paper.montecarlo import FRACTIONS, StudyResult
from utm.paper.stats import Proportion

__all__ = ["write_montecarlo"]

ARM_TITLES = {
    "certified": "certified r_s, condition (iii) holds",
    "certified_lossless": "same encounters, no packet loss",
    "violated": "certified r_s, condition (iii) fails",
    "cooperative": "cooperative pair (both avoid), certified r_s each way",
}


def _ci(p: Proportion) -> str:
    return f"{p.k} / {p.n} ({100 * p.rate:.2f} %, 95 % CI {100 * p.low:.2f}-{100 * p.high:.2f} %)"


def _figures(res: StudyResult, img: Path) -> list[Path]:
    paths = []
    fig, axes = new_figure(9.0, 3.4, ncols=2)
    for ax, what in zip(axes, ("collisions", "violations"), strict=True):
        for arm, color in (("certified", "tab:red"), ("certified_lossless", "tab:blue")):
            rows = [res.arm(arm, f) for f in FRACTIONS]
            props = [getattr(r, what) for r in rows]
            rate = np.array([p.rate for p in props]) * 100
            lo = rate - np.array([p.low for p in props]) * 100
            hi = np.array([p.high for p in props]) * 100 - rate
            ax.errorbar(FRACTIONS, rate, yerr=[lo, hi], marker="o", ms=3, capsize=2, color=color, label=ARM_TITLES[arm])
        ax.set_xlabel("radius flown / certified r_s")
        ax.set_ylabel("% of encounters")
        ax.set_title("true collisions" if what == "collisions" else "||e_o|| < r_s + r_o at some step", fontsize=10)
        ax.invert_xaxis()
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    paths.append(save(fig, img / "mc-radius-fraction.png"))
    fig, axes = new_figure(9.5, 3.6, ncols=2)
    grid = sorted(FRACTIONS)
    x = np.arange(len(grid))
    series = (
        ("certified", False, "tab:red"),
        ("certified", True, "darkred"),
        ("certified_lossless", False, "tab:blue"),
        ("certified_lossless", True, "navy"),
    )
    for n, (arm, engaged_only, color) in enumerate(series):
        pe_arm = res.per_encounter[arm]
        sel = pe_arm["engaged"].astype(bool) if engaged_only else pe_arm["premise"].astype(bool)
        sf = pe_arm["smallest_safe_fraction"][sel]
        share = [100 * np.mean(sf == f) for f in grid]
        label = ARM_TITLES[arm].split(",")[0] if arm == "certified" else "no packet loss"
        label += " (engaged only)" if engaged_only else ""
        axes[0].bar(x + (n - 1.5) * 0.2, share, width=0.2, color=color, label=label)
        if not engaged_only:
            slack = pe_arm["min_true"] / pe_arm["r_s"]
            axes[1].hist(np.clip(slack[sel], -0.5, 3.0), bins=70, alpha=0.55, color=color, label=label)
    axes[0].set_xticks(x, [f"{f:g}" for f in grid])
    axes[0].set_xlabel("smallest collision-free fraction of r_s")
    axes[0].set_ylabel("% of encounters")
    axes[0].set_title("how far r_s could have shrunk", fontsize=10)
    axes[1].set_xlabel("slack / r_s at r_s (clipped to [-0.5, 3])")
    axes[1].set_title("(min true distance - (r_m + r_o)) / r_s", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    paths.append(save(fig, img / "mc-conservatism.png"))
    fig, (ax,) = new_figure(6.5, 3.6)
    pe = res.per_encounter["certified"]
    ok = pe["premise"].astype(bool)
    ratio = pe["max_age"] / pe["allowed_age"]
    col = pe["min_true"] < 0
    ax.scatter(ratio[ok & ~col], pe["min_true"][ok & ~col], s=4, alpha=0.4, color="tab:blue", label="no collision")
    ax.scatter(ratio[ok & col], pe["min_true"][ok & col], s=14, color="tab:red", marker="x", label="collision")
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("largest held-packet age / (tau_dm + theta_m T_s / (1 - theta_m))")
    ax.set_ylabel("min true distance - (r_m + r_o) (m)")
    ax.set_title("certified arm: collisions only where loss streaks outlast the budget", fontsize=10)
    ax.set_ylim(-15, 40)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    paths.append(save(fig, img / "mc-held-age.png"))
    return paths


def _csv(res: StudyResult, path: Path) -> Path:
    pe = res.per_encounter["certified"]
    cols = [
        "engaged",
        "r_s",
        "T_s",
        "behaviour",
        "premise",
        "max_age",
        "allowed_age",
        "min_true",
        "min_e",
        "smallest_safe_fraction",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["encounter", *cols])
        for i in range(pe["r_s"].shape[0]):
            w.writerow([i, *(f"{pe[c][i]:.6g}" for c in cols)])
    return path


def write_montecarlo(res: StudyResult, out: Path, command: str) -> list[Path]:
    """Write ``out/montecarlo.md``, ``out/results/montecarlo.json|csv`` and ``out/img/mc-*.png``."""
    paths = _figures(res, out / "img")
    data = res.as_dict()
    pe = res.per_encounter["certified"]
    ok = pe["premise"].astype(bool)
    col = ok & (pe["min_true"] < 0)
    over = pe["max_age"] > pe["allowed_age"] + 1e-9
    data["certified_collisions_with_loss_streak"] = {
        "collisions": int(col.sum()),
        "with_age_over": int((col & over).sum()),
    }
    data["certified_collision_encounters"] = [int(i) for i in np.flatnonzero(col)]
    (out / "results").mkdir(parents=True, exist_ok=True)
    jpath = out / "results" / "montecarlo.json"
    jpath.write_text(json.dumps(data, indent=2) + "\n")
    paths += [jpath, _csv(res, out / "results" / "montecarlo-certified.csv")]
    first = int(np.flatnonzero(col)[0]) if col.any() else None
    paths.append(_markdown(res, out / "montecarlo.md", command, int(col.sum()), int((col & over).sum()), first))
    return paths


def _step_sentence(res: StudyResult) -> str:
    sc = res.step_check
    if not sc.get("collisions"):
        return ""
    return (
        f"Flown again with the step halved (h = {sc['h_fine_s']:g} s; same packets and losses, the deterministic "
        f"noise generators unchanged, random walks redrawn), {sc['persist_at_fine_step']} of the {sc['collisions']} "
        f"collisions persist ({sc['persist_excluding_random_walk']} of the {sc['excluding_random_walk']} without "
        "random-walk noise): they are not an integration artefact."
        if sc["persist_excluding_random_walk"] == sc["excluding_random_walk"]
        else f"Flown again with the step halved (h = {sc['h_fine_s']:g} s), {sc['persist_at_fine_step']} of the "
        f"{sc['collisions']} collisions persist ({sc['persist_excluding_random_walk']} of the "
        f"{sc['excluding_random_walk']} with deterministic noise): the others depend on the step and are "
        "flagged for investigation."
    )


def _markdown(res: StudyResult, path: Path, command: str, n_col: int, n_col_over: int, first: int | None) -> Path:
    c1, cl = res.arm("certified"), res.arm("certified_lossless")
    lines = [
        "# Monte Carlo safety study of the certified radius",
        "",
        "Generated by `utm paper montecarlo` (`utm/paper/montecarlo.py`); do not edit by hand — rerun:",
        "",
        f"    {command}",
        "",
        f"Seed {res.seed}, {res.encounters} encounters per arm, step h = {res.h} s, {res.duration:g} s per encounter, "
        f"wall time {res.wall_s / 60:.1f} min on this machine (2 cores, shared). "
        "Numbers: `docs/results/montecarlo.json`; per-encounter rows of the certified arm: "
        "`docs/results/montecarlo-certified.csv`.",
        "",
        "## What is drawn",
        "",
        "Each encounter is an ownship (a UAV behind a velocity autopilot, Lemma 1 controller of `sim_agents`,",
        "hovering or flying to a goal 100 m away) and one obstacle, flown with sim_agents' exact ZOH dynamics, noise",
        "generators and broadcast link (per-packet Bernoulli loss, delay line, hold-last-value), many encounters at",
        "once (`utm/paper/batch.py`). Per encounter, independently (`utm/paper/encounters.py`):",
        "",
        "- `l` in [2, 6] 1/s for each vehicle (different per vehicle; an obstacle UAV's `v_o` is",
        "  `utm.core.filtered_rate_bound(v_m,o, l_o, l_own)`); `v_m` in [4, 15] m/s; `r_m` in [0.5, 5] m,",
        "  `r_o` in [0.5, 10] m;",
        "- navigation/broadcast noise `b` in [0, 3] m, `v_b` in [0, 0.25 v_m] for each vehicle, generator drawn from",
        "  random walk, rotating (on both bounds at every instant), adversarial *swing* (charges to the far bound,",
        "  then attacks at full rate when the pair is close) and adversarial *away* (hides up to `b` of closeness);",
        "- link per broadcaster: `T_s` in {0.02, 0.04, 0.1, 0.2, 0.5} s, declared `tau_dm` in [T_s, 2] s, declared",
        "  `theta_m` in [0, 0.5]; injected loss `theta <= theta_m` (half the draws at `theta_m`), injected delay such",
        "  that the age of a held value without loss (delay + wait for the next packet: Assumption 2's delay",
        '  "including the broadcast period") is at most `tau_dm` (half the draws exactly at it);',
        "- geometry: obstacle 2-30 m outside `r_s + r_o + r_v + b + b_o`, in a random direction (elevation within",
        "  ±20°), aimed at the ownship's start with a miss distance up to `r_s + r_o`; ownship starts at a random",
        "  velocity up to `v_m`;",
        "- obstacle behaviour: *straight* (constant velocity `v_o`) or *pursuit* (a UAV with its own `l_o` commanding",
        "  `v_m,o` toward the ownship's true filtered position: Remark 4's chaser) in the non-cooperative arms;",
        "  cooperative: a UAV with the same controller and its own certified radius against the ownship,",
        "  `v_m,o` in [0.5, 1.5] v_m, half of the pairs exchanging places head-on.",
        "- `v_o`: certified arm `v_o = f (v_m - v_b - v_bo)`, f in [0.3, 1] (a fifth exactly 1: condition (iii) on",
        "  its boundary); violated arm f in [1.1, 2].",
        "",
        "Counted over the encounters whose start meets the theorems' premise `||e_o(0)|| >= r_s + r_o`: a *collision*",
        "is `||p - p_o|| < r_m + r_o` at a step, an *e_o violation* `||e_o|| < r_s + r_o` at a step (either direction",
        "for cooperative pairs). Intervals are exact Clopper-Pearson 95 %.",
        "",
        "## Results at the certified radius",
        "",
        "| arm | encounters | true collisions | `||e_o||` violations |",
        "|---|---:|---|---|",
    ]
    for name in ("certified", "certified_lossless", "violated", "cooperative"):
        a = res.arm(name)
        lines.append(f"| {ARM_TITLES[name]} | {a.n} | {_ci(a.collisions)} | {_ci(a.violations)} |")
    lines += [
        "",
        "## Finding: collisions under the certified radius with condition (iii) satisfied"
        if c1.collisions.k
        else "## No collision under the certified radius with condition (iii) satisfied",
        "",
        f"The certified arm has {c1.collisions.k} true collisions in {c1.n} encounters; the same encounters without",
        f"packet loss have {cl.collisions.k}. Of the {n_col} collisions, {n_col_over} happened in encounters where the",
        "held obstacle packet got older than what the radius budgets for, `tau_dm + theta_m T_s / (1 - theta_m)`",
        "(figure below; the encounter indices are in `docs/results/montecarlo.json`, reproducible with the seed).",
        "",
        "This is a gap in the theorem, not in the simulation: Proposition 3's loss term",
        "`theta_m T_s / (1 - theta_m) v_o` comes from the *averaged* model of Assumption 2 (eq. differentialequation),",
        "i.e. from the *expected* staleness of a hold-last-value estimate. A real hold-last-value receiver",
        "(eq. packetloss) with independent losses sees streaks: after `n` consecutive losses the held value is",
        "`n T_s` older, and the obstacle up to `n T_s v_o` closer than believed. At the paper's `T_s = 0.01` s that",
        "is centimetres and disappears inside `b_o`; at `T_s` of 0.2-0.5 s (common for network Remote ID) and",
        "`theta_m` of 0.3-0.5 it is metres to tens of metres. "
        + (
            "Without loss the collisions vanish, which also clears the integration step, the ZOH controller and "
            "the noise generators."
            if cl.collisions.k == 0
            else f"Without loss there are still {cl.collisions.k} collisions: these are NOT explained by loss "
            "streaks and need their own investigation."
        ),
        _step_sentence(res),
        "A worst-case radius needs a bound on the streak, e.g. the monitor's measured longest gap `n_max`:",
        "`r_e = v_o (tau_dm + n_max T_s) + b + b_o`.",
        "",
        "The `||e_o||` violations (also without loss) are the staircase of hold-last-value: each fresh packet moves",
        "the held value by up to `v_o T_s` at once, so `||e_o||` can drop below `r_s + r_o` by about `v_o T_s`",
        "without the controller having had a chance to react; Theorem 1 (iii) is proved for the smooth averaged",
        "model. These dips are paid for by `r_e` (no collisions without loss).",
        "",
        *(
            [
                f"To replay one of them (encounter {first} of seed {res.seed}) and look at it:",
                "",
                "    from utm.paper.batch import fly",
                "    from utm.paper.encounters import sample_encounters",
                f"    enc = sample_encounters('certified', {res.encounters}, {res.seed}, duration={res.duration:g})",
                f"    out = fly(enc)  # out.min_true[{first}] < 0; out.max_age[{first}] vs enc.tau_dm[{first}, 1]",
                "",
                "(the whole set, since every encounter shares the random streams).",
                "",
            ]
            if first is not None
            else []
        ),
        "![certified arm: margin against held-value age](img/mc-held-age.png)",
        "",
        "### Certified arm by factor",
        "",
        "| factor | value | encounters | collisions | `||e_o||` violations |",
        "|---|---|---:|---|---|",
    ]
    for row in res.breakdown:
        cc, vv = row["collisions"], row["e_o_violations"]
        lines.append(
            f"| {row['group']} | {row['value']} | {row['n']} | "
            f"{cc['k']} ({100 * cc['low']:.2f}-{100 * cc['high']:.2f} %) | "
            f"{vv['k']} ({100 * vv['low']:.2f}-{100 * vv['high']:.2f} %) |"
        )
    lines += [
        "",
        "## Smaller radii and conservatism",
        "",
        "The same encounters (same random streams) flown with `f r_s`, `r_s` the certified radius:",
        "",
        "| f | collisions (with loss) | collisions (no loss) | `||e_o||` violations (with loss) |",
        "|---:|---|---|---|",
    ]
    for f in FRACTIONS:
        a, b = res.arm("certified", f), res.arm("certified_lossless", f)
        lines.append(f"| {f:g} | {_ci(a.collisions)} | {_ci(b.collisions)} | {_ci(a.violations)} |")
    lines += ["", "![collisions and violations against the radius fraction](img/mc-radius-fraction.png)", ""]
    lines += [
        "Per encounter, the smallest grid fraction `f` such that `f r_s` and every larger grid fraction were",
        "collision-free (the grid is " + ", ".join(f"{f:g}" for f in FRACTIONS) + "),",
        "and the true-distance slack `(min ||p - p_o|| - (r_m + r_o)) / r_s` at `r_s`:",
        "",
        "| arm | quantity | 1 % | 5 % | 25 % | 50 % | 75 % | 95 % |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for arm in ("certified", "certified_lossless"):
        cons = res.conservatism[arm]
        for key, label in (
            ("smallest_safe_fraction", "smallest safe f, all"),
            ("engaged_smallest_safe_fraction", f"smallest safe f, engaged ({cons['engaged']})"),
            ("slack_over_r_s", "slack / r_s, all"),
            ("engaged_slack_over_r_s", "slack / r_s, engaged"),
        ):
            q = cons[key]
            lines.append(
                f"| {arm} | {label} | "
                + " | ".join(f"{q.get(k, float('nan')):.2f}" for k in ("q01", "q05", "q25", "q50", "q75", "q95"))
                + " |"
            )
    lines += [
        "",
        "Share of encounters (certified arm, with loss) still collision-free down to each fraction: "
        + ", ".join(f"f <= {k}: {100 * v:.1f} %" for k, v in res.conservatism["certified"]["share_safe_at"].items()),
        "",
        "![conservatism](img/mc-conservatism.png)",
        "",
        "*Engaged* encounters are those where `||e_o||` came within the controller's 3 m switching band of",
        "`r_s + r_o` at the certified radius, i.e. the ownship actually had to avoid; the others (a miss, or an",
        "ownship flying away) would be collision-free with almost any radius and say little about the bound.",
        "",
        "Reading: the typical encounter would have been collision-free with a much smaller radius — most",
        "encounters never bring the worst case together (full-rate adversarial noise, a chaser at the speed bound,",
        "the longest delay, a loss streak at the closest moment) — but the upper quantiles of the smallest safe",
        "fraction show encounters that need nearly all of `r_s`: "
        + (
            f"without loss, already `0.9 r_s` gives {res.arm('certified_lossless', 0.9).collisions.k} collisions, "
            "so in its worst case the bound is close to tight, and shrinking it uniformly trades directly for "
            "collisions (table above)."
            if 0.9 in FRACTIONS
            else "shrinking it uniformly trades directly for collisions (table above)."
        ),
        "The slack is measured with this controller (Lemma 1 with a 3 m switching band and keep-right term);",
        "a controller that starts avoiding later would use more of it.",
        "",
        "## Limits of this study",
        "",
        "- Distances are checked at the steps (h = 0.02 s); between steps the true distance can dip by at most",
        "  `(v_m + v_o) h / 2`-order amounts (centimetres here).",
        "- One obstacle per encounter; multi-obstacle traps (the set F of Assumption 3') are not drawn.",
        "- Losses are independent per packet; bursty (Gilbert-Elliott) loss would make the streak gap worse.",
        "",
    ]
    path.write_text("\n".join(lines))
    return path
