"""Signed certificates in the registry: the JWS of a new row, the revocation list, when a key may retire.

:func:`sign_record` turns the record of a directed pair (what
:mod:`utm.registry.certification` is about to store) into its certificate
JWS; the claims are :func:`utm.signing.certificate_claims` of exactly the
row's values.  Repositories never commit.
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import func, literal_column, select
from sqlalchemy.orm import Session

from utm.registry._common import now_utc
from utm.registry.models import Certificate, CertificateBatch
from utm.registry.pair_records import PairRadius, canonical_json
from utm.signing.claims import certificate_claims, encode_claims
from utm.signing.jws import Signer

__all__ = ["last_expiry_signed_by", "revoked_unexpired", "sign_record", "sign_unsigned"]


def sign_record(
    signer: Signer,
    rec: PairRadius,
    *,
    cert_id: str,
    phase: str,
    issued_by: str,
    issued_at: dt.datetime,
    expires_at: dt.datetime,
) -> tuple[str, str]:
    """``(jws, kid)`` of the certificate ``cert_id`` stored from ``rec``."""
    claims = certificate_claims(
        issuer=signer.issuer,
        cert_id=cert_id,
        ownship_id=rec.ownship_id,
        obstacle_id=rec.obstacle_id,
        phase=phase,
        formula_name=rec.formula_name,
        formula_version=rec.formula_version,
        tau_dm_meaning=rec.tau_dm_meaning,
        inputs=rec.inputs,
        inputs_hash=rec.inputs_hash,
        r_v=rec.r_v,
        r_e=rec.r_e,
        r_s=rec.r_s,
        r_s_plus_r_o=rec.r_s_plus_r_o,
        v_o=rec.v_o,
        condition_iii=rec.condition_iii,
        speed_margin=rec.speed_margin,
        cooperative=rec.cooperative,
        n_max=rec.n_max,
        age_bound=rec.age_bound,
        risk_per_hour=rec.risk_per_hour,
        run_probability=rec.run_probability,
        issued_at=issued_at,
        expires_at=expires_at,
        issued_by=issued_by,
    )
    return signer.sign_payload(encode_claims(claims, inputs_json=rec.inputs_json)), signer.kid


def sign_unsigned(session: Session, *, signer: Signer, now: dt.datetime | None = None, batch: int = 1000) -> int:
    """Sign every valid, unexpired certificate that has no JWS (issued before signing); returns how many.

    The claims are the stored row's, exactly as at issue (``iat`` is its ``issued_at``); the JWS is then
    stored like any other.  Superseded, revoked and expired rows stay unsigned: nobody needs to verify them.
    """
    t = now_utc(now)
    stmt = (
        select(Certificate)
        .where(
            Certificate.jws.is_(None),
            Certificate.batch_id.is_(None),  # a batch's certificates are signed by their batch (format 2)
            Certificate.status == "valid",
            Certificate.expires_at > t,
        )
        .order_by(Certificate.id)
        .limit(batch)
    )
    done = 0
    while True:
        rows = list(session.scalars(stmt))
        if not rows:
            return done
        for row in rows:
            claims = certificate_claims(
                issuer=signer.issuer,
                cert_id=row.id,
                ownship_id=row.ownship_id,
                obstacle_id=row.obstacle_id,
                phase=row.phase,
                formula_name=row.formula_name,
                formula_version=row.formula_version,
                tau_dm_meaning=row.tau_dm_meaning,
                inputs=row.inputs,
                inputs_hash=row.inputs_hash,
                r_v=row.r_v,
                r_e=row.r_e,
                r_s=row.r_s,
                r_s_plus_r_o=row.r_s_plus_r_o,
                v_o=row.v_o,
                condition_iii=row.condition_iii,
                speed_margin=row.speed_margin,
                cooperative=row.cooperative,
                n_max=row.n_max,
                age_bound=row.age_bound,
                risk_per_hour=row.risk_per_hour,
                run_probability=row.run_probability,
                issued_at=row.issued_at,
                expires_at=row.expires_at,
                issued_by=row.issued_by,
            )
            row.jws = signer.sign_payload(encode_claims(claims, inputs_json=canonical_json(row.inputs)))
            row.signing_kid = signer.kid
        session.flush()
        done += len(rows)


def revoked_unexpired(
    session: Session, *, now: dt.datetime | None = None
) -> list[tuple[str, dt.datetime, dt.datetime]]:
    """``(id, revoked_at, expires_at)`` of every revoked certificate not yet expired at ``now``, oldest first.

    An expired certificate fails verification anyway, so the list, like an
    X.509 CRL, drops it and stays as short as the revocations still in force.
    """
    t = now_utc(now)
    stmt = (
        select(Certificate.id, Certificate.revoked_at, Certificate.expires_at)
        # a literal, not a bound parameter: only then may SQLite use the partial index on revoked rows
        .where(Certificate.status == literal_column("'revoked'"), Certificate.expires_at > t)
        .order_by(Certificate.revoked_at, Certificate.id)
    )
    return [(cid, revoked_at, expires_at) for cid, revoked_at, expires_at in session.execute(stmt) if revoked_at]


def last_expiry_signed_by(session: Session, *, kid: str) -> dt.datetime | None:
    """The latest ``expires_at`` of a certificate signed by ``kid`` (``None`` if it signed none)."""
    found = [
        session.scalar(select(func.max(Certificate.expires_at)).where(Certificate.signing_kid == kid)),
        # a batch's rows (format 2) are signed by their batch, which names the kid
        session.scalar(select(func.max(CertificateBatch.expires_at)).where(CertificateBatch.signing_kid == kid)),
    ]
    times = [_aware(v) for v in found if v is not None]
    return max(times) if times else None


def _aware(value: dt.datetime | str) -> dt.datetime:
    # func.max loses the column type on SQLite (naive text back); read it as the UTC it was stored in
    if isinstance(value, str):
        value = dt.datetime.fromisoformat(value)
    return value if value.tzinfo is not None else value.replace(tzinfo=dt.UTC)
