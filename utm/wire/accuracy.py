"""ASTM F3411 accuracy categories -> the paper's numeric bounds (DESIGN.md §3).

Each F3411-22a category is an upper bound ("< X"), so a category maps to
its X: ``accuracy_h`` gives the navigation bound ``b`` (m, Assumption 1,
``||eps|| <= b``), ``speed_accuracy`` gives ``v_b`` (m/s, ``||eps'|| <= v_b``).
``HAUnknown``/``VAUnknown``/``SAUnknown`` and the open-ended ``...Plus``
categories have no upper bound, so they cannot be certified:
:class:`utm.errors.DomainError` naming the field.

Caveat the certificate must carry: F3411 categories are 95 % accuracy
figures (ADS-B NACp/GVA/NACv), while the paper's ``b`` and ``v_b`` are hard
bounds.  Mapping one to the other is the service's declared convention, not
a consequence of the standard.
"""

from __future__ import annotations

import math
from typing import Final

from utm.errors import DomainError

__all__ = [
    "HORIZONTAL_BOUND_M",
    "SPEED_BOUND_MPS",
    "VERTICAL_BOUND_M",
    "b_from_accuracy",
    "horizontal_bound",
    "speed_bound",
    "v_b_from_accuracy",
    "vertical_bound",
]

_NM: Final = 1852.0  # international nautical mile (m)

HORIZONTAL_BOUND_M: Final[dict[str, float]] = {
    "HA10NM": 10 * _NM,
    "HA4NM": 4 * _NM,
    "HA2NM": 2 * _NM,
    "HA1NM": 1 * _NM,
    "HA05NM": 0.5 * _NM,
    "HA03NM": 0.3 * _NM,
    "HA01NM": 0.1 * _NM,
    "HA005NM": 0.05 * _NM,
    "HA30m": 30.0,
    "HA10m": 10.0,
    "HA3m": 3.0,
    "HA1m": 1.0,
}
"""Upper bound (m) of each bounded ``accuracy_h`` category."""

VERTICAL_BOUND_M: Final[dict[str, float]] = {
    "VA150m": 150.0,
    "VA45m": 45.0,
    "VA25m": 25.0,
    "VA10m": 10.0,
    "VA3m": 3.0,
    "VA1m": 1.0,
}
"""Upper bound (m) of each bounded ``accuracy_v`` category."""

SPEED_BOUND_MPS: Final[dict[str, float]] = {
    "SA10mps": 10.0,
    "SA3mps": 3.0,
    "SA1mps": 1.0,
    "SA03mps": 0.3,
}
"""Upper bound (m/s) of each bounded ``speed_accuracy`` category."""


def _lookup(field: str, category: str | None, table: dict[str, float]) -> float:
    if category is None:
        raise DomainError(field, "not reported; an unknown accuracy cannot be certified")
    try:
        return table[category]
    except KeyError:
        raise DomainError(
            field, f"{category!r} has no upper bound (unknown or open-ended); it cannot be certified"
        ) from None


def horizontal_bound(accuracy_h: str | None) -> float:
    """Upper bound (m) of the horizontal position error for an ``accuracy_h`` category."""
    return _lookup("accuracy_h", accuracy_h, HORIZONTAL_BOUND_M)


def vertical_bound(accuracy_v: str | None) -> float:
    """Upper bound (m) of the vertical position error for an ``accuracy_v`` category."""
    return _lookup("accuracy_v", accuracy_v, VERTICAL_BOUND_M)


def speed_bound(speed_accuracy: str | None) -> float:
    """Upper bound (m/s) of the velocity error for a ``speed_accuracy`` category."""
    return _lookup("speed_accuracy", speed_accuracy, SPEED_BOUND_MPS)


def b_from_accuracy(accuracy_h: str | None, accuracy_v: str | None = None) -> float:
    """Navigation bound ``b`` (m) of Assumption 1 from F3411 categories.

    With ``accuracy_h`` alone, ``b`` is its upper bound (the DESIGN.md §3
    convention for a horizontal encounter).  With ``accuracy_v`` too, ``b``
    is the bound of the 3-D error, ``hypot(b_h, b_v)``.
    """
    b_h = horizontal_bound(accuracy_h)
    if accuracy_v is None:
        return b_h
    return math.hypot(b_h, vertical_bound(accuracy_v))


def v_b_from_accuracy(speed_accuracy: str | None) -> float:
    """Navigation-rate bound ``v_b`` (m/s) of Assumption 1 from ``speed_accuracy``."""
    return speed_bound(speed_accuracy)
