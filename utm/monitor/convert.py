"""Engine records to wire messages (:mod:`utm.wire`), at the service boundary."""

from __future__ import annotations

import math

from utm.monitor.alerts import AlertEvent, alert_id
from utm.monitor.linkcheck import LinkReportRecord
from utm.wire import Alert, LinkReport

__all__ = ["to_wire_alert", "to_wire_link_report"]


def _finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def to_wire_alert(a: AlertEvent) -> Alert:
    """The wire :class:`~utm.wire.Alert` of an engine alert (non-finite numbers become ``null``)."""
    return Alert(
        alert_id=a.alert_id,
        kind=a.kind,  # type: ignore[arg-type]  # engine kinds are the wire's AlertKind
        ownship_id=a.ownship_id,
        obstacle_id=a.obstacle_id,
        e_o_norm=_finite(a.e_o_norm),
        radius=_finite(a.radius),
        r_s=_finite(a.r_s),
        certificate_id=a.certificate_id,
        ownship_data_age_s=_finite(a.ownship_data_age_s),
        obstacle_data_age_s=_finite(a.obstacle_data_age_s),
        eval_time_ns=a.eval_time_ns,
        detail=a.detail[:4096],
        assumption=a.assumption,  # type: ignore[arg-type]
        measured=_finite(a.measured),
        certified=_finite(a.certified),
        uncertainty_policy=a.uncertainty_policy,
    )


def to_wire_link_report(r: LinkReportRecord) -> LinkReport:
    """The wire :class:`~utm.wire.LinkReport` of a measured link."""
    return LinkReport(
        vehicle_id=r.vehicle_id,
        window_s=max(0.0, r.window_s),
        samples=r.samples,
        interval_mean_s=_finite(r.interval_mean_s),
        loss_rate=min(1.0, max(0.0, r.loss_rate or 0.0)),
        delay_p50_s=_finite(r.delay_p50_s),
        delay_p99_s=_finite(r.delay_p99_s),
        delay_max_s=_finite(r.delay_max_s),
        stale=r.stale,
        last_seq=r.last_seq if r.last_seq >= 0 else None,
        measured_at_ns=r.measured_at_ns,
    )


def explicit_clear(ownship_id: str, obstacle_id: str | None, now_ns: int, why: str, detail: str) -> Alert:
    """A ``clear`` no evaluation produced: a conflict open before a restart, or left by a departed worker,
    that nobody found again (``why`` enters the deterministic id, ``detail`` says what happened)."""
    return Alert(
        alert_id=alert_id("clear", ownship_id, obstacle_id or "", now_ns, why),
        kind="clear",
        ownship_id=ownship_id,
        obstacle_id=obstacle_id,
        e_o_norm=None,
        radius=None,
        r_s=None,
        certificate_id=None,
        ownship_data_age_s=None,
        obstacle_data_age_s=None,
        eval_time_ns=now_ns,
        detail=detail,
    )
