"""Provisional registration of crewed aircraft as non-cooperative obstacles (issue 14 §2).

A crewed aircraft seen on ADS-B is the paper's *non-cooperative obstacle*:
it has a radius ``r_o`` (m) and a bound ``v_o`` (m/s) on the rate of its
filtered position.  Nobody declares them, so the service registers it
itself, *provisionally* (``Vehicle.provisional``), with the ICAO address
as id (the ADS-B bridge's ``icao-<hex>``), ``r_o`` and ``v_o`` from the
table :data:`CREWED_TABLE` by emitter category and the observed speed:

    r_o = the category's r_o
    v_o = max(the category's v_max, SPEED_MARGIN * observed ground speed)

- ``r_o`` is about half the largest span (wing or rotor) of the category,
  rounded up.
- ``v_max`` is a credible top speed of the category *at low altitude*, where
  drones fly: 250 kt (128.6 m/s) for aeroplanes, the speed limit below
  FL100 in ICAO airspace classes C–G; about VNE for rotorcraft, gliders,
  airships.  An aircraft seen faster than its category's ``v_max`` sets
  ``v_o`` by what it does (times :data:`SPEED_MARGIN`, for speeding up).
- An unknown category (no emitter category, A0/B0/C0, reserved codes, space
  vehicles) takes the worst row of the table: the largest ``r_o`` and ``v_max``.
- What ``v_o`` does **not** cover: the ``a_o / l`` part of the filtered
  position's rate (``xi_o = p_o + v_o / l`` with the ownship's ``l``), and
  aircraft that break the 250 kt rule (military, class A airspace).

Repeated calls are idempotent, and the parameters only grow: each call keeps
the larger of the stored and the new ``r_o`` and ``v_o`` (an aircraft seen
slower does not shrink a bound its certificates were built on).  One
exception: an aircraft first registered without a category (the worst row)
takes its category's row when the category first arrives (Mode S sends the
identification every few seconds, after the first positions); after that, a
call without a category keeps the known one.  A vehicle
an operator registered (not provisional) is never changed.  Repositories
never commit.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass
from typing import Final, Literal

from sqlalchemy.orm import Session

from utm.errors import DomainError, NotFoundError
from utm.registry._common import check_id, now_utc
from utm.registry.models import Operator, Vehicle
from utm.registry.vehicles import create_vehicle, update_vehicle

__all__ = [
    "CREWED_TABLE",
    "CREWED_TABLE_ID",
    "OPENSKY_CATEGORIES",
    "SPEED_MARGIN",
    "UNKNOWN",
    "CrewedClass",
    "CrewedObstacleParams",
    "CrewedRegistration",
    "crewed_obstacle_params",
    "normalize_emitter_category",
    "register_crewed",
    "stored_category",
]

CREWED_TABLE_ID: Final = "utm/crewed-obstacles@1.0.0"
"""Name and version of :data:`CREWED_TABLE`; each provisional row's basis names it."""
SPEED_MARGIN: Final = 1.25
"""Factor on the observed ground speed when it exceeds the category's ``v_max``."""

_KT: Final = 1852.0 / 3600.0  # m/s per knot
_FL100_LIMIT: Final = 250 * _KT  # 128.6 m/s


@dataclass(frozen=True)
class CrewedClass:
    """One row of :data:`CREWED_TABLE`: an ADS-B emitter category (DO-260B §2.2.3.2.5.2) and its parameters."""

    category: str
    description: str
    r_o: float
    """Obstacle radius (m): about half the category's largest span, rounded up."""
    v_max: float
    """Credible top speed at low altitude (m/s)."""
    basis: str


CREWED_TABLE: Final[dict[str, CrewedClass]] = {
    c.category: c
    for c in (
        CrewedClass("A1", "light (< 7,031 kg)", 10.0, _FL100_LIMIT, "spans to ~20 m (light jets); 250 kt below FL100"),
        CrewedClass("A2", "small (7,031-34,019 kg)", 15.0, _FL100_LIMIT, "spans to ~30 m (ATR 72: 27 m); 250 kt"),
        CrewedClass("A3", "large (34,019-136,078 kg)", 30.0, _FL100_LIMIT, "spans to ~60 m (B767: 48 m); 250 kt"),
        CrewedClass("A4", "high-vortex large (B757)", 30.0, _FL100_LIMIT, "B757 span 38 m, wake not modelled; 250 kt"),
        CrewedClass("A5", "heavy (> 136,078 kg)", 40.0, _FL100_LIMIT, "spans to 80 m (A380); 250 kt"),
        CrewedClass("A6", "high performance (> 5 g, > 400 kt)", 10.0, 155.0, "jets exempt from 250 kt: ~300 kt"),
        CrewedClass("A7", "rotorcraft", 10.0, 90.0, "rotors to ~17 m (S-92); VNE up to ~175 kt"),
        CrewedClass("B1", "glider / sailplane", 15.0, 80.0, "spans to ~30 m; VNE ~280 km/h"),
        CrewedClass("B2", "lighter than air", 40.0, 40.0, "airships to 75 m long; ~140 km/h"),
        CrewedClass("B3", "parachutist / skydiver", 5.0, 60.0, "free fall ~55 m/s"),
        CrewedClass("B4", "ultralight / hang glider / paraglider", 8.0, 60.0, "ultralights to ~200 km/h"),
        CrewedClass("B6", "unmanned aerial vehicle", 15.0, _FL100_LIMIT, "spans to ~20 m (MQ-9); 250 kt"),
        CrewedClass("C1", "surface vehicle, emergency", 5.0, 40.0, "on the aerodrome"),
        CrewedClass("C2", "surface vehicle, service", 5.0, 20.0, "on the aerodrome"),
        CrewedClass("C3", "point obstacle (tethered balloon)", 10.0, 10.0, "moves with its tether"),
        CrewedClass("C4", "cluster obstacle", 50.0, 10.0, "a group of obstacles as one sphere"),
    )
}
"""Parameters by emitter category (units m, m/s).  C5 (line obstacle) is refused: a cable is not a sphere."""

UNKNOWN: Final = CrewedClass(
    "unknown",
    "no or unusable emitter category: the worst row of the table",
    max(c.r_o for c in CREWED_TABLE.values()),
    max(c.v_max for c in CREWED_TABLE.values()),
    "the largest r_o and v_max of every row",
)
"""The row for an aircraft whose category says nothing."""

OPENSKY_CATEGORIES: Final[dict[int, str | None]] = {
    0: None, 1: None, 2: "A1", 3: "A2", 4: "A3", 5: "A4", 6: "A5", 7: "A6", 8: "A7", 9: "B1", 10: "B2",
    11: "B3", 12: "B4", 13: None, 14: "B6", 15: "B7", 16: "C1", 17: "C2", 18: "C3", 19: "C4", 20: "C5",
}  # fmt: skip
"""OpenSky state vectors' ``category`` (0-20) -> emitter category; 0, 1, 13 carry none."""

_NO_INFO: Final = frozenset({"A0", "B0", "C0", "B5", "B7", "C6", "C7", *(f"D{i}" for i in range(8))})
"""Codes that say nothing usable: no information, reserved, space vehicles (none fly near drones)."""


def normalize_emitter_category(value: str | int | None) -> str | None:
    """Normalise an emitter category: ``"A7"``/``"a7"``, an OpenSky number (0-20), or ``None``.

    Returns the two-character code, or ``None`` for "no information".
    :class:`DomainError` on ``emitter_category`` for anything else (a
    malformed code is an error, not "unknown").
    """
    if value is None:
        return None
    if isinstance(value, bool):
        raise DomainError("emitter_category", f"must be a code like 'A7' or an OpenSky number 0-20, got {value!r}")
    if isinstance(value, int):
        if value not in OPENSKY_CATEGORIES:
            raise DomainError("emitter_category", f"OpenSky categories are 0-20, got {value!r}")
        return OPENSKY_CATEGORIES[value]
    if isinstance(value, str):
        code = value.strip().upper()
        if len(code) == 2 and code[0] in "ABCD" and code[1] in "01234567":
            return None if code in _NO_INFO else code
    raise DomainError("emitter_category", f"must be a code A0-D7 or an OpenSky number 0-20, got {value!r}")


@dataclass(frozen=True)
class CrewedObstacleParams:
    """``r_o`` (m) and ``v_o`` (m/s) of a crewed aircraft, and the row and reasoning they came from."""

    r_o: float
    v_o: float
    category: str | None
    row: CrewedClass
    basis: str


def _speed(observed_speed_mps: float | None) -> float | None:
    if observed_speed_mps is None:
        return None
    if isinstance(observed_speed_mps, bool) or not isinstance(observed_speed_mps, int | float):
        raise DomainError("observed_speed_mps", f"must be a number (m/s) or None, got {observed_speed_mps!r}")
    v = float(observed_speed_mps)
    if not math.isfinite(v) or v < 0 or v > 1000:
        raise DomainError("observed_speed_mps", f"must be finite, in [0, 1000] m/s, got {observed_speed_mps!r}")
    return v


def crewed_obstacle_params(
    emitter_category: str | int | None, observed_speed_mps: float | None
) -> CrewedObstacleParams:
    """``v_o`` and ``r_o`` from an emitter category and an observed ground speed (m/s, ``None`` if unknown).

    See the module docstring for the rule; :class:`DomainError` for a
    malformed category, a line obstacle (C5) or a bad speed.
    """
    code = normalize_emitter_category(emitter_category)
    speed = _speed(observed_speed_mps)
    if code == "C5":
        raise DomainError("emitter_category", "C5 is a line obstacle (a cable); a sphere of radius r_o cannot bound it")
    row = UNKNOWN if code is None else CREWED_TABLE.get(code, UNKNOWN)
    v_o = row.v_max if speed is None else max(row.v_max, SPEED_MARGIN * speed)
    seen = "no speed observed" if speed is None else f"observed {speed:.1f} m/s"
    basis = (
        f"{CREWED_TABLE_ID}: emitter category {code or 'unknown'} ({row.description}), {seen}; "
        f"r_o {row.r_o:g} m, v_o = max({row.v_max:.1f}, {SPEED_MARGIN:g} x observed) = {v_o:.1f} m/s"
    )
    return CrewedObstacleParams(r_o=row.r_o, v_o=v_o, category=code, row=row, basis=basis)


Action = Literal["created", "raised", "refined", "unchanged", "operator_registered", "deleted"]


@dataclass(frozen=True)
class CrewedRegistration:
    """What :func:`register_crewed` did.

    ``action``: ``created`` (new provisional row), ``raised`` (a provisional
    row's ``r_o``/``v_o`` grew: its certificates were superseded),
    ``refined`` (registered under an unknown category, its category is now
    known: the row's bounds are the category's, possibly smaller; its
    certificates were superseded),
    ``unchanged``, ``operator_registered`` (an operator registered this id:
    left as it is), ``deleted`` (the id was deleted; ids are not reused).
    ``r_o``/``v_o`` are the row's values after the call.
    """

    vehicle_id: str
    action: Action
    provisional: bool
    r_o: float | None
    v_o: float | None
    params: CrewedObstacleParams


def register_crewed(
    session: Session,
    *,
    vehicle_id: str,
    operator_id: str,
    emitter_category: str | int | None,
    observed_speed_mps: float | None,
    now: dt.datetime | None = None,
) -> CrewedRegistration:
    """Register (or raise the bounds of) a crewed aircraft as a provisional non-cooperative obstacle.

    ``vehicle_id`` is the broadcast id (``icao-<hex>``); ``operator_id`` the
    operator whose keys the bridge publishes on (it must exist:
    :class:`NotFoundError`).  Idempotent; bounds only grow, except when
    the first category replaces the worst row (module docstring).  Bad
    input is a :class:`DomainError` and writes nothing.
    """
    check_id("vehicle_id", vehicle_id)
    params = crewed_obstacle_params(emitter_category, observed_speed_mps)
    if session.get(Operator, operator_id) is None:
        raise NotFoundError("operator", operator_id)
    t = now_utc(now)
    row = session.get(Vehicle, vehicle_id)
    if row is None:
        row = create_vehicle(
            session,
            id=vehicle_id,
            operator_id=operator_id,
            kind="obstacle",
            now=t,
            provisional_basis=params.basis,
            r_o=params.r_o,
            v_o=params.v_o,
        )
        return _result(row, "created", params)
    if row.deleted_at is not None:
        return _result(row, "deleted", params)
    if not row.provisional:
        return _result(row, "operator_registered", params)
    stored = stored_category(row.provisional_basis)
    if params.category is None and stored is not None:
        # "unknown" is no news about an aircraft whose category is known: keep its row, take the speed
        params = crewed_obstacle_params(stored, observed_speed_mps)
    elif params.category is not None and stored is None:
        # the first news of its category replaces the worst-case row it was registered under (may shrink)
        if (params.r_o, params.v_o) == (row.r_o, row.v_o):
            return _result(row, "unchanged", params)
        row.provisional_basis = params.basis
        update_vehicle(session, vehicle_id=vehicle_id, changes={"r_o": params.r_o, "v_o": params.v_o}, now=t)
        return _result(row, "refined", params)
    r_o = max(row.r_o or 0.0, params.r_o)
    v_o = max(row.v_o or 0.0, params.v_o)
    if (r_o, v_o) == (row.r_o, row.v_o):
        return _result(row, "unchanged", params)
    # the basis changes in the same flush as the bounds, so the version goes up once
    row.provisional_basis = (
        params.basis
        if (r_o, v_o) == (params.r_o, params.v_o)
        else f"{params.basis}; kept the larger r_o {r_o:g} m, v_o {v_o:.1f} m/s of an earlier registration"
    )
    update_vehicle(session, vehicle_id=vehicle_id, changes={"r_o": r_o, "v_o": v_o}, now=t)
    return _result(row, "raised", params)


_STORED = re.compile(re.escape(CREWED_TABLE_ID) + r": emitter category ([A-D][0-7]|unknown) ")


def stored_category(basis: str | None) -> str | None:
    """The emitter category a provisional row was registered under (from its basis, as this module writes it).

    ``None`` for an unknown category, or a basis this table version did not write.
    """
    m = _STORED.match(basis or "")
    return None if m is None or m.group(1) == "unknown" else m.group(1)


def _result(row: Vehicle, action: Action, params: CrewedObstacleParams) -> CrewedRegistration:
    return CrewedRegistration(
        vehicle_id=row.id, action=action, provisional=bool(row.provisional), r_o=row.r_o, v_o=row.v_o, params=params
    )
