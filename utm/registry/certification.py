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
import hashlib
import json
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy import func, insert, select
from sqlalchemy.orm import Session

from utm.core import FORMULA_NAME, FORMULA_VERSION, Fleet, PairRadii, RadiusInputs, certify, certify_pairs
from utm.core import certify_fleet as core_certify_fleet
from utm.core.radius import pair_inputs
from utm.errors import DomainError, NotFoundError
from utm.registry._common import now_utc
from utm.registry.certificates import supersede_pairs
from utm.registry.models import LINK_FIELDS, PHASES, UAV_FIELDS, Certificate, LinkStatistics, Vehicle

__all__ = [
    "RADIUS_INPUT_FIELDS",
    "FleetCertification",
    "FleetSnapshot",
    "PairRadius",
    "canonical_json",
    "certify_fleet",
    "certify_fleet_bulk",
    "certify_pair",
    "fleet_from_registry",
    "inputs_hash",
    "load_fleet",
    "radius_inputs_from_snapshot",
    "recompute",
    "verify_certificate",
]

RADIUS_INPUT_FIELDS = ("r_m", "l", "v_m", "b", "v_b", "r_o", "v_o", "b_o", "v_bo", "T_s", "tau_dm", "theta_m")
"""Every field of :class:`utm.core.RadiusInputs`, in its order."""

# Stand-ins for parameters a pair does not use (e.g. the ownship's own link).
# They only fill the per-vehicle arrays; the core never reads them for the pair.
_UNUSED = {"radius": 0.0, "l": 1.0, "v_m": 0.0, "b": 0.0, "v_b": 0.0, "v_o": 0.0}
_UNUSED_LINK = {"T_s": 1.0, "tau_dm": 0.0, "theta_m": 0.0, "b_o": 0.0, "v_bo": 0.0}


def canonical_json(doc: Mapping[str, Any]) -> str:
    """Sorted keys, no spaces, no NaN: the text whose SHA-256 is a certificate's ``inputs_hash``."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)


def inputs_hash(inputs: Mapping[str, Any]) -> str:
    """SHA-256 hex of :func:`canonical_json` of ``inputs``."""
    return hashlib.sha256(canonical_json(inputs).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class FleetSnapshot:
    """Registry data of a set of vehicles as core arrays, plus what a certificate must record.

    ``fleet`` is indexed like ``ids``; ``versions[k]`` and ``link_ids[k]``
    (``None`` if vehicle ``k`` has no declared link) say which rows were read.
    """

    ids: list[str]
    fleet: Fleet
    kinds: list[str]
    versions: list[int]
    link_ids: list[int | None]
    index: dict[str, int]


def _role_needs(kind: str, as_ownship: bool, as_obstacle: bool) -> list[tuple[str, str]]:
    """(field, role) pairs a vehicle must have to be certified in these roles."""
    needs: list[tuple[str, str]] = []
    if as_ownship:
        needs += [(f, "ownship") for f in UAV_FIELDS]
    if as_obstacle:
        fields = ("r_m", "l", "v_m") if kind == "uav" else ("r_o", "v_o")
        needs += [(f, "obstacle") for f in fields if not (as_ownship and f in UAV_FIELDS)]
    return needs


def load_fleet(
    session: Session,
    vehicle_ids: Sequence[str] | None = None,
    *,
    ownships: set[str] | None = None,
    obstacles: set[str] | None = None,
) -> FleetSnapshot:
    """Read vehicles and their current declared links into a :class:`FleetSnapshot`.

    ``vehicle_ids=None`` takes every live vehicle, ordered by id.  Every
    UAV is checked for what it needs as ownship and every vehicle for what
    it needs as obstacle, unless ``ownships`` / ``obstacles`` narrow the
    roles (:func:`certify_pair` needs only one of each).  Raises
    :class:`NotFoundError` for an unknown or deleted id and
    :class:`DomainError` naming a missing parameter or link.
    """
    if vehicle_ids is None:
        rows = list(session.scalars(select(Vehicle).where(Vehicle.deleted_at.is_(None)).order_by(Vehicle.id)))
    else:
        ids = list(vehicle_ids)
        if len(set(ids)) != len(ids):
            raise DomainError("vehicle_ids", "an id appears more than once")
        found = (
            {v.id: v for v in session.scalars(select(Vehicle).where(Vehicle.id.in_(ids), Vehicle.deleted_at.is_(None)))}
            if ids
            else {}
        )
        for vid in ids:
            if vid not in found:
                raise NotFoundError("vehicle", vid)
        rows = [found[vid] for vid in ids]
    links = _current_links(session, [v.id for v in rows] if vehicle_ids is not None else None)
    cols: dict[str, list[float]] = {k: [] for k in (*_UNUSED, *_UNUSED_LINK)}
    is_uav: list[bool] = []
    for v in rows:
        uav = v.kind == "uav"
        as_own = uav and (ownships is None or v.id in ownships)
        as_obs = obstacles is None or v.id in obstacles
        for field, role in _role_needs(v.kind, as_own, as_obs):
            if getattr(v, field) is None:
                raise DomainError(field, f"vehicle {v.id!r} has no {field}; it is needed to certify it as {role}")
        link = links.get(v.id)
        if as_obs and link is None:
            raise DomainError(
                "link", f"vehicle {v.id!r} has no declared link statistics; they are needed to certify it as obstacle"
            )
        is_uav.append(uav)
        vals = {
            "radius": v.r_m if uav else v.r_o,
            "l": v.l if uav else None,
            "v_m": v.v_m if uav else None,
            "b": v.b if uav else None,
            "v_b": v.v_b if uav else None,
            "v_o": None if uav else v.v_o,
        }
        for k, x in vals.items():
            cols[k].append(_UNUSED[k] if x is None else x)
        for k in LINK_FIELDS:
            x = getattr(link, k) if link is not None else None
            cols[k].append(_UNUSED_LINK[k] if x is None else x)
    arr = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}
    fleet = Fleet(is_uav=np.asarray(is_uav, dtype=bool), **arr)
    return FleetSnapshot(
        ids=[v.id for v in rows],
        fleet=fleet,
        kinds=[v.kind for v in rows],
        versions=[v.version for v in rows],
        link_ids=[links[v.id].id if v.id in links else None for v in rows],
        index={v.id: k for k, v in enumerate(rows)},
    )


def _current_links(session: Session, vehicle_ids: list[str] | None) -> dict[str, LinkStatistics]:
    latest = select(func.max(LinkStatistics.id)).where(LinkStatistics.origin == "declared")
    if vehicle_ids is not None:
        if not vehicle_ids:
            return {}
        latest = latest.where(LinkStatistics.vehicle_id.in_(vehicle_ids))
    latest = latest.group_by(LinkStatistics.vehicle_id)
    rows = session.scalars(select(LinkStatistics).where(LinkStatistics.id.in_(latest.scalar_subquery())))
    return {r.vehicle_id: r for r in rows}


def fleet_from_registry(session: Session, vehicle_ids: Sequence[str] | None = None) -> tuple[Fleet, list[str]]:
    """A :class:`utm.core.Fleet` of current registry data and the ids its rows stand for."""
    snap = load_fleet(session, vehicle_ids)
    return snap.fleet, snap.ids


@dataclass(frozen=True)
class PairRadius:
    """The radius of one directed pair recomputed from registry data (m, m/s).

    ``inputs`` / ``inputs_hash`` are what a certificate issued now would store.
    """

    ownship_id: str
    obstacle_id: str
    r_v: float
    r_e: float
    r_s: float
    r_s_plus_r_o: float
    v_o: float
    condition_iii: bool
    speed_margin: float
    cooperative: bool
    inputs: dict[str, Any]
    inputs_hash: str


def _pair_records(snap: FleetSnapshot, radii: PairRadii) -> Iterator[PairRadius]:
    """One :class:`PairRadius` per pair, converting the arrays to Python floats once."""
    inputs = pair_inputs(snap.fleet, radii.ownship, radii.obstacle)
    n = radii.ownship.shape[0]
    cols = {
        f: np.broadcast_to(np.asarray(getattr(inputs, f), dtype=np.float64), (n,)).tolist() for f in RADIUS_INPUT_FIELDS
    }
    res = radii.result
    out = {
        k: np.broadcast_to(np.asarray(getattr(res, k)), (n,)).tolist()
        for k in ("r_v", "r_e", "r_s", "r_s_plus_r_o", "condition_iii", "speed_margin")
    }
    l_all = snap.fleet.l.tolist()
    v_m_all = snap.fleet.v_m.tolist()
    own = radii.ownship.tolist()
    obs = radii.obstacle.tolist()
    coop = radii.cooperative.tolist()
    for k in range(n):
        i, j = own[k], obs[k]
        uav_obstacle = snap.kinds[j] == "uav"
        doc: dict[str, Any] = {f: cols[f][k] for f in RADIUS_INPUT_FIELDS}
        doc.update(
            ownship_version=snap.versions[i],
            obstacle_version=snap.versions[j],
            obstacle_kind=snap.kinds[j],
            obstacle_l=l_all[j] if uav_obstacle else None,
            obstacle_v_m=v_m_all[j] if uav_obstacle else None,
            link_id=snap.link_ids[j],
        )
        yield PairRadius(
            ownship_id=snap.ids[i],
            obstacle_id=snap.ids[j],
            r_v=out["r_v"][k],
            r_e=out["r_e"][k],
            r_s=out["r_s"][k],
            r_s_plus_r_o=out["r_s_plus_r_o"][k],
            v_o=doc["v_o"],
            condition_iii=bool(out["condition_iii"][k]),
            speed_margin=out["speed_margin"][k],
            cooperative=bool(coop[k]),
            inputs=doc,
            inputs_hash=inputs_hash(doc),
        )


def recompute(session: Session, *, pairs: Sequence[tuple[str, str]]) -> list[PairRadius]:
    """Radii of directed pairs ``(ownship_id, obstacle_id)`` from current registry data, in one core call.

    The monitor uses this (or :func:`load_fleet` then
    :func:`utm.core.certify_pairs` on index arrays) instead of stored rows.
    """
    if not pairs:
        return []
    ids = list(dict.fromkeys(v for pair in pairs for v in pair))
    snap = load_fleet(session, ids, ownships={p[0] for p in pairs}, obstacles={p[1] for p in pairs})
    own = np.asarray([snap.index[p[0]] for p in pairs], dtype=np.intp)
    obs = np.asarray([snap.index[p[1]] for p in pairs], dtype=np.intp)
    _check_ownships(snap, own)
    return list(_pair_records(snap, certify_pairs(snap.fleet, own, obs)))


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
    rec: PairRadius, *, phase: str, issued_by: str, issued_at: dt.datetime, expires_at: dt.datetime
) -> dict[str, Any]:
    return {
        "id": str(uuid.uuid4()),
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
        "formula_name": FORMULA_NAME,
        "formula_version": FORMULA_VERSION,
        "issued_at": issued_at,
        "expires_at": expires_at,
        "issued_by": issued_by,
        "status": "valid",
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
) -> Certificate:
    """Issue the certificate of ``ownship_id <- obstacle_id``, valid from ``now`` for ``validity``.

    The pair's previous valid certificate is superseded at ``now``
    (reason ``reissued``), so one certificate per directed pair is in force.
    """
    _check_issue(issued_by, validity, phase)
    if ownship_id == obstacle_id:
        raise DomainError("obstacle_id", "a vehicle is not its own obstacle")
    t = now_utc(now)
    (rec,) = recompute(session, pairs=[(ownship_id, obstacle_id)])
    supersede_pairs(session, ownship_ids=[ownship_id], obstacle_ids=[obstacle_id], now=t, reason="reissued")
    cert = Certificate(**_row(rec, phase=phase, issued_by=issued_by, issued_at=t, expires_at=t + validity))
    session.add(cert)
    session.flush()
    return cert


def _fleet_records(session: Session, vehicle_ids: Sequence[str]) -> tuple[FleetSnapshot, Iterator[PairRadius], int]:
    snap = load_fleet(session, vehicle_ids)
    radii = core_certify_fleet(snap.fleet)
    return snap, _pair_records(snap, radii), int(radii.ownship.shape[0])


def certify_fleet(
    session: Session,
    *,
    vehicle_ids: Sequence[str],
    issued_by: str,
    validity: dt.timedelta,
    now: dt.datetime | None = None,
    phase: str = "design",
) -> list[Certificate]:
    """Certify every directed pair among ``vehicle_ids`` (each UAV as ownship) with one core call.

    Previous valid certificates of those pairs are superseded.  Returns the
    new rows, ordered by ownship then obstacle (in ``vehicle_ids`` order).
    For thousands of vehicles use :func:`certify_fleet_bulk`, which does not
    build ORM objects.
    """
    _check_issue(issued_by, validity, phase)
    t = now_utc(now)
    snap, records, _ = _fleet_records(session, vehicle_ids)
    uavs = [vid for vid, kind in zip(snap.ids, snap.kinds, strict=True) if kind == "uav"]
    supersede_pairs(session, ownship_ids=uavs, obstacle_ids=snap.ids, now=t, reason="reissued")
    certs = [
        Certificate(**_row(r, phase=phase, issued_by=issued_by, issued_at=t, expires_at=t + validity)) for r in records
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
    now: dt.datetime | None = None,
    phase: str = "design",
    chunk_size: int = 20_000,
) -> FleetCertification:
    """:func:`certify_fleet` for large fleets: same rows, inserted in chunks of plain dicts.

    One core call computes every pair; memory stays bounded by
    ``chunk_size`` rows.  Everything is in the caller's transaction.
    """
    _check_issue(issued_by, validity, phase)
    if chunk_size < 1:
        raise DomainError("chunk_size", "must be >= 1")
    t = now_utc(now)
    expires = t + validity
    snap, records, n = _fleet_records(session, vehicle_ids)
    uavs = [vid for vid, kind in zip(snap.ids, snap.kinds, strict=True) if kind == "uav"]
    superseded = supersede_pairs(session, ownship_ids=uavs, obstacle_ids=snap.ids, now=t, reason="reissued")
    chunk: list[dict[str, Any]] = []
    for rec in records:
        chunk.append(_row(rec, phase=phase, issued_by=issued_by, issued_at=t, expires_at=expires))
        if len(chunk) >= chunk_size:
            session.execute(insert(Certificate), chunk)
            chunk = []
    if chunk:
        session.execute(insert(Certificate), chunk)
    return FleetCertification(issued=n, superseded=superseded, issued_at=t, expires_at=expires)


def radius_inputs_from_snapshot(inputs: Mapping[str, Any]) -> RadiusInputs:
    """The :class:`utm.core.RadiusInputs` a certificate's ``inputs`` snapshot records."""
    missing = [f for f in RADIUS_INPUT_FIELDS if f not in inputs]
    if missing:
        raise DomainError(missing[0], "missing from the certificate's inputs snapshot")
    return RadiusInputs(**{f: float(inputs[f]) for f in RADIUS_INPUT_FIELDS})


def verify_certificate(cert: Certificate) -> bool:
    """Recompute a stored certificate from its own snapshot: same hash and bit-identical radii."""
    res = certify(radius_inputs_from_snapshot(cert.inputs))
    return (
        inputs_hash(cert.inputs) == cert.inputs_hash
        and float(res.r_v) == cert.r_v
        and float(res.r_e) == cert.r_e
        and float(res.r_s) == cert.r_s
        and float(res.r_s_plus_r_o) == cert.r_s_plus_r_o
        and bool(res.condition_iii) == cert.condition_iii
        and float(res.speed_margin) == cert.speed_margin
    )
