"""Why ``make run`` ended each case as it did, in numbers from the run itself (no prose fixed in advance).

For each case: the first violation alert, split into what Theorem A' asks of
``||e_o||`` before ages (``S + b + b_o``) and what the ages of the two held
tracks add (``docs/formula2.md``); then the ground truth and the on-board
estimate from the audit of the recording, against the certificate's
``r_m + r_o`` and ``r_s + r_o`` (Theorem B's premise), and what the recording
itself proves once every packet is in (:mod:`utm.audit.proof`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from utm.audit.findings import AuditReport, PairPeriod
    from utm.endtoend import CaseOutcome, CertifiedPair

__all__ = ["explain_case"]


def _period(report: AuditReport | None, c: CertifiedPair) -> PairPeriod | None:
    if report is None:
        return None
    for pair in report.pairs:
        for period in pair.periods:
            if period.certificate_id == c.certificate_id:
                return period
    return None


def explain_case(outcome: CaseOutcome, report: AuditReport | None) -> list[str]:
    """Lines that explain ``outcome``: the monitor's first violation and what really happened."""
    lines: list[str] = []
    by_pair = {c.pair: c for c in outcome.certified}
    alert = outcome.first_violation
    if alert is not None and alert.obstacle_id is not None:
        c = by_pair.get(f"{alert.ownship_id} <- {alert.obstacle_id}")
        if c is not None and alert.radius is not None and alert.e_o_norm is not None:
            a_own = alert.ownship_data_age_s or 0.0
            a_o = alert.obstacle_data_age_s or 0.0
            lines.append(
                f"    first violation: ||e_o|| {alert.e_o_norm:.2f} m < R {alert.radius:.2f} m = S + b + b_o "
                f"{c.core_m:.2f} m + {alert.radius - c.core_m:.2f} m for the age of the held tracks (ownship "
                f"{a_own:.2f} s at v_m {c.v_m:g} m/s, obstacle {a_o:.2f} s at v_o {c.v_o:g} m/s, each plus the "
                "evaluation period): with data that old the monitor could no longer prove the vehicles apart "
                "(Theorem A'). That is what a violation says, not that they touched:"
            )
    for c in outcome.certified:
        period = _period(report, c)
        if period is None:
            continue
        if period.min_true_distance is not None and period.true_margin is not None:
            touched = "a COLLISION" if period.true_margin < 0 else "no collision"  # the truth keys of the recording
            lines.append(
                f"    ground truth {c.pair}: closest {period.min_true_distance:.2f} m against r_m + r_o "
                f"{c.r_m_plus_r_o:.2f} m ({period.true_margin:+.2f} m): {touched}."
            )
        if period.proof_margin is not None:
            proved = period.proof_margin >= 0
            lines.append(
                f"    the recording {c.pair}: {'proves' if proved else 'cannot prove'} the pair apart throughout, "
                f"judging each instant by the broadcasts sent closest to it (Theorem A afterwards, ages of about "
                f"T_s instead of the delay): margin {period.proof_margin:+.2f} m."
            )
        if period.margin is not None and period.min_e_o is not None:
            held = period.margin >= 0
            why = (
                "Theorem B's premise held"
                if held
                else "Theorem B's premise failed"
                + ("" if c.condition_iii else ", as it may: condition (iii) v_m >= v_o + v_b + v_bo fails here")
            )
            lines.append(
                f"    on-board ||e_o|| {c.pair}: at least {period.min_e_o:.2f} m against the certified r_s + r_o "
                f"{c.r_s_plus_r_o:.2f} m ({period.margin:+.2f} m): {why}."
            )
    return lines
