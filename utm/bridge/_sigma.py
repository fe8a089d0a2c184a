"""Interim: one-sigma estimates -> F3411 categories, until ``utm.wire.uncertainty`` (the project policy) lands.

Reads a figure as one sigma per axis and scales it to 95 % containment
(2-D Gaussian radius ``sqrt(-2 ln 0.05) = 2.45``, 1-D ``1.96``), then takes
the tightest category whose bound (``utm.wire.accuracy``) exceeds it.
"""

from __future__ import annotations

from typing import Final, cast

from utm.wire import HorizontalAccuracy, SpeedAccuracy, VerticalAccuracy
from utm.wire.accuracy import HORIZONTAL_BOUND_M, SPEED_BOUND_MPS, VERTICAL_BOUND_M

K95_H: Final = 2.45
K95_V: Final = 1.96
K95_SPEED: Final = 2.45

_H: Final = tuple(sorted(HORIZONTAL_BOUND_M.items(), key=lambda kv: kv[1]))
_V: Final = tuple(sorted(VERTICAL_BOUND_M.items(), key=lambda kv: kv[1]))
_S: Final = tuple(sorted(SPEED_BOUND_MPS.items(), key=lambda kv: kv[1]))


def _category(sigma: float | None, k: float, table: tuple[tuple[str, float], ...], plus: str) -> str | None:
    if sigma is None or not sigma > 0.0 or sigma != sigma or sigma == float("inf"):
        return None
    value = k * sigma
    for name, bound in table:
        if value < bound:
            return name
    return plus


def h_category_from_sigma(sigma_m: float | None) -> HorizontalAccuracy | None:
    return cast("HorizontalAccuracy | None", _category(sigma_m, K95_H, _H, "HA10NMPlus"))


def v_category_from_sigma(sigma_m: float | None) -> VerticalAccuracy | None:
    return cast("VerticalAccuracy | None", _category(sigma_m, K95_V, _V, "VA150mPlus"))


def speed_category_from_sigma(sigma_mps: float | None) -> SpeedAccuracy | None:
    return cast("SpeedAccuracy | None", _category(sigma_mps, K95_SPEED, _S, "SA10mpsPlus"))
