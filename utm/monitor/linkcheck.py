"""Link reports per broadcaster and ``assumption_violated`` alerts per certificate relying on a link.

A certificate of ``i <- j`` relies on ``j``'s broadcast link as written in
its inputs (``T_s``, ``tau_dm``, ``theta_m``).  The monitor receives the same
broadcasts the ownships do, so it uses its own reception of ``j`` as the
measurement of that link (an approximation: an ownship's radio may fare
worse than the monitor's network path, and it may fare better).

A certificate enters ``assumption_violated`` when the loss (late packets
counted as lost) is above ``theta_m`` with confidence (Wilson bound, see
:mod:`utm.monitor.linkhealth`), or when the track has been silent longer
than :func:`utm.monitor.config.stale_after_s` allows.  It leaves once the
point estimate of the loss is back at or below ``theta_m`` and the track is
not stale — the gap between the two criteria is the hysteresis.  An alert
is emitted on entry, again when a new reason appears, and a ``clear`` on
leaving (or when the certificate stops being in force).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from utm.monitor.alerts import AlertEvent, alert_id
from utm.monitor.config import stale_after_array

if TYPE_CHECKING:
    from utm.monitor.engine import MonitorEngine

__all__ = ["LinkCheck", "LinkChecker", "LinkReportRecord"]


@dataclass(frozen=True)
class LinkReportRecord:
    """Measured link of one broadcaster (mirrors the wire ``LinkReport``; times in s, ns since the epoch)."""

    vehicle_id: str
    window_s: float
    samples: int
    interval_mean_s: float | None
    loss_rate: float | None
    delay_p50_s: float | None
    delay_p99_s: float | None
    delay_max_s: float | None
    stale: bool
    last_seq: int
    measured_at_ns: int


@dataclass
class LinkCheck:
    """Assumption alerts of one check; the per-broadcaster reports are built on first access (100,000 objects
    cost more than the check itself, and most checks only need the alerts)."""

    alerts: list[AlertEvent]
    _build: Callable[[], list[LinkReportRecord]] = field(repr=False)
    _reports: list[LinkReportRecord] | None = field(default=None, repr=False)

    @property
    def reports(self) -> list[LinkReportRecord]:
        if self._reports is None:
            self._reports = self._build()
        return self._reports


def _nones(a: npt.NDArray[np.float64]) -> list[float | None]:
    """Floats, with NaN and infinities as ``None``."""
    return [x if math.isfinite(x) else None for x in a.tolist()]


class LinkChecker:
    """Keeps which certificates are in ``assumption_violated`` and why."""

    def __init__(self, engine: MonitorEngine) -> None:
        self.engine = engine
        self.state: dict[str, frozenset[str]] = {}

    def check(self, now_ns: int) -> LinkCheck:
        eng = self.engine
        cfg, tracks, params, links = eng.config, eng.tracks, eng.params, eng.links
        n = len(tracks)
        rows = np.flatnonzero(tracks.has_state[:n] & (links.count[:n] > 0))
        declared = params.complete[rows]
        v = params.values
        stale_after = np.where(
            declared,
            stale_after_array(
                v["T_s"][rows], v["theta_m"][rows], v["tau_dm"][rows], cfg.stale_alpha, cfg.stale_tolerance_s
            ),
            cfg.default_stale_s,
        )
        silent = (now_ns - tracks.recv_ns[rows]) * 1e-9
        stale = silent > stale_after
        ids = tracks.ids

        def build() -> list[LinkReportRecord]:
            stats = links.stats(rows)
            cols = [
                _nones(a)
                for a in (
                    stats.interval_mean_s,
                    stats.loss_rate,
                    stats.delay_p50_s,
                    stats.delay_p99_s,
                    stats.delay_max_s,
                )
            ]
            window = np.nan_to_num(stats.window_s).tolist()
            samples, last_seq, stale_l = stats.samples.tolist(), stats.last_seq.tolist(), stale.tolist()
            return [
                LinkReportRecord(
                    vehicle_id=ids[r],
                    window_s=window[k],
                    samples=samples[k],
                    interval_mean_s=cols[0][k],
                    loss_rate=cols[1][k],
                    delay_p50_s=cols[2][k],
                    delay_p99_s=cols[3][k],
                    delay_max_s=cols[4][k],
                    stale=stale_l[k],
                    last_seq=last_seq[k],
                    measured_at_ns=now_ns,
                )
                for k, r in enumerate(rows.tolist())
            ]

        return LinkCheck(alerts=self._certificate_alerts(now_ns), _build=build)

    def _certificate_alerts(self, now_ns: int) -> list[AlertEvent]:
        eng = self.engine
        cfg, certs, tracks = eng.config, eng.certs, eng.tracks
        idx = certs.in_force(now_ns)
        idx = idx[tracks.has_state[certs.obs_row[idx]]] if idx.size else idx
        alerts: list[AlertEvent] = []
        current: dict[str, tuple[int, frozenset[str], str, dict[str, tuple[float, float]]]] = {}
        if idx.size:
            combo = np.column_stack([certs.obs_row[idx], certs.T_s[idx], certs.tau_dm[idx], certs.theta_m[idx]])
            uniq, inverse = np.unique(combo, axis=0, return_inverse=True)
            inverse = inverse.reshape(-1)
            rows = uniq[:, 0].astype(np.intp)
            T_s, tau, theta = uniq[:, 1], uniq[:, 2], uniq[:, 3]
            limit = stale_after_array(T_s, theta, tau, cfg.stale_alpha, cfg.stale_tolerance_s)
            a = eng.links.assess(
                rows,
                tracks.recv_ns[rows],
                now_ns,
                tau + cfg.delay_tolerance_s,
                theta,
                limit,
                cfg.link_z,
                cfg.link_min_span,
            )
            p99 = eng.links.stats(rows).delay_p99_s
            for c, u in zip(idx.tolist(), inverse.tolist(), strict=True):
                cert_id = certs.records[c].certificate_id
                reasons: set[str] = set()
                if a.loss_violated[u]:
                    reasons.add("loss")
                if a.delay_violated[u]:
                    reasons.add("delay")
                if a.stale[u]:
                    reasons.add("stale")
                held = self.state.get(cert_id)
                if held is not None and not reasons and (held & {"loss", "delay"}) and a.loss_rate[u] > theta[u]:
                    # hysteresis: entered on the confidence bound, left only on the point estimate
                    reasons = set(held) - {"stale"}
                detail = (
                    f"loss {a.loss_rate[u]:.3f} (late {a.late_rate[u]:.3f}) vs theta_m {theta[u]:g}; "
                    f"silent {a.silent_s[u]:.2f} s; tau_dm {tau[u]:g} s, T_s {T_s[u]:g} s"
                )
                values = {
                    "loss": (float(a.loss_rate[u]), float(theta[u])),
                    "delay": (float(np.nan_to_num(p99[u])), float(tau[u])),
                    "stale": (float(a.silent_s[u]), float(limit[u])),
                }
                current[cert_id] = (c, frozenset(reasons), detail, values)
        for cert_id, (c, now_reasons, detail, values) in sorted(current.items()):
            held = self.state.get(cert_id)
            for reason in sorted(now_reasons - (held or frozenset())):
                measured, certified = values[reason]
                alerts.append(
                    self._alert(c, "assumption_violated", now_ns, f"{reason}: {detail}", reason, measured, certified)
                )
            if now_reasons:
                self.state[cert_id] = now_reasons
            elif held is not None:
                alerts.append(self._alert(c, "clear", now_ns, f"link assumptions hold again: {detail}"))
                del self.state[cert_id]
        for cert_id in sorted(set(self.state) - set(current)):
            del self.state[cert_id]
            c = next((k for k, rec in enumerate(certs.records) if rec.certificate_id == cert_id), None)
            if c is not None:
                alerts.append(
                    self._alert(c, "clear", now_ns, "assumption alert closed: certificate no longer in force")
                )
        return alerts

    def _alert(
        self,
        c: int,
        kind: str,
        now_ns: int,
        detail: str,
        assumption: str | None = None,
        measured: float | None = None,
        certified: float | None = None,
    ) -> AlertEvent:
        eng = self.engine
        rec = eng.certs.records[c]
        own, obs = int(eng.certs.own_row[c]), int(eng.certs.obs_row[c])
        e_norm = None
        ev = eng._last_eval
        if len(ev):
            key = np.int64(own) * (1 << 32) + obs
            p = int(np.searchsorted(ev.key, key))
            if p < len(ev) and ev.key[p] == key:
                e_norm = float(ev.e_norm[p])
        return AlertEvent(
            alert_id=alert_id(kind, rec.ownship_id, rec.obstacle_id, now_ns, f"link:{rec.certificate_id}:{assumption}"),
            kind=kind,
            ownship_id=rec.ownship_id,
            obstacle_id=rec.obstacle_id,
            e_o_norm=e_norm,
            radius=rec.r_s + rec.r_o,
            r_s=rec.r_s,
            certificate_id=rec.certificate_id,
            ownship_data_age_s=eng.age_s(own, now_ns),
            obstacle_data_age_s=eng.age_s(obs, now_ns),
            eval_time_ns=now_ns,
            detail=detail,
            assumption=assumption,
            measured=measured,
            certified=certified,
        )
