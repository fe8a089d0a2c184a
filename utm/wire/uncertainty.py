"""The one uncertainty policy: what each source's accuracy figures mean, and how they become the paper's bounds.

The paper's radius needs hard bounds: ``b`` and ``v_b`` on the ownship's
navigation error (Assumption 1, ``||eps|| <= b``, ``||eps'|| <= v_b``),
``b_o`` and ``v_bo`` on the obstacle's estimate error (Assumption 2).  No
real source gives hard bounds.  They give one of two kinds of figure:

- **95 % containment** (:data:`CONTAINMENT_95`): ADS-B NACp (horizontal
  position), GVA (geometric altitude), NACv (horizontal velocity), and the
  ASTM F3411 Remote ID categories ``accuracy_h``/``accuracy_v``/
  ``speed_accuracy``, whose tables are the ADS-B ones.  The error is below
  the figure 95 % of the time; F3411 writes each category as ``< X``.
- **one-sigma estimates** (:data:`SIGMA_1`): MAVLink ``GPS_RAW_INT``
  ``h_acc``/``v_acc``/``vel_acc`` and PX4 ULog ``eph``/``epv``/``s_variance_m_s``
  (as a standard deviation).  Neither MAVLink nor PX4 states the confidence;
  the receivers behind them (u-blox, PX4's EKF) report one standard
  deviation.  The policy reads them so.

:data:`POLICY` (``utm/containment-95`` 1.0.0) maps them:

1. A one-sigma figure is scaled to its 95 % containment under a zero-mean
   Gaussian with equal axes: horizontal (2-D) ``k = sqrt(-2 ln 0.05) =
   2.448``, vertical (1-D) ``k = 1.960``; horizontal speed as 2-D, 2.448.
2. The wire carries the tightest F3411 category whose bound covers the
   95 % figure (``figure < X``, F3411's own reading of a category), so a
   bridge and the certifier use the same table
   (:mod:`utm.wire.accuracy`); ``None`` when the source says "unknown".
3. A category's ``X`` is taken as the bound: ``b``/``b_o`` from
   ``accuracy_h`` (and ``accuracy_v``), ``v_b``/``v_bo`` from
   ``speed_accuracy`` (:func:`utm.wire.accuracy.b_from_accuracy`),
   multiplied by :attr:`UncertaintyPolicy.bound_factor` (1.0 in this
   version: the 95 % figure itself).

So a certificate built on such figures is **not** the paper's guarantee:
its bounds hold at each instant with probability at least 0.95 each (if the
source's figure is right), not always.  ``docs/uncertainty.md`` says what
the guarantee becomes.  Every certificate and alert built on such inputs
names this policy (:attr:`UncertaintyPolicy.id`).

Pure: no I/O, standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal

from utm.wire.accuracy import (
    HORIZONTAL_BOUND_M,
    SPEED_BOUND_MPS,
    VERTICAL_BOUND_M,
    b_from_accuracy,
    v_b_from_accuracy,
)
from utm.wire.messages import HorizontalAccuracy, SpeedAccuracy, VerticalAccuracy

__all__ = [
    "CONTAINMENT_95",
    "K95_H",
    "K95_SPEED",
    "K95_V",
    "POLICY",
    "POLICY_ID",
    "POLICY_NAME",
    "POLICY_VERSION",
    "SIGMA_1",
    "SOURCES",
    "FigureKind",
    "SourceFigures",
    "UncertaintyPolicy",
    "h_category_from_95",
    "h_category_from_nacp",
    "h_category_from_sigma",
    "speed_category_from_95",
    "speed_category_from_nacv",
    "speed_category_from_sigma",
    "v_category_from_95",
    "v_category_from_gva",
    "v_category_from_sigma",
]

FigureKind = Literal["containment_95", "sigma_1"]
CONTAINMENT_95: Final[FigureKind] = "containment_95"
"""The error is below the figure 95 % of the time (ADS-B NACp/NACv/GVA, F3411 categories)."""
SIGMA_1: Final[FigureKind] = "sigma_1"
"""The figure is one standard deviation of the error (MAVLink ``h_acc``, PX4 ``eph``), by this policy's reading."""

POLICY_NAME: Final = "utm/containment-95"
POLICY_VERSION: Final = "1.0.0"
POLICY_ID: Final = f"{POLICY_NAME}@{POLICY_VERSION}"
"""How certificates and alerts name the policy: ``name@version``."""

K95_H: Final = math.sqrt(-2.0 * math.log(0.05))
"""95 % radius of a 2-D zero-mean Gaussian with equal axes, in sigmas (2.448): Rayleigh quantile."""
K95_V: Final = 1.959963984540054
"""95 % two-sided bound of a 1-D zero-mean Gaussian, in sigmas."""
K95_SPEED: Final = K95_H
"""Horizontal velocity error, read as 2-D like the position."""


@dataclass(frozen=True)
class SourceFigures:
    """What one source's accuracy fields are, under the policy.

    ``fields`` names them as the source does; ``kind`` says what they mean;
    ``to_category`` how a bridge turns them into the wire's F3411 categories.
    """

    source: str
    fields: tuple[str, ...]
    kind: FigureKind
    to_category: str


SOURCES: Final[tuple[SourceFigures, ...]] = (
    SourceFigures(
        "adsb",
        ("NACp", "GVA", "NACv"),
        CONTAINMENT_95,
        "one to one: F3411's categories are the NACp/GVA/NACv tables (NACp 0, GVA 0/3, NACv 0 -> unknown); "
        "NIC is an integrity containment, not an accuracy, and is not used",
    ),
    SourceFigures(
        "f3411",
        ("accuracy_h", "accuracy_v", "speed_accuracy"),
        CONTAINMENT_95,
        "as they are (MAVLink OPEN_DRONE_ID_LOCATION's MAV_ODID_*_ACC enums are the same, in the same order)",
    ),
    SourceFigures(
        "mavlink",
        ("GPS_RAW_INT.h_acc", "GPS_RAW_INT.v_acc", "GPS_RAW_INT.vel_acc", "UTM_GLOBAL_POSITION.h_acc/v_acc/vel_acc"),
        SIGMA_1,
        "scaled to 95 % (K95_H, K95_V, K95_SPEED), then the tightest category that covers it; 0 -> unknown",
    ),
    SourceFigures(
        "px4-ulog",
        ("vehicle_global_position.eph", "vehicle_global_position.epv", "vehicle_gps_position.s_variance_m_s"),
        SIGMA_1,
        "scaled to 95 % (K95_H, K95_V, K95_SPEED), then the tightest category that covers it",
    ),
)
"""Every source a bridge reads, and what its figures are (docs/uncertainty.md has the same table)."""


@dataclass(frozen=True)
class UncertaintyPolicy:
    """A named, versioned mapping from source figures to the paper's bounds.

    ``confidence`` is the containment the bounds are built to (0.95);
    ``bound_factor`` multiplies a category's upper bound to give ``b``,
    ``b_o`` (m) or ``v_b``, ``v_bo`` (m/s).  A change of either is a new
    ``version``: certificates name the version they were built under.
    """

    name: str
    version: str
    confidence: float
    bound_factor: float
    k95_h: float
    k95_v: float
    k95_speed: float
    sources: tuple[SourceFigures, ...]

    @property
    def id(self) -> str:
        """``name@version``, the string certificates and alerts carry."""
        return f"{self.name}@{self.version}"

    def source(self, name: str) -> SourceFigures:
        """The figures of source ``name`` (``adsb``, ``f3411``, ``mavlink``, ``px4-ulog``); ``KeyError`` if unknown."""
        for s in self.sources:
            if s.source == name:
                return s
        raise KeyError(f"no source {name!r} in {self.id} (sources: {', '.join(s.source for s in self.sources)})")

    def position_bound(self, accuracy_h: str | None, accuracy_v: str | None = None) -> float:
        """``b`` or ``b_o`` (m) from categories: the 95 % bound(s) times :attr:`bound_factor`.

        Horizontal only, or the 3-D ``hypot`` with ``accuracy_v``
        (:func:`utm.wire.accuracy.b_from_accuracy`); an unknown or open-ended
        category raises :class:`utm.errors.DomainError` naming the field.
        """
        return self.bound_factor * b_from_accuracy(accuracy_h, accuracy_v)

    def rate_bound(self, speed_accuracy: str | None) -> float:
        """``v_b`` or ``v_bo`` (m/s) from ``speed_accuracy``: its 95 % bound times :attr:`bound_factor`."""
        return self.bound_factor * v_b_from_accuracy(speed_accuracy)

    def describe(self) -> dict[str, object]:
        """A JSON-ready summary: what a certificate's provenance records."""
        return {
            "name": self.name,
            "version": self.version,
            "confidence": self.confidence,
            "bound_factor": self.bound_factor,
            "guarantee": (
                f"bounds are the sources' {self.confidence:.0%} containment figures "
                "(one-sigma figures scaled as Gaussian), not hard bounds: each holds at an instant "
                f"with probability >= {self.confidence:g} if the source is right; see docs/uncertainty.md"
            ),
        }


POLICY: Final = UncertaintyPolicy(
    name=POLICY_NAME,
    version=POLICY_VERSION,
    confidence=0.95,
    bound_factor=1.0,
    k95_h=K95_H,
    k95_v=K95_V,
    k95_speed=K95_SPEED,
    sources=SOURCES,
)
"""The policy every bridge, certificate and alert uses."""

# Bounded categories, tightest first (the tables of utm.wire.accuracy, so bridge and certifier agree).
_H: Final = tuple(sorted(HORIZONTAL_BOUND_M.items(), key=lambda kv: kv[1]))
_V: Final = tuple(sorted(VERTICAL_BOUND_M.items(), key=lambda kv: kv[1]))
_S: Final = tuple(sorted(SPEED_BOUND_MPS.items(), key=lambda kv: kv[1]))


def _covering(figure: float | None, table: tuple[tuple[str, float], ...], plus: str) -> str | None:
    # None, NaN, infinity and negatives are "unknown": a figure we cannot read cannot be placed.
    if figure is None or isinstance(figure, bool) or not math.isfinite(figure) or figure < 0:
        return None
    for name, bound in table:
        if figure < bound:  # F3411 reads a category as "< X"
            return name
    return plus  # larger than every bounded category: known, but uncertifiable


def h_category_from_95(figure_m: float | None) -> HorizontalAccuracy | None:
    """Tightest ``accuracy_h`` whose bound covers a 95 % horizontal figure (m); ``HA10NMPlus`` past 10 NM.

    ``None`` for an unknown figure (``None``, NaN, infinite or negative).
    """
    return _covering(figure_m, _H, "HA10NMPlus")  # type: ignore[return-value]


def v_category_from_95(figure_m: float | None) -> VerticalAccuracy | None:
    """Tightest ``accuracy_v`` whose bound covers a 95 % vertical figure (m); ``VA150mPlus`` past 150 m."""
    return _covering(figure_m, _V, "VA150mPlus")  # type: ignore[return-value]


def speed_category_from_95(figure_mps: float | None) -> SpeedAccuracy | None:
    """Tightest ``speed_accuracy`` whose bound covers a 95 % speed figure (m/s); ``SA10mpsPlus`` past 10 m/s."""
    return _covering(figure_mps, _S, "SA10mpsPlus")  # type: ignore[return-value]


def _scaled(sigma: float | None, k: float) -> float | None:
    if sigma is None or isinstance(sigma, bool) or not math.isfinite(sigma) or sigma < 0:
        return None
    return k * sigma


def h_category_from_sigma(sigma_m: float | None) -> HorizontalAccuracy | None:
    """``accuracy_h`` for a one-sigma horizontal figure (m): ``K95_H * sigma`` placed by :func:`h_category_from_95`.

    MAVLink's ``h_acc`` (mm, convert first), PX4's ``eph`` (m).  ``None``
    when unknown; a bridge maps the source's own "unknown" (MAVLink 0) to
    ``None`` before calling.
    """
    return h_category_from_95(_scaled(sigma_m, POLICY.k95_h))


def v_category_from_sigma(sigma_m: float | None) -> VerticalAccuracy | None:
    """``accuracy_v`` for a one-sigma vertical figure (m): ``K95_V * sigma`` (``v_acc``, ``epv``)."""
    return v_category_from_95(_scaled(sigma_m, POLICY.k95_v))


def speed_category_from_sigma(sigma_mps: float | None) -> SpeedAccuracy | None:
    """``speed_accuracy`` for a one-sigma speed figure (m/s): ``K95_SPEED * sigma`` (``vel_acc``, ULog speed)."""
    return speed_category_from_95(_scaled(sigma_mps, POLICY.k95_speed))


# ADS-B's own codes (DO-260B): F3411's categories are their tables, so the index is the code.
NACP_TO_HA: Final[tuple[HorizontalAccuracy, ...]] = (
    "HAUnknown",  # NACp 0: unknown or >= 10 NM
    "HA10NM",
    "HA4NM",
    "HA2NM",
    "HA1NM",
    "HA05NM",
    "HA03NM",
    "HA01NM",
    "HA005NM",
    "HA30m",
    "HA10m",
    "HA3m",
)
NACV_TO_SA: Final[tuple[SpeedAccuracy, ...]] = ("SAUnknown", "SA10mps", "SA3mps", "SA1mps", "SA03mps")
GVA_TO_VA: Final[tuple[VerticalAccuracy, ...]] = ("VAUnknown", "VA150m", "VA45m", "VAUnknown")  # GVA 3: reserved


def _code(table: tuple[str, ...], code: object) -> str | None:
    if isinstance(code, int) and not isinstance(code, bool) and 0 <= code < len(table):
        return table[code]
    return None


def h_category_from_nacp(nacp: object) -> HorizontalAccuracy | None:
    """``accuracy_h`` of an ADS-B NACp code (0-11; 0 -> ``HAUnknown``); ``None`` for anything else."""
    return _code(NACP_TO_HA, nacp)  # type: ignore[return-value]


def v_category_from_gva(gva: object) -> VerticalAccuracy | None:
    """``accuracy_v`` of an ADS-B GVA code (0-3; 0 and 3 -> ``VAUnknown``); ``None`` for anything else."""
    return _code(GVA_TO_VA, gva)  # type: ignore[return-value]


def speed_category_from_nacv(nacv: object) -> SpeedAccuracy | None:
    """``speed_accuracy`` of an ADS-B NACv code (0-4; 0 -> ``SAUnknown``); ``None`` for anything else."""
    return _code(NACV_TO_SA, nacv)  # type: ignore[return-value]
