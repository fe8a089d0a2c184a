"""Link reports per broadcaster and ``assumption_violated`` alerts per certificate relying on a link.

A certificate of ``i <- j`` relies on ``j``'s broadcast link as written in
its inputs (``T_s``, ``tau_dm``, ``theta_m``).  The monitor receives the same
broadcasts the ownships do, so it uses its own reception of ``j`` as the
measurement of that link (an approximation: an ownship's radio may fare
worse than the monitor's network path, and it may fare better).

``tau_dm`` is a bound on the transport delay (receive minus send time) of
every packet that counts as received (:data:`utm.core.TAU_DM_MEANING`).

**Formula 1 certificates** (statistical checks).  A certificate enters
``assumption_violated`` when the loss (late packets counted as lost) is
above ``theta_m`` with confidence (Wilson bound, see
:mod:`utm.monitor.linkhealth`), or when the track has been silent longer
than :func:`utm.monitor.config.stale_after_s` allows.  It leaves once the
point estimate of the loss is back at or below ``theta_m`` and the track is
not stale — the gap between the two criteria is the hysteresis.  The stale
bound errs on a link within its assumptions with probability ``alpha`` per
gap between deliveries, so ``1 - (1 - alpha)^(3600 / T_s)`` per flight hour
(:func:`utm.monitor.config.stale_false_alarm_per_hour`, in every report).

**Formula 2 certificates** (``n_max`` stated; deterministic checks, at once):

- ``run``: more than ``n_max`` consecutive sequence numbers of the obstacle
  went missing between two accepted packets since the previous check;
- ``age``: the held obstacle data is older than the certificate's
  ``age_bound_s`` plus ``delay_tolerance_s`` (it holds only below that).

On a link within its assumptions (independent loss ``<= theta_m``) ``run``
fires exactly when a run longer than ``n_max`` happens: its false-alarm rate
per flight hour is the certificate's ``run_probability_per_hour``.  ``age``
does not fire at all on such a link (Theorem B's age bound; the tolerance
covers the monitor's own path).  Each rule leaves at the first check at
which it no longer holds.

An alert is emitted on entry, again when a new reason appears, and a
``clear`` on leaving (or when the certificate stops being in force).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from utm.monitor.alerts import AlertEvent, alert_id
from utm.monitor.config import stale_after_array, stale_false_alarm_per_hour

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
    longest_run: int = 0
    """Longest run of missing sequence numbers since the previous check."""
    stale_false_alarm_per_hour: float | None = None
    """Probability that the stale bound of the declared link fires in a flight hour on a link within its
    assumptions (``None`` without a declared link); formula 2 certificates state theirs per certificate."""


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


_WIRE_ASSUMPTION = {"run": "loss", "age": "stale"}
"""Formula 2's rules as the wire's assumption kinds (the detail names the rule: ``run: ...``, ``age: ...``)."""


def _nones(a: npt.NDArray[np.float64]) -> list[float | None]:
    """Floats, with NaN and infinities as ``None``."""
    return [x if math.isfinite(x) else None for x in a.tolist()]


class LinkChecker:
    """Keeps which certificates are in ``assumption_violated`` and why."""

    def __init__(self, engine: MonitorEngine) -> None:
        self.engine = engine
        self.state: dict[str, frozenset[str]] = {}
        self.runs: npt.NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        """Longest run of missing sequence numbers per track row in the interval before the last check."""

    def check(self, now_ns: int) -> LinkCheck:
        eng = self.engine
        cfg, tracks, params, links = eng.config, eng.tracks, eng.params, eng.links
        n = len(tracks)
        self.runs = links.take_runs()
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
        runs = self.runs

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
            run_l = runs[rows].tolist() if runs.size else [0] * rows.size
            fa = np.where(declared, stale_false_alarm_per_hour(cfg.stale_alpha, v["T_s"][rows]), np.nan)
            fa_l = _nones(fa)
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
                    longest_run=run_l[k],
                    stale_false_alarm_per_hour=fa_l[k],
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
        formula2 = np.isfinite(certs.n_max[idx]) if idx.size else np.zeros(0, dtype=bool)
        self._held_age_reasons(idx[formula2], now_ns, current)
        idx = idx[~formula2]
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
        self._accuracy_reasons(current)
        for cert_id, (c, now_reasons, detail, values) in sorted(current.items()):
            held = self.state.get(cert_id)
            for reason in sorted(now_reasons - (held or frozenset())):
                measured, certified = values[reason]
                kind = _WIRE_ASSUMPTION.get(reason, reason)
                alerts.append(
                    self._alert(c, "assumption_violated", now_ns, f"{reason}: {detail}", kind, measured, certified)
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

    def _accuracy_reasons(
        self, current: dict[str, tuple[int, frozenset[str], str, dict[str, tuple[float, float]]]]
    ) -> None:
        """Add ``accuracy`` where a certificate's bounds came from source figures and the obstacle now reports worse.

        Such a certificate (``uncertainty_policy`` set, :mod:`utm.wire.uncertainty`) took ``b_o`` and
        ``v_bo`` from the obstacle's own F3411 categories; if its latest state's horizontal or speed
        category is looser (or unbounded), the certificate's noise bounds no longer describe it.  A
        state that reports no category says nothing and raises nothing.
        """
        eng = self.engine
        certs, tracks = eng.certs, eng.tracks
        for cert_id, (c, reasons, detail, values) in list(current.items()):
            rec = certs.records[c]
            if rec.uncertainty_policy is None or rec.b_o is None:
                continue
            h, sp = (float(x) for x in tracks.accuracy[int(certs.obs_row[c])])
            bad_h = not math.isnan(h) and h > rec.b_o
            bad_s = rec.v_bo is not None and not math.isnan(sp) and sp > rec.v_bo
            if not (bad_h or bad_s):
                continue
            measured, certified = (h, rec.b_o) if bad_h else (sp, float(rec.v_bo or 0.0))
            text = (
                f"accuracy: the obstacle reports a horizontal bound of {h:g} m and a speed bound of {sp:g} m/s, "
                f"the certificate's b_o {rec.b_o:g} m and v_bo {rec.v_bo if rec.v_bo is not None else float('nan'):g} "
                f"m/s came from its figures under {rec.uncertainty_policy}"
            )
            current[cert_id] = (
                c,
                reasons | {"accuracy"},
                f"{detail}; {text}",
                {**values, "accuracy": (measured, certified)},
            )

    def _held_age_reasons(
        self,
        idx: npt.NDArray[np.intp],
        now_ns: int,
        current: dict[str, tuple[int, frozenset[str], str, dict[str, tuple[float, float]]]],
    ) -> None:
        """Reasons of formula 2 certificates ``idx``: a loss run beyond ``n_max``, a held age beyond the bound."""
        if idx.size == 0:
            return
        eng = self.engine
        certs, cfg = eng.certs, eng.config
        obs = certs.obs_row[idx]
        run = self.runs[obs] if self.runs.size else np.zeros(idx.size, dtype=np.int64)
        n_max = certs.n_max[idx]
        age = (now_ns - eng.tracks.send_ns[obs]) * 1e-9
        bound = certs.age_bound_s[idx]
        run_bad = run > n_max
        # a formula 2 record without its age bound is judged on runs only
        age_bad = np.isfinite(bound) & (age > bound + cfg.delay_tolerance_s)
        p_run = certs.run_probability_per_hour[idx]
        for k, c in enumerate(idx.tolist()):
            reasons = {"run"} if run_bad[k] else set()
            if age_bad[k]:
                reasons.add("age")
            p = f"{p_run[k]:.3g}" if np.isfinite(p_run[k]) else "unstated"
            detail = (
                f"{int(run[k])} sequence numbers missing in a row vs n_max {int(n_max[k])}; "
                f"held age {age[k]:.3f} s vs age bound {bound[k]:.3f} s (+ tolerance {cfg.delay_tolerance_s:g} s); "
                f"T_s {certs.T_s[c]:g} s, tau_dm {certs.tau_dm[c]:g} s; false alarms on a link within its "
                f"assumptions: run probability {p} per flight hour"
            )
            values = {"run": (float(run[k]), float(n_max[k])), "age": (float(age[k]), float(bound[k]))}
            current[certs.records[c].certificate_id] = (c, frozenset(reasons), detail, values)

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
            uncertainty_policy=rec.uncertainty_policy,
        )
