"""Issuing certificates from registry data, and recomputing radii from it.

The radius of a directed pair is a pure function of registry data: the
current vehicle rows and the obstacle's current declared link, fed through
:func:`utm.core.certify_pairs`.  Stored certificates, fleet certification
and the monitor's recomputation all go through that one function, so the
same inputs give the same floats bit for bit.

Missing data is refused, never guessed: a vehicle without a needed
parameter, or an obstacle without a declared link, is a
:class:`~utm.errors.DomainError` naming what is missing.  A UAV obstacle's
rate bound ``v_o`` comes from :func:`utm.core.filtered_rate_bound` (its own
``l`` and ``v_m`` against the ownship's ``l``); a non-cooperative obstacle's
``v_o`` is its declared one.  Repositories never commit.
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy import text
from sqlalchemy.orm import Session

from utm.core import certify_fleet as core_certify_fleet
from utm.core.radius import pair_inputs
from utm.errors import DomainError
from utm.registry import changes
from utm.registry._bulk import Progress, certificate_row, insert_certificates
from utm.registry._common import now_utc
from utm.registry.batches import write_batch
from utm.registry.certificates import supersede_exact_pairs, supersede_pairs
from utm.registry.models import PHASES, Certificate
from utm.registry.pair_records import RADIUS_INPUT_FIELDS, PairRadius, canonical_json, inputs_hash, pair_records
from utm.registry.radius_policy import DEFAULT_CHOICE, FormulaChoice, PolicyRadii, policy_radii
from utm.registry.recheck import radius_inputs_from_snapshot, verify_certificate
from utm.registry.signatures import sign_record
from utm.registry.snapshot import FleetSnapshot, fleet_from_registry, load_fleet
from utm.signing.jws import Signer

__all__ = [
    "RADIUS_INPUT_FIELDS",
    "FleetCertification",
    "FleetSnapshot",
    "FormulaChoice",
    "PairRadius",
    "canonical_json",
    "certify_fleet",
    "certify_fleet_bulk",
    "certify_many",
    "certify_pair",
    "fleet_from_registry",
    "inputs_hash",
    "load_fleet",
    "lock_ownships",
    "radius_inputs_from_snapshot",
    "recompute",
    "verify_certificate",
]


def recompute(
    session: Session, *, pairs: Sequence[tuple[str, str]], formula: FormulaChoice = DEFAULT_CHOICE
) -> list[PairRadius]:
    """Radii of directed pairs ``(ownship_id, obstacle_id)`` from current registry data, in one core call.

    ``formula`` is formula 2 with the default risk unless the caller chooses
    otherwise.  The monitor uses this (or :func:`load_fleet` then
    :func:`utm.core.certify_pairs` on index arrays) instead of stored rows.
    """
    if not pairs:
        return []
    ids = list(dict.fromkeys(v for pair in pairs for v in pair))
    snap = load_fleet(session, ids, ownships={p[0] for p in pairs}, obstacles={p[1] for p in pairs})
    own = np.asarray([snap.index[p[0]] for p in pairs], dtype=np.intp)
    obs = np.asarray([snap.index[p[1]] for p in pairs], dtype=np.intp)
    _check_ownships(snap, own)
    records, _ = pair_records(snap, own, obs, formula)
    return list(records)


_OWNSHIP_LOCKS = text(
    "SELECT count(pg_advisory_xact_lock(k)) FROM"
    " (SELECT DISTINCT hashtextextended(v, 7715) AS k FROM unnest(CAST(:ids AS text[])) AS v ORDER BY k) AS s"
)


def lock_ownships(session: Session, ownship_ids: Sequence[str]) -> None:
    """On PostgreSQL, hold a lock per ownship until the transaction ends, taken in one fixed order.

    Issuing supersedes the pair's valid certificate, but under READ COMMITTED a transaction does not see
    another's uncommitted certificates: two certifications of one pair running at once (two job workers,
    two API processes) would both leave theirs valid.  With the lock the later waits for the earlier's
    commit, and its supersede then sees the earlier's rows.  SQLite has one writer at a time already.
    """
    if ownship_ids and session.get_bind().dialect.name == "postgresql":
        session.execute(_OWNSHIP_LOCKS, {"ids": sorted(set(ownship_ids))})


def _check_ownships(snap: FleetSnapshot, own: npt.NDArray[np.intp]) -> None:
    for i in np.unique(own).tolist():
        if snap.kinds[i] != "uav":
            raise DomainError("ownship_id", f"vehicle {snap.ids[i]!r} is a non-cooperative obstacle, not a uav")


def _check_issue(issued_by: str, validity: dt.timedelta, phase: str) -> None:
    if not isinstance(issued_by, str) or not issued_by:
        raise DomainError("issued_by", "must name the issuing key")
    if not isinstance(validity, dt.timedelta) or validity <= dt.timedelta(0):
        raise DomainError("validity", f"must be a positive duration, got {validity!r}")
    if phase not in PHASES:
        raise DomainError("phase", f"must be one of {', '.join(PHASES)}, got {phase!r}")


def _row(
    rec: PairRadius,
    *,
    phase: str,
    issued_by: str,
    issued_at: dt.datetime,
    expires_at: dt.datetime,
    signer: Signer | None,
) -> dict[str, Any]:
    cert_id = str(uuid.uuid4())
    jws, kid = (
        (None, None)
        if signer is None
        else sign_record(
            signer, rec, cert_id=cert_id, phase=phase, issued_by=issued_by, issued_at=issued_at, expires_at=expires_at
        )
    )
    return {
        "id": cert_id,
        "ownship_id": rec.ownship_id,
        "obstacle_id": rec.obstacle_id,
        "phase": phase,
        "inputs": rec.inputs,
        "inputs_hash": rec.inputs_hash,
        "r_v": rec.r_v,
        "r_e": rec.r_e,
        "r_s": rec.r_s,
        "r_s_plus_r_o": rec.r_s_plus_r_o,
        "v_o": rec.v_o,
        "condition_iii": rec.condition_iii,
        "speed_margin": rec.speed_margin,
        "cooperative": rec.cooperative,
        "formula_name": rec.formula_name,
        "formula_version": rec.formula_version,
        "tau_dm_meaning": rec.tau_dm_meaning,
        "n_max": rec.n_max,
        "age_bound": rec.age_bound,
        "risk_per_hour": rec.risk_per_hour,
        "run_probability": rec.run_probability,
        "issued_at": issued_at,
        "expires_at": expires_at,
        "issued_by": issued_by,
        "status": "valid",
        "jws": jws,
        "signing_kid": kid,
    }


def certify_pair(
    session: Session,
    *,
    ownship_id: str,
    obstacle_id: str,
    issued_by: str,
    validity: dt.timedelta,
    now: dt.datetime | None = None,
    phase: str = "design",
    formula: FormulaChoice = DEFAULT_CHOICE,
    signer: Signer | None = None,
) -> Certificate:
    """Issue the certificate of ``ownship_id <- obstacle_id``, valid from ``now`` for ``validity``.

    The pair's previous valid certificate is superseded at ``now``
    (reason ``reissued``), so one certificate per directed pair is in force.
    With a ``signer`` the row carries its JWS (:mod:`utm.registry.signatures`);
    so do the rows of :func:`certify_many`, :func:`certify_fleet` and :func:`certify_fleet_bulk`.
    """
    (cert,) = certify_many(
        session,
        pairs=[(ownship_id, obstacle_id)],
        issued_by=issued_by,
        validity=validity,
        now=now,
        phase=phase,
        formula=formula,
        signer=signer,
    )
    return cert


def certify_many(
    session: Session,
    *,
    pairs: Sequence[tuple[str, str]],
    issued_by: str,
    validity: dt.timedelta,
    now: dt.datetime | None = None,
    phase: str = "design",
    formula: FormulaChoice = DEFAULT_CHOICE,
    signer: Signer | None = None,
) -> list[Certificate]:
    """Issue certificates for several directed pairs in one go (e.g. both directions of a pair).

    One registry read, one core call, one supersede statement and one
    insert for all of them, in ``pairs`` order; a batching writer can also
    use it to group many requests into one transaction.
    """
    _check_issue(issued_by, validity, phase)
    pair_list = [(str(own), str(obs)) for own, obs in pairs]
    if not pair_list:
        return []
    if len(set(pair_list)) != len(pair_list):
        raise DomainError("pairs", "a directed pair appears more than once")
    for own, obs in pair_list:
        if own == obs:
            raise DomainError("obstacle_id", f"vehicle {own!r} is not its own obstacle")
    t = now_utc(now)
    records = recompute(session, pairs=pair_list, formula=formula)
    lock_ownships(session, [own for own, _ in pair_list])
    supersede_exact_pairs(session, pairs=pair_list, now=t, reason="reissued")
    certs = [
        Certificate(**_row(r, phase=phase, issued_by=issued_by, issued_at=t, expires_at=t + validity, signer=signer))
        for r in records
    ]
    session.add_all(certs)
    session.flush()
    return certs


def _fleet_records(
    session: Session, vehicle_ids: Sequence[str], formula: FormulaChoice
) -> tuple[FleetSnapshot, Iterator[PairRadius], int]:
    snap = load_fleet(session, vehicle_ids)
    pairs = core_certify_fleet(snap.fleet)  # the pair order (and formula 1's radii, unused here)
    records, n = pair_records(snap, pairs.ownship, pairs.obstacle, formula)
    return snap, records, n


def _fleet_radii(
    session: Session, vehicle_ids: Sequence[str], formula: FormulaChoice
) -> tuple[FleetSnapshot, npt.NDArray[np.intp], npt.NDArray[np.intp], PolicyRadii, npt.NDArray[np.float64]]:
    """The fleet, its pairs (ownship-major) and their radii as arrays: one core call, no per-pair objects."""
    snap = load_fleet(session, vehicle_ids)
    pairs = core_certify_fleet(snap.fleet)
    inputs = pair_inputs(snap.fleet, pairs.ownship, pairs.obstacle)
    v_o = np.asarray(inputs.v_o, dtype=np.float64)
    return snap, pairs.ownship, pairs.obstacle, policy_radii(inputs, formula), v_o


def certify_fleet(
    session: Session,
    *,
    vehicle_ids: Sequence[str],
    issued_by: str,
    validity: dt.timedelta,
    now: dt.datetime | None = None,
    phase: str = "design",
    formula: FormulaChoice = DEFAULT_CHOICE,
    signer: Signer | None = None,
) -> list[Certificate]:
    """Certify every directed pair among ``vehicle_ids`` (each UAV as ownship) with one core call.

    Previous valid certificates of those pairs are superseded.  Returns the
    new rows, ordered by ownship then obstacle (in ``vehicle_ids`` order).
    For thousands of vehicles use :func:`certify_fleet_bulk`, which does not
    build ORM objects.
    """
    _check_issue(issued_by, validity, phase)
    t = now_utc(now)
    snap, records, _ = _fleet_records(session, vehicle_ids, formula)
    uavs = [vid for vid, kind in zip(snap.ids, snap.kinds, strict=True) if kind == "uav"]
    lock_ownships(session, uavs)
    supersede_pairs(session, ownship_ids=uavs, obstacle_ids=snap.ids, now=t, reason="reissued")
    certs = [
        Certificate(**_row(r, phase=phase, issued_by=issued_by, issued_at=t, expires_at=t + validity, signer=signer))
        for r in records
    ]
    session.add_all(certs)
    session.flush()
    return certs


@dataclass(frozen=True)
class FleetCertification:
    """Summary of a bulk fleet certification: how many rows were written and superseded."""

    issued: int
    superseded: int
    issued_at: dt.datetime
    expires_at: dt.datetime


def certify_fleet_bulk(
    session: Session,
    *,
    vehicle_ids: Sequence[str],
    issued_by: str,
    validity: dt.timedelta,
    now: dt.datetime | Callable[[], dt.datetime] | None = None,
    phase: str = "design",
    chunk_size: int = 20_000,
    formula: FormulaChoice = DEFAULT_CHOICE,
    signer: Signer | None = None,
    progress: Progress | None = None,
    on_total: Callable[[int], None] | None = None,
    batch: bool = False,
) -> FleetCertification:
    """:func:`certify_fleet` for large fleets: the same rows, written by :mod:`utm.registry._bulk`.

    One core call computes every pair; rows stream to the database (COPY on
    PostgreSQL), so memory stays bounded.  Everything is in the caller's
    transaction; no ORM objects are built, so the answer is a summary.
    ``on_total`` is told the number of pairs once the fleet is read and
    computed, ``progress`` the rows written after every chunk (a background
    job, :mod:`utm.registry.jobs`, reports both and stops by raising).

    ``now`` may be a clock, read once the ownships are locked: then of two certifications of one pair
    running at once, the one that commits later is also issued later, and supersedes the other (a time
    read before the lock could be older than the other's, whose rows a supersede at it does not touch).

    ``batch`` issues certificate format 2 (:mod:`utm.registry.batches`): rows without inputs of their
    own and one signature for the whole fleet, instead of a JWS per row (format 1).
    """
    _check_issue(issued_by, validity, phase)
    if chunk_size < 1:
        raise DomainError("chunk_size", "must be >= 1")
    if batch:
        snap, own, obs, radii, v_o = _fleet_radii(session, vehicle_ids, formula)
        n = int(own.shape[0])
    else:
        snap, records, n = _fleet_records(session, vehicle_ids, formula)
    if on_total is not None:
        on_total(n)
    uavs = [vid for vid, kind in zip(snap.ids, snap.kinds, strict=True) if kind == "uav"]
    lock_ownships(session, uavs)
    t = now_utc(now() if callable(now) else now)
    expires = t + validity
    superseded = supersede_pairs(session, ownship_ids=uavs, obstacle_ids=snap.ids, now=t, reason="reissued")
    if batch:
        if n:
            write_batch(
                session,
                snap=snap,
                ownship=own,
                obstacle=obs,
                res=radii,
                v_o=v_o,
                phase=phase,
                issued_by=issued_by,
                issued_at=t,
                expires_at=expires,
                signer=signer,
                chunk_size=chunk_size,
                progress=progress,
            )
            changes.note(session, certificates=snap.ids)
        return FleetCertification(issued=n, superseded=superseded, issued_at=t, expires_at=expires)

    def row(rec: PairRadius) -> tuple[Any, ...]:
        cert_id = str(uuid.uuid4())
        signed = (
            None
            if signer is None
            else sign_record(
                signer, rec, cert_id=cert_id, phase=phase, issued_by=issued_by, issued_at=t, expires_at=expires
            )
        )
        return certificate_row(
            rec, cert_id=cert_id, phase=phase, issued_by=issued_by, issued_at=t, expires_at=expires, signed=signed
        )

    rows = (row(rec) for rec in records)
    insert_certificates(session.connection(), rows, chunk_size=chunk_size, progress=progress)
    if n:
        changes.note(session, certificates=snap.ids)
    return FleetCertification(issued=n, superseded=superseded, issued_at=t, expires_at=expires)
