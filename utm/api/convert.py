"""Registry rows to response models, at the API's boundary."""

from __future__ import annotations

import datetime as dt

from utm.api.models import CertificateOut, ConditionIII, Formula, HeldAge
from utm.registry import certificates
from utm.registry.models import Certificate

__all__ = ["certificate_out"]


def _held_age(row: Certificate) -> HeldAge | None:
    if row.n_max is None or row.age_bound is None or row.run_probability is None:
        return None
    return HeldAge(
        n_max=row.n_max, age_bound=row.age_bound, risk_per_hour=row.risk_per_hour, run_probability=row.run_probability
    )


def certificate_out(row: Certificate, *, now: dt.datetime | None = None) -> CertificateOut:
    """The response model of a stored certificate, with its effective status at ``now``."""
    return CertificateOut(
        id=row.id,
        ownship_id=row.ownship_id,
        obstacle_id=row.obstacle_id,
        phase=row.phase,
        status=certificates.effective_status(row, now=now),
        r_v=row.r_v,
        r_e=row.r_e,
        r_s=row.r_s,
        r_s_plus_r_o=row.r_s_plus_r_o,
        v_o=row.v_o,
        condition_iii=ConditionIII(holds=row.condition_iii, speed_margin=row.speed_margin),
        cooperative=row.cooperative,
        formula=Formula.stored(row.formula_name, row.formula_version, row.tau_dm_meaning),
        held_age=_held_age(row),
        inputs=row.inputs,
        inputs_hash=row.inputs_hash,
        issued_at=row.issued_at,
        expires_at=row.expires_at,
        issued_by=row.issued_by,
        superseded_at=row.superseded_at,
        superseded_reason=row.superseded_reason,
        revoked_at=row.revoked_at,
        revoked_reason=row.revoked_reason,
        revoked_by=row.revoked_by,
        jws=row.jws,
    )
