"""Configuration of the conflict monitor's pure engine (no I/O, no environment).

Every threshold is in SI units.  The service layer builds one
:class:`MonitorConfig` from :class:`utm.settings.Settings` (or from CLI
options) and passes it down; the engine never reads the environment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "Airspace",
    "MonitorConfig",
    "RadiusPolicy",
    "ThresholdMode",
    "stale_after_array",
    "stale_after_s",
    "stale_false_alarm_per_hour",
]

ThresholdMode = Literal["held_age", "fixed"]
"""``held_age`` (default): judge each directed pair against Theorem A' of ``docs/formula2.md``,
``R = S + b + b_o + v_m a_own + v_o a_o`` with the two held ages at evaluation time (plus
``age_margin_s``), which needs no assumption on loss.  ``fixed``: against ``r_s + r_o`` of the
radius in force (the behaviour before formula 2; sound only if the link keeps its assumptions)."""

RadiusPolicy = Literal["certificate", "recompute"]
"""``certificate``: judge each directed pair against ``r_s + r_o`` of the
certificate in force.  ``recompute``: judge against the radius recomputed
now from the registry's current inputs with :func:`utm.core.certify_pairs`."""


@dataclass(frozen=True)
class Airspace:
    """Extent of the airspace in its local ENU frame (m).

    A position is inside when it lies in the box ``[lo, hi]`` on every axis
    and, if ``max_range_m`` is set, within that horizontal distance of the
    origin.  Anything else is rejected as ``out_of_airspace``.
    """

    east_m: tuple[float, float] = (-50_000.0, 50_000.0)
    north_m: tuple[float, float] = (-50_000.0, 50_000.0)
    up_m: tuple[float, float] = (-500.0, 10_000.0)
    max_range_m: float | None = None


@dataclass(frozen=True)
class MonitorConfig:
    """Thresholds of classification, hysteresis, validation and link health.

    Classification of a directed pair against its violation threshold ``R`` (m):
    under ``threshold="held_age"`` Theorem A' (``docs/formula2.md``)

        R = S + b + b_o + v_m (a_own + age_margin_s) + v_o (a_o + age_margin_s),

    ``S = sqrt((r_m + r_o)^2 + r_v^2)``, with ``a_own``/``a_o`` the ages (s) of
    the held ownship and obstacle broadcasts at evaluation time (evaluation
    time minus send time); under ``threshold="fixed"`` ``R = r_s + r_o``.

    - violation when ``||e_o|| < R`` (held_age: the true filtered distance may be
      below ``S``, so Proposition 2 no longer proves the pair apart; fixed: the
      certificate's guarantee no longer holds);
    - advisory when ``||e_o|| < R (1 + advisory_frac) + advisory_m``;
    - clear otherwise.

    Hysteresis: a level is entered as soon as its threshold is crossed
    (escalation is never delayed), and left only once ``||e_o||`` is at least
    ``max(hysteresis_m, hysteresis_frac * threshold)`` above that level's
    entry threshold **and** the pair has spent ``min_dwell_s`` in its
    current state.
    """

    policy: RadiusPolicy = "certificate"
    threshold: ThresholdMode = "held_age"
    age_margin_s: float = 0.0
    """Added to both held ages under ``held_age`` (s): the time until the next evaluation, so that a
    quiet cycle also covers the time between two evaluations.  The service sets it to its period."""
    advisory_frac: float = 0.5
    advisory_m: float = 0.0
    hysteresis_frac: float = 0.05
    hysteresis_m: float = 0.5
    min_dwell_s: float = 1.0
    uncertified_proximity_m: float = 100.0
    """Pairs lacking a valid certificate closer than this (m) raise ``uncertified``."""
    clock_tolerance_s: float = 0.5
    """Send times more than this ahead of the receive time are rejected as ``future``."""
    airspace: Airspace = field(default_factory=Airspace)
    replay_window: int = 64
    """Sequence numbers remembered per vehicle for duplicate/replay detection (<= 64)."""
    track_expiry_s: float = 60.0
    """A track silent for longer is left out of conflict evaluation (it is still reported stale)."""
    link_window: int = 64
    """Received samples kept per broadcaster for link statistics (memory: 24 B each)."""
    link_z: float = 3.0
    """One-sided z of the Wilson lower bound used to declare loss above ``theta_m``."""
    delay_tolerance_s: float = 0.05
    """A packet counts as late (lost, Remark 3) only beyond ``tau_dm`` plus this: the monitor's own path and
    scheduling add delay the broadcaster's link does not have."""
    link_min_span: int = 20
    """Fewest sequence numbers spanned before loss can be judged at all."""
    stale_alpha: float = 1e-6
    """Accepted probability that a link within its assumptions looks stale (see :func:`stale_after_s`)."""
    stale_tolerance_s: float = 0.5
    default_stale_s: float = 5.0
    """Silence (s) after which a broadcaster with no declared link is reported stale."""
    align_ownship_time: bool = True
    """Under ``threshold="fixed"``: judge an ownship estimate against the obstacle estimate held at its send
    time (see utm.monitor.history).  Not used under ``held_age``, whose ownship age term covers the delay."""
    history_depth: int = 32
    """Slots of track history per vehicle (memory: 40 B each); with ``history_step_s`` it spans the longest delay."""
    history_step_s: float = 0.1
    """Bucket of the track history (s); alignment is exact to within this much hold time."""
    max_rejections_kept: int = 10_000
    """Bound on the rejection records kept for the recorder between two drains."""
    plausibility: bool = True
    """Refuse as ``implausible`` a state its held track cannot have reached (docs/monitor.md, "Anti-lockout")."""
    plausible_speed_mps: float = 150.0
    """Speed bound (m/s) of the gate for a vehicle without complete registered bounds (unregistered, incomplete)."""
    plausible_noise_m: float = 100.0
    """Noise bound (m) of the gate for such a vehicle (HA30m is 30 m; HA0.05NM 92.6 m)."""
    plausibility_margin_m: float = 10.0
    """Added to every reach of the gate (m): the monitor's own rounding and conversions."""
    plausibility_slack: float = 1.2
    """Factor on the speed terms of the gate: registered bounds are declared, not measured."""

    def __post_init__(self) -> None:
        for name in (
            "advisory_frac",
            "advisory_m",
            "hysteresis_frac",
            "hysteresis_m",
            "min_dwell_s",
            "uncertified_proximity_m",
            "clock_tolerance_s",
            "delay_tolerance_s",
            "track_expiry_s",
            "stale_tolerance_s",
            "default_stale_s",
            "age_margin_s",
            "plausible_speed_mps",
            "plausible_noise_m",
            "plausibility_margin_m",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.policy not in ("certificate", "recompute"):
            raise ValueError(f"policy must be 'certificate' or 'recompute', got {self.policy!r}")
        if self.threshold not in ("held_age", "fixed"):
            raise ValueError(f"threshold must be 'held_age' or 'fixed', got {self.threshold!r}")
        if not (math.isfinite(self.plausibility_slack) and self.plausibility_slack >= 1):
            raise ValueError(f"plausibility_slack must be finite and >= 1, got {self.plausibility_slack!r}")
        if not 1 <= self.replay_window <= 64:
            raise ValueError("replay_window must be in [1, 64]")
        if self.link_window < 4:
            raise ValueError("link_window must be >= 4")
        if not 0 < self.stale_alpha < 1:
            raise ValueError("stale_alpha must be in (0, 1)")


def stale_after_s(T_s: float, theta_m: float, tau_dm: float, alpha: float, tolerance_s: float) -> float:
    """Longest silence (s) a link within its certified assumptions shows with probability ``>= 1 - alpha``.

    Assumption 2: a packet every ``T_s``, each lost with probability
    ``theta <= theta_m`` independently, each delivered after
    ``0 < tau_d <= tau_dm``.  Two consecutive deliveries of packets ``k`` and
    ``k + m + 1`` (``m`` losses between) are at most
    ``(m + 1) T_s + tau_dm`` apart (earliest delivery of the first, latest
    of the second).  ``P(m >= k) = theta^k <= theta_m^k``, so with
    ``k = ceil(log(alpha) / log(theta_m))`` losses in a row
    ``P(silence > (k + 1) T_s + tau_dm) <= alpha``.  The result is never
    below the averaged model's mean hold ``T_s / (1 - theta_m) + tau_dm``
    (the term behind ``r_e``), and ``tolerance_s`` covers scheduling jitter.
    For ``theta_m = 0`` the bound is ``T_s + tau_dm + tolerance_s``.
    """
    k = 0 if theta_m <= 0.0 else max(0, math.ceil(math.log(alpha) / math.log(theta_m)))
    bound = (k + 1) * T_s + tau_dm
    mean_hold = T_s / (1.0 - theta_m) + tau_dm
    return max(bound, mean_hold) + tolerance_s


def stale_after_array(
    T_s: npt.NDArray[np.float64],
    theta_m: npt.NDArray[np.float64],
    tau_dm: npt.NDArray[np.float64],
    alpha: float,
    tolerance_s: float,
) -> npt.NDArray[np.float64]:
    """:func:`stale_after_s` over arrays of link assumptions (s)."""
    theta = np.clip(theta_m, 0.0, 1.0 - 1e-12)
    with np.errstate(divide="ignore"):
        k = np.where(theta > 0, np.ceil(np.log(alpha) / np.log(np.where(theta > 0, theta, 0.5))), 0.0)
    bound = (np.maximum(k, 0.0) + 1.0) * T_s + tau_dm
    mean_hold = T_s / (1.0 - theta) + tau_dm
    return np.asarray(np.maximum(bound, mean_hold) + tolerance_s, dtype=np.float64)


def stale_false_alarm_per_hour(alpha: npt.ArrayLike, T_s: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Probability that the stale bound of :func:`stale_after_s` fires at least once in a flight hour.

    ``alpha`` bounds the chance that one gap between two deliveries exceeds
    the bound; a flight hour holds ``N = 3600 / T_s`` gaps (at most), so
    ``1 - (1 - alpha)^N`` (union of independent gaps; computed with log1p so
    small ``alpha`` keeps its digits).
    """
    a = np.asarray(alpha, dtype=np.float64)
    n = 3600.0 / np.asarray(T_s, dtype=np.float64)
    return np.asarray(-np.expm1(n * np.log1p(-a)), dtype=np.float64)
