"""The audit report's data: per pair and certificate period, per broadcaster and flight segment.

Distances in m, durations in s, times in ns since the Unix epoch (``None``
bounds: before / after the recording).  :class:`AuditReport.to_dict` is the
JSON output.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "VERDICT_RANK",
    "AuditReport",
    "BroadcasterReport",
    "CertificateLine",
    "LinkSegment",
    "PairPeriod",
    "PairReport",
    "PairSeries",
    "RadiusStep",
]

FloatArray = npt.NDArray[np.float64]

VERDICT_RANK = {"no data": 0, "clear": 1, "uncertified": 2, "advisory": 3, "violation": 4, "collision": 5}
"""Verdicts from best to worst; a pair's verdict is the worst of its periods."""


@dataclass(frozen=True)
class RadiusStep:
    """One period of the plot's radius lines, in s since the recording's first message."""

    t_from_s: float
    t_until_s: float
    r_s_plus_r_o: float | None
    r_m_plus_r_o: float | None
    certificate_id: str | None


@dataclass(frozen=True)
class PairSeries:
    """Time series of one pair for the plots; times in s since the recording's first message."""

    t_e_o: FloatArray
    e_o: FloatArray
    t_true: FloatArray
    d_true: FloatArray
    t_alerts: FloatArray
    e_o_alerts: FloatArray
    kinds_alerts: tuple[str, ...]
    steps: tuple[RadiusStep, ...] = ()


@dataclass(frozen=True)
class PairPeriod:
    """One directed pair while one certificate was in force (``certificate_id None``: none was).

    ``margin`` = ``min_e_o - r_s_plus_r_o`` (negative: the estimate crossed
    the radius); ``true_margin`` = ``min_true_distance - r_m_plus_r_o``.
    """

    certificate_id: str | None
    from_ns: int | None
    until_ns: int | None
    ended_by: str
    verdict: str
    r_s: float | None
    r_s_plus_r_o: float | None
    r_m_plus_r_o: float | None
    e_o_samples: int
    min_e_o: float | None
    min_e_o_at_ns: int | None
    margin: float | None
    e_o_below_radius: bool | None
    min_e_o_alerted: float | None
    alerts_by_kind: dict[str, int]
    first_violation_ns: int | None
    advisory_s: float
    violation_s: float
    min_true_distance: float | None
    min_true_distance_at_ns: int | None
    true_margin: float | None
    true_below_r_m_plus_r_o: bool | None
    notes: tuple[str, ...] = ()
    proof_margin: float | None = None
    """Theorem A on the recorded broadcasts (:mod:`utm.audit.proof`, m): ``>= 0`` proves the pair apart
    from the first to the last ownship broadcast of the period; ``None`` without the inputs."""
    proof_margin_at_ns: int | None = None


@dataclass(frozen=True)
class PairReport:
    """Audit of one directed pair.

    ``verdict`` is the worst over ``periods``; the radius figures
    (``certificate_id``, ``r_s`` ... ``true_below_r_m_plus_r_o``) are those of
    that **deciding** period (the worst, ties broken by the smallest
    margin), each judged against the certificate in force then.  Alert
    counts, ``advisory_s``, ``violation_s``, ``first_violation_ns`` and
    ``open_at_end`` cover the whole recording.
    """

    ownship_id: str
    obstacle_id: str
    verdict: str
    certificate_id: str | None
    certificate_ids: tuple[str, ...]
    r_s: float | None
    r_s_plus_r_o: float | None
    r_m_plus_r_o: float | None
    min_e_o: float | None
    min_e_o_at_ns: int | None
    margin: float | None
    e_o_below_radius: bool | None
    min_e_o_alerted: float | None
    alerts_by_kind: dict[str, int]
    first_violation_ns: int | None
    advisory_s: float
    violation_s: float
    open_at_end: str | None
    min_true_distance: float | None
    min_true_distance_at_ns: int | None
    true_below_r_m_plus_r_o: bool | None
    periods: tuple[PairPeriod, ...] = ()
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class LinkSegment:
    """One broadcaster between two restarts, against the certificates relying on its link then (s, fractions)."""

    index: int
    first_seq: int
    last_seq: int
    from_ns: int
    until_ns: int
    samples: int
    interval_s: float | None
    loss_rate: float | None
    delay_p50_s: float | None
    delay_p99_s: float | None
    delay_max_s: float | None
    certificate_ids: tuple[str, ...]
    certified_T_s: float | None
    certified_theta_m: float | None
    certified_tau_dm: float | None
    monitor_max_loss_rate: float | None
    exceeded: tuple[str, ...]
    longest_run: int = 0
    """Most consecutive sequence numbers missing between two received packets."""
    max_held_age_s: float | None = None
    """Oldest the newest received packet got before a newer one arrived (s): the held age of formula 2."""
    certified_n_max: float | None = None
    certified_age_bound_s: float | None = None


@dataclass(frozen=True)
class BroadcasterReport:
    """Measured link of one broadcaster: pooled over its ``segments`` (flights between restarts).

    ``exceeded`` is the union of the segments' findings, each segment judged
    against its own certificates; ``certified_*`` are the strictest values
    over the segments.
    """

    vehicle_id: str
    samples: int
    interval_s: float | None
    loss_rate: float | None
    delay_p50_s: float | None
    delay_p99_s: float | None
    delay_max_s: float | None
    certified_T_s: float | None
    certified_theta_m: float | None
    certified_tau_dm: float | None
    monitor_max_loss_rate: float | None
    exceeded: tuple[str, ...]
    restarts: int = 0
    segments: tuple[LinkSegment, ...] = ()
    longest_run: int = 0
    max_held_age_s: float | None = None
    certified_n_max: float | None = None
    certified_age_bound_s: float | None = None


@dataclass(frozen=True)
class CertificateLine:
    """One certificate and when it was in force (ns; ``None`` = already before / still after the recording)."""

    certificate_id: str
    ownship_id: str
    obstacle_id: str
    r_s: float
    r_s_plus_r_o: float
    in_force_from_ns: int | None
    in_force_until_ns: int | None
    ended_by: str


@dataclass
class AuditReport:
    """The whole audit; :meth:`to_dict` is the JSON output."""

    files: tuple[str, ...]
    airspace: str
    formula: str
    service_version: str
    start_ns: int | None
    end_ns: int | None
    messages: int
    pairs: list[PairReport]
    broadcasters: list[BroadcasterReport]
    certificates: list[CertificateLine]
    alerts_by_kind: dict[str, int]
    rejections_by_kind: dict[str, int]
    undecodable_by_kind: dict[str, int]
    recorder_dropped: int | None
    method: dict[str, str]
    series: dict[tuple[str, str], PairSeries] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        doc = asdict(self)
        doc.pop("series")
        return doc
