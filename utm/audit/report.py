"""The post-flight audit: "what happened, and was it safe?", per directed pair and per broadcaster.

Per directed pair ownship ``i`` <- obstacle ``j`` (:class:`PairReport`):

- ``||e_o||`` **re-evaluated** from the recorded broadcasts, as the ownship
  formed it on board: at the send time ``s_i`` of each ownship broadcast,
  ``e_o = xi_hat_i - xi_hat_j`` with both filtered positions ``p + v / l_i``
  built with the ownship's ``l`` (from the certificate's inputs), the
  obstacle's estimate being the latest one received by ``s_i``
  (hold-last-value, out-of-order packets ignored; the monitor's
  ownship-time alignment); its minimum is compared with ``r_s + r_o``;
- the same minimum **as the monitor reported it** in its alerts, and the time
  spent in advisory and in violation **from the recorded alerts** (an open
  state at the end of the recording is counted up to the last message and
  flagged);
- where the file holds ground truth (truth keys), the minimum **true**
  distance ``||p_i - p_j||`` against ``r_m + r_o`` (hold-last-value over the
  truth time stamps).

Per broadcaster (:class:`BroadcasterReport`): the measured interval (send
time step per sequence step), the loss (sequence gaps), the delay (receive
minus send time; assumes synchronised clocks) against the ``T_s``,
``theta_m``, ``tau_dm`` of the certificates that rely on its link.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from utm.audit.evidence import Certificate, Evidence, Track, collect

__all__ = ["AuditReport", "BroadcasterReport", "PairReport", "PairSeries", "build_report", "report_files"]

FloatArray = npt.NDArray[np.float64]
_INTERVAL_TOLERANCE = 0.05
"""A measured interval more than 5 % above the certified ``T_s`` is flagged."""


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


@dataclass(frozen=True)
class PairReport:
    """Audit of one directed pair; distances in m, durations in s, times in ns since the Unix epoch."""

    ownship_id: str
    obstacle_id: str
    certificate_ids: tuple[str, ...]
    r_s: float | None
    r_s_plus_r_o: float | None
    r_m_plus_r_o: float | None
    min_e_o: float | None
    min_e_o_at_ns: int | None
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
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class BroadcasterReport:
    """Measured link of one broadcaster against the assumptions certificates made about it (s, fractions)."""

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


_METHOD = {
    "min_e_o": "re-evaluated from the recorded broadcasts: at each ownship send time, its estimate against the "
    "obstacle's latest received by then (on-board e_o, xi = p + v / l_own)",
    "min_e_o_alerted": "smallest ||e_o|| carried by the monitor's recorded alerts for the pair",
    "advisory_s, violation_s": "from the recorded alerts: time from entering the level to the next alert of the pair",
    "min_true_distance": "from the truth keys (simulation ground truth), hold-last-value over their time stamps",
    "delay": "log time (receive) - publish time (send); assumes sender and recorder clocks are synchronised",
    "loss_rate": "1 - distinct sequence numbers received / sequence span",
    "interval_s": "median send-time step per sequence step",
}


def _held(track: Track, t: npt.NDArray[np.int64], on: str) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.bool_]]:
    """Index of the latest in-order sample at or before each ``t`` (``on`` = ``recv`` or ``send`` times)."""
    times = track.recv_ns if on == "recv" else track.send_ns
    idx = np.searchsorted(times, t, side="right") - 1
    return idx, idx >= 0


def _in_order(track: Track) -> Track:
    """Drop packets older than one already received (the monitor ignores them)."""
    if len(track) == 0:
        return track
    prev_max = np.maximum.accumulate(np.r_[np.iinfo(np.int64).min, track.send_ns[:-1]])
    keep = track.send_ns > prev_max
    return Track(track.recv_ns[keep], track.send_ns[keep], track.seq[keep], track.pos[keep], track.vel[keep])


def _e_o_series(own: Track, obs: Track, l_own: float) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """On-board ``||e_o(s_i)||`` at each ownship broadcast's send time ``s_i``.

    The ownship's estimate sent at ``s_i`` against the obstacle's estimate
    as held (received) by ``s_i`` — what the ownship itself held then, when
    the obstacle's broadcast reaches it as it reached the recorder.  This is
    the monitor's ownship-time alignment, so the two agree; judging the
    late-arriving ownship estimate against the obstacle's *latest* one
    instead would make ``||e_o||`` too small by up to ``v_o`` times the
    ownship's data age.
    """
    t = own.send_ns
    j, ok = _held(obs, t, "recv")
    t, i, j = t[ok], np.flatnonzero(ok), j[ok]
    xi_own = own.pos[i] + own.vel[i] / l_own
    xi_obs = obs.pos[j] + obs.vel[j] / l_own
    return t, np.linalg.norm(xi_own - xi_obs, axis=1)


def _true_series(own: Track, obs: Track) -> tuple[npt.NDArray[np.int64], FloatArray]:
    own = _by_send(own)
    obs = _by_send(obs)
    t = np.union1d(own.send_ns, obs.send_ns)
    i, ok_i = _held(own, t, "send")
    j, ok_j = _held(obs, t, "send")
    ok = ok_i & ok_j
    return t[ok], np.linalg.norm(own.pos[i[ok]] - obs.pos[j[ok]], axis=1)


def _by_send(track: Track) -> Track:
    o = np.argsort(track.send_ns, kind="stable")
    return Track(track.recv_ns[o], track.send_ns[o], track.seq[o], track.pos[o], track.vel[o])


def _alert_times(alerts: Sequence[tuple[int, Any]], end_ns: int | None) -> tuple[float, float, str | None]:
    advisory = violation = 0.0
    level: str | None = None
    since = 0
    for _, a in sorted(alerts, key=lambda x: x[1].eval_time_ns):
        if a.kind not in ("advisory", "violation", "clear"):
            continue
        t = a.eval_time_ns
        if level == "advisory":
            advisory += (t - since) / 1e9
        elif level == "violation":
            violation += (t - since) / 1e9
        level = None if a.kind == "clear" else a.kind
        since = t
    if level is not None and end_ns is not None:
        dt = max(0, end_ns - since) / 1e9
        if level == "advisory":
            advisory += dt
        else:
            violation += dt
    return advisory, violation, level


def _pair_report(ev: Evidence, own: str, obs: str, certs: list[Certificate], t0: int) -> tuple[PairReport, PairSeries]:
    notes: list[str] = []
    cert = certs[-1] if certs else None
    radius = cert.r_s_plus_r_o if cert else None
    l_own = next((c.value("l") for c in reversed(certs) if c.value("l")), None)
    if l_own is None:
        vrow = ev.vehicles.get(own, {})
        l_own = float(vrow["l"]) if isinstance(vrow.get("l"), int | float) and vrow["l"] > 0 else None
    r_m = next((c.value("r_m") for c in reversed(certs) if c.value("r_m") is not None), None)
    if r_m is None:
        r_m = _vehicle_radius(ev.vehicles.get(own, {}))
    r_o = next((c.value("r_o") for c in reversed(certs) if c.value("r_o") is not None), None)
    if r_o is None:
        r_o = _vehicle_radius(ev.vehicles.get(obs, {}))
    r_m_plus_r_o = r_m + r_o if r_m is not None and r_o is not None else None
    empty_t, empty_v = np.zeros(0, dtype=np.int64), np.zeros(0)
    t_e, e_o = empty_t, empty_v
    if own in ev.tracks and obs in ev.tracks:
        if l_own is None:
            notes.append("ownship l unknown (no certificate inputs): ||e_o|| not re-evaluated")
        else:
            t_e, e_o = _e_o_series(_in_order(ev.tracks[own]), _in_order(ev.tracks[obs]), l_own)
    t_d, d = empty_t, empty_v
    if own in ev.truth and obs in ev.truth:
        t_d, d = _true_series(ev.truth[own], ev.truth[obs])
    pair_alerts = [(t, a) for t, a in ev.alerts if a.ownship_id == own and a.obstacle_id == obs]
    kinds = Counter(a.kind for _, a in pair_alerts)
    alerted = [a.e_o_norm for _, a in pair_alerts if a.e_o_norm is not None]
    violations = [a.eval_time_ns for _, a in pair_alerts if a.kind == "violation"]
    advisory_s, violation_s, open_level = _alert_times(pair_alerts, ev.info.end_ns)
    k = int(np.argmin(e_o)) if e_o.size else None
    kd = int(np.argmin(d)) if d.size else None
    report = PairReport(
        ownship_id=own,
        obstacle_id=obs,
        certificate_ids=tuple(c.certificate_id for c in certs),
        r_s=cert.r_s if cert else None,
        r_s_plus_r_o=radius,
        r_m_plus_r_o=r_m_plus_r_o,
        min_e_o=float(e_o[k]) if k is not None else None,
        min_e_o_at_ns=int(t_e[k]) if k is not None else None,
        e_o_below_radius=bool(e_o[k] < radius) if k is not None and radius is not None else None,
        min_e_o_alerted=min(alerted) if alerted else None,
        alerts_by_kind=dict(sorted(kinds.items())),
        first_violation_ns=min(violations) if violations else None,
        advisory_s=advisory_s,
        violation_s=violation_s,
        open_at_end=open_level,
        min_true_distance=float(d[kd]) if kd is not None else None,
        min_true_distance_at_ns=int(t_d[kd]) if kd is not None else None,
        true_below_r_m_plus_r_o=bool(d[kd] < r_m_plus_r_o) if kd is not None and r_m_plus_r_o is not None else None,
        notes=tuple(notes),
    )
    series = PairSeries(
        t_e_o=(t_e - t0) / 1e9,
        e_o=e_o,
        t_true=(t_d - t0) / 1e9,
        d_true=d,
        t_alerts=np.array([(a.eval_time_ns - t0) / 1e9 for _, a in pair_alerts]),
        e_o_alerts=np.array([np.nan if a.e_o_norm is None else a.e_o_norm for _, a in pair_alerts]),
        kinds_alerts=tuple(a.kind for _, a in pair_alerts),
    )
    return report, series


def _vehicle_radius(row: dict[str, Any]) -> float | None:
    """``r_m`` of a UAV or ``r_o`` of an obstacle from a registry vehicle row (registry or monitor layout)."""
    for name in ("r_m", "r_o", "radius"):
        v = row.get(name)
        if isinstance(v, int | float) and not isinstance(v, bool):
            return float(v)
    return None


def _broadcaster(ev: Evidence, vid: str, track: Track) -> BroadcasterReport:
    relying = [c for c in ev.certificates.values() if c.obstacle_id == vid]
    T_s = min((v for c in relying if (v := c.value("T_s")) is not None), default=None)
    theta_m = min((v for c in relying if (v := c.value("theta_m")) is not None), default=None)
    tau_dm = min((v for c in relying if (v := c.value("tau_dm")) is not None), default=None)
    seqs = np.unique(track.seq)
    span = int(seqs[-1] - seqs[0] + 1) if seqs.size else 0
    loss = 1.0 - seqs.size / span if span else None
    order = np.argsort(track.seq, kind="stable")
    s, t = track.seq[order], track.send_ns[order]
    ds = np.diff(s)
    step = ds > 0
    interval = float(np.median(np.diff(t)[step] / ds[step]) / 1e9) if step.any() else None
    delay = (track.recv_ns - track.send_ns) / 1e9
    p50, p99, dmax = (
        (float(np.quantile(delay, 0.5)), float(np.quantile(delay, 0.99)), float(delay.max()))
        if delay.size
        else (None,) * 3
    )
    exceeded = []
    if interval is not None and T_s is not None and interval > T_s * (1 + _INTERVAL_TOLERANCE):
        exceeded.append("T_s")
    if loss is not None and theta_m is not None and loss > theta_m:
        exceeded.append("theta_m")
    if dmax is not None and tau_dm is not None and dmax > tau_dm:
        exceeded.append("tau_dm")
    reports = ev.link_reports.get(vid, [])
    return BroadcasterReport(
        vehicle_id=vid,
        samples=len(track),
        interval_s=interval,
        loss_rate=loss,
        delay_p50_s=p50,
        delay_p99_s=p99,
        delay_max_s=dmax,
        certified_T_s=T_s,
        certified_theta_m=theta_m,
        certified_tau_dm=tau_dm,
        monitor_max_loss_rate=max((r.loss_rate for r in reports), default=None),
        exceeded=tuple(exceeded),
    )


def _first_data_ns(ev: Evidence) -> int:
    """Time origin of the plots: the first broadcast, truth sample or alert (not the recorder's own records)."""
    firsts = [int(t.recv_ns.min()) for t in (*ev.tracks.values(), *ev.truth.values()) if len(t)]
    firsts += [t for t, _ in ev.alerts[:1]]
    return min(firsts) if firsts else (ev.info.start_ns or 0)


def build_report(ev: Evidence) -> AuditReport:
    """The audit of the evidence of one recording."""
    t0 = _first_data_ns(ev)
    by_pair: dict[tuple[str, str], list[Certificate]] = {}
    for c in sorted(ev.certificates.values(), key=lambda c: (c.in_force_from_ns or 0, c.certificate_id)):
        by_pair.setdefault((c.ownship_id, c.obstacle_id), []).append(c)
    for _, a in ev.alerts:
        if a.obstacle_id is not None:
            by_pair.setdefault((a.ownship_id, a.obstacle_id), [])
    pairs, series = [], {}
    for (own, obs), certs in sorted(by_pair.items()):
        rep, ser = _pair_report(ev, own, obs, certs, t0)
        pairs.append(rep)
        series[(own, obs)] = ser
    broadcasters = [_broadcaster(ev, vid, tr) for vid, tr in sorted(ev.tracks.items())]
    certificates = [
        CertificateLine(
            c.certificate_id,
            c.ownship_id,
            c.obstacle_id,
            c.r_s,
            c.r_s_plus_r_o,
            c.in_force_from_ns,
            c.in_force_until_ns,
            c.ended_by,
        )
        for c in sorted(ev.certificates.values(), key=lambda c: (c.ownship_id, c.obstacle_id, c.in_force_from_ns or 0))
    ]
    dropped = None
    if ev.heartbeats:
        dropped = max(h.dropped for h in ev.heartbeats)
    end_meta = ev.info.extra.get("utm.recording_end")
    if end_meta and end_meta.get("dropped_total", "").isdigit():
        dropped = max(dropped or 0, int(end_meta["dropped_total"]))
    return AuditReport(
        files=tuple(str(p) for p in ev.info.files),
        airspace=ev.info.airspace,
        formula=ev.info.formula,
        service_version=ev.info.recording.get("service_version", ""),
        start_ns=ev.info.start_ns,
        end_ns=ev.info.end_ns,
        messages=ev.info.messages,
        pairs=pairs,
        broadcasters=broadcasters,
        certificates=certificates,
        alerts_by_kind=dict(sorted(Counter(a.kind for _, a in ev.alerts).items())),
        rejections_by_kind=dict(sorted(ev.rejections.items())),
        undecodable_by_kind=dict(sorted(ev.undecodable.items())),
        recorder_dropped=dropped,
        method=dict(_METHOD),
        series=series,
    )


def report_files(files: Sequence[Path]) -> AuditReport:
    """:func:`build_report` of :func:`utm.audit.evidence.collect` of ``files``."""
    return build_report(collect(files))
