"""Registry data as core arrays: the vehicles and current declared links a radius depends on.

:func:`load_fleet` is the one place that turns rows into a
:class:`utm.core.Fleet`; certification and the monitor's recomputation both
start here, so they see the same numbers.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Select, bindparam, func, select
from sqlalchemy.orm import Session, aliased

from utm.core import Fleet
from utm.errors import DomainError, NotFoundError
from utm.registry.models import LINK_FIELDS, UAV_FIELDS, LinkStatistics, Vehicle

__all__ = ["FleetSnapshot", "fleet_from_registry", "load_fleet"]

# Stand-ins for parameters a pair does not use (e.g. the ownship's own link).
# They only fill the per-vehicle arrays; the core never reads them for the pair.
_UNUSED = {"radius": 0.0, "l": 1.0, "v_m": 0.0, "b": 0.0, "v_b": 0.0, "v_o": 0.0}
_UNUSED_LINK = {"T_s": 1.0, "tau_dm": 0.0, "theta_m": 0.0, "b_o": 0.0, "v_bo": 0.0}


@dataclass(frozen=True)
class FleetSnapshot:
    """Registry data of a set of vehicles as core arrays, plus what a certificate must record.

    ``fleet`` is indexed like ``ids``; ``versions[k]`` and ``link_ids[k]``
    (``None`` if vehicle ``k`` has no declared link) say which rows were read.
    ``provenance[k]`` is what a certificate must say of vehicle ``k``'s
    inputs beyond their numbers: ``uncertainty_policy`` (its link's ``b_o``/
    ``v_bo`` came from source figures under that policy) and ``provisional``
    (the service registered it from observation); empty for most vehicles.
    """

    ids: list[str]
    fleet: Fleet
    kinds: list[str]
    versions: list[int]
    link_ids: list[int | None]
    index: dict[str, int]
    provenance: list[dict[str, str]] = dataclasses.field(default_factory=list)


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
        pairs: list[tuple[Vehicle, LinkStatistics | None]] = [
            (v, link) for v, link in session.execute(_live_vehicles_with_links().order_by(Vehicle.id))
        ]
    else:
        ids = list(vehicle_ids)
        if len(set(ids)) != len(ids):
            raise DomainError("vehicle_ids", "an id appears more than once")
        found = {v.id: (v, link) for v, link in session.execute(_by_ids(), {"ids": ids})} if ids else {}
        for vid in ids:
            if vid not in found:
                raise NotFoundError("vehicle", vid)
        pairs = [found[vid] for vid in ids]
    rows = [v for v, _ in pairs]
    links = {v.id: link for v, link in pairs if link is not None}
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
        provenance=[_provenance(v, links.get(v.id)) for v in rows],
    )


def _provenance(v: Vehicle, link: LinkStatistics | None) -> dict[str, str]:
    out: dict[str, str] = {}
    if link is not None and link.uncertainty_policy is not None:
        out["uncertainty_policy"] = link.uncertainty_policy
    if v.provisional:
        out["provisional"] = v.provisional_basis or "registered provisionally"
    return out


def _live_vehicles_with_links() -> Select[Vehicle, LinkStatistics]:
    """Live vehicles, each with its latest declared link row (or NULL), in one query."""
    newer = aliased(LinkStatistics)
    latest = (
        select(func.max(newer.id))
        .where(newer.vehicle_id == Vehicle.id, newer.origin == "declared")
        .correlate(Vehicle)
        .scalar_subquery()
    )
    return (
        select(Vehicle, LinkStatistics)
        .outerjoin(LinkStatistics, LinkStatistics.id == latest)
        .where(Vehicle.deleted_at.is_(None))
    )


@functools.cache
def _by_ids() -> Select[Vehicle, LinkStatistics]:
    # Built once: constructing the statement costs more than running it for a pair.
    return _live_vehicles_with_links().where(Vehicle.id.in_(bindparam("ids", expanding=True)))


def fleet_from_registry(session: Session, vehicle_ids: Sequence[str] | None = None) -> tuple[Fleet, list[str]]:
    """A :class:`utm.core.Fleet` of current registry data and the ids its rows stand for."""
    snap = load_fleet(session, vehicle_ids)
    return snap.fleet, snap.ids
