"""A broadcaster's measured link, per flight segment: restarts, interval, loss, delay, loss runs, held age.

Against formula 2 certificates (``n_max`` in their inputs) each segment is
also judged on its longest run of missing sequence numbers (``n_max``) and
on the oldest its newest packet got before a newer one arrived (the held
age, against ``tau_dm + (n_max + 1) T_s`` plus the delay tolerance), as the
monitor judges them (``docs/monitor.md``).

A broadcaster that restarts begins its sequence numbers again (from 0).
As in the monitor (:mod:`utm.monitor.ingest`), a sequence number that
falls back **with a send time later than any before it** is a restart, not
a reordered or replayed packet (those carry their old send time).  Every
statistic is taken within a segment between restarts, so two flights of
the same vehicle id never mix; the overall figures pool the segments
(sum of received over sum of spans, the median of all interval steps).
Unlike the monitor, no replay window is required: a short flight followed
by a restart is still split.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.audit.evidence import Evidence, Track
from utm.audit.findings import BroadcasterReport, LinkSegment
from utm.audit.periods import Period, overlaps
from utm.monitor.config import MonitorConfig

__all__ = ["LinkStats", "broadcaster_report", "link_stats", "pooled", "restart_points"]

INTERVAL_TOLERANCE = 0.05
"""A measured interval more than 5 % above the certified ``T_s`` is flagged."""
DELAY_TOLERANCE_S = MonitorConfig().delay_tolerance_s
"""A delay is flagged only beyond ``tau_dm`` plus this (s), as the monitor does (``MonitorConfig.delay_tolerance_s``):
the receiving side's own path adds delay the broadcaster's link does not have."""

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


def restart_points(seq: IntArray, send_ns: IntArray) -> list[int]:
    """Indices (in receive order) where a new segment begins; the first is always 0 (empty input: ``[]``)."""
    if seq.size == 0:
        return []
    starts = [0]
    while True:
        s0 = starts[-1]
        seq_max = np.maximum.accumulate(seq[s0:])
        send_max = np.maximum.accumulate(send_ns[s0:])
        back = (seq[s0 + 1 :] < seq_max[:-1]) & (send_ns[s0 + 1 :] > send_max[:-1])
        hit = np.flatnonzero(back)
        if hit.size == 0:
            return starts
        starts.append(s0 + 1 + int(hit[0]))


@dataclass(frozen=True)
class LinkStats:
    """One segment's (or the pooled) link figures: interval and delays in s, loss as a fraction."""

    samples: int
    received: int
    span: int
    steps_s: FloatArray
    delays_s: FloatArray
    longest_run: int = 0
    max_held_age_s: float | None = None

    @property
    def loss_rate(self) -> float | None:
        return 1.0 - self.received / self.span if self.span else None

    @property
    def interval_s(self) -> float | None:
        return float(np.median(self.steps_s)) if self.steps_s.size else None

    def delay(self, q: float) -> float | None:
        return float(np.quantile(self.delays_s, q)) if self.delays_s.size else None

    @property
    def delay_max_s(self) -> float | None:
        return float(self.delays_s.max()) if self.delays_s.size else None


def link_stats(seq: IntArray, send_ns: IntArray, recv_ns: IntArray) -> LinkStats:
    """Figures of one segment: distinct sequence numbers over their span; send-time step per sequence step."""
    distinct = np.unique(seq)
    span = int(distinct[-1] - distinct[0] + 1) if distinct.size else 0
    order = np.lexsort((send_ns, seq))
    s, t = seq[order], send_ns[order]
    ds = np.diff(s)
    step = ds > 0
    steps = (np.diff(t)[step] / ds[step]) / 1e9
    longest = int(np.diff(distinct).max(initial=1)) - 1 if distinct.size > 1 else 0
    return LinkStats(
        int(seq.size),
        int(distinct.size),
        span,
        steps,
        (recv_ns - send_ns) / 1e9,
        longest,
        _max_held_age(seq, send_ns, recv_ns),
    )


def _max_held_age(seq: IntArray, send_ns: IntArray, recv_ns: IntArray) -> float | None:
    """Oldest (s) the newest packet held got, just before each newer packet arrived; ``None`` below two packets."""
    if seq.size < 2:
        return None
    order = np.argsort(recv_ns, kind="stable")
    s, t_send, t_recv = seq[order], send_ns[order], recv_ns[order]
    newest = np.maximum.accumulate(s)
    fresh = np.flatnonzero(s[1:] > newest[:-1]) + 1  # arrivals that replace what was held
    if fresh.size == 0:
        return None
    held_send = np.maximum.accumulate(np.where(s >= newest, t_send, np.iinfo(np.int64).min))
    return float((t_recv[fresh] - held_send[fresh - 1]).max() / 1e9)


def pooled(parts: list[LinkStats]) -> LinkStats:
    """All segments together: counts summed, interval steps and delays pooled."""
    return LinkStats(
        sum(p.samples for p in parts),
        sum(p.received for p in parts),
        sum(p.span for p in parts),
        np.concatenate([p.steps_s for p in parts]) if parts else np.zeros(0),
        np.concatenate([p.delays_s for p in parts]) if parts else np.zeros(0),
        max((p.longest_run for p in parts), default=0),
        max((a for p in parts if (a := p.max_held_age_s) is not None), default=None),
    )


@dataclass(frozen=True)
class _Certified:
    """The strictest assumptions of the certificates relying on a link (``None``: none states it)."""

    T_s: float | None = None
    theta_m: float | None = None
    tau_dm: float | None = None
    n_max: float | None = None
    age_bound_s: float | None = None


def _exceeded(st: LinkStats, c: _Certified, delay_tolerance_s: float) -> list[str]:
    out = []
    interval, loss, dmax = st.interval_s, st.loss_rate, st.delay_max_s
    if interval is not None and c.T_s is not None and interval > c.T_s * (1 + INTERVAL_TOLERANCE):
        out.append("T_s")
    if loss is not None and c.theta_m is not None and loss > c.theta_m:
        out.append("theta_m")
    if dmax is not None and c.tau_dm is not None and dmax > c.tau_dm + delay_tolerance_s:
        out.append("tau_dm")
    if c.n_max is not None and st.longest_run > c.n_max:
        out.append("n_max")
    age = st.max_held_age_s
    if age is not None and c.age_bound_s is not None and age > c.age_bound_s + delay_tolerance_s:
        out.append("age_bound")
    return out


def _strictest(periods: Sequence[Period]) -> _Certified:
    certs = [p.certificate for p in periods if p.certificate is not None]

    def least(values: list[float | None]) -> float | None:
        return min((v for v in values if v is not None), default=None)

    return _Certified(
        T_s=least([c.value("T_s") for c in certs]),
        theta_m=least([c.value("theta_m") for c in certs]),
        tau_dm=least([c.value("tau_dm") for c in certs]),
        n_max=least([c.value("n_max") for c in certs]),
        age_bound_s=least([c.age_bound_s for c in certs]),
    )


def broadcaster_report(
    ev: Evidence, vid: str, track: Track, periods: Sequence[Period], delay_tolerance_s: float = DELAY_TOLERANCE_S
) -> BroadcasterReport:
    """``vid``'s link per segment, against the certificates relying on it (``periods`` of pairs ``* <- vid``).

    A delay counts against ``tau_dm`` only beyond ``tau_dm + delay_tolerance_s`` (s).
    """
    starts = restart_points(track.seq, track.send_ns)
    bounds = [*starts, len(track)]
    reports = sorted(ev.link_reports.get(vid, []), key=lambda r: r.measured_at_ns)
    segments: list[LinkSegment] = []
    parts: list[LinkStats] = []
    for k in range(len(starts)):
        a, b = bounds[k], bounds[k + 1]
        st = link_stats(track.seq[a:b], track.send_ns[a:b], track.recv_ns[a:b])
        lo, hi = int(track.recv_ns[a:b].min()), int(track.recv_ns[a:b].max())
        relying = [p for p in periods if p.certificate is not None and overlaps(p, lo, hi)]
        cert = _strictest(relying)
        nxt = int(track.recv_ns[b]) if b < len(track) else None
        mine = [r.loss_rate for r in reports if r.measured_at_ns >= lo and (nxt is None or r.measured_at_ns < nxt)]
        segments.append(
            LinkSegment(
                index=k,
                first_seq=int(track.seq[a:b].min()),
                last_seq=int(track.seq[a:b].max()),
                from_ns=int(track.send_ns[a:b].min()),
                until_ns=int(track.send_ns[a:b].max()),
                samples=st.samples,
                interval_s=st.interval_s,
                loss_rate=st.loss_rate,
                delay_p50_s=st.delay(0.5),
                delay_p99_s=st.delay(0.99),
                delay_max_s=st.delay_max_s,
                certificate_ids=tuple(dict.fromkeys(p.certificate.certificate_id for p in relying if p.certificate)),
                certified_T_s=cert.T_s,
                certified_theta_m=cert.theta_m,
                certified_tau_dm=cert.tau_dm,
                monitor_max_loss_rate=max(mine, default=None),
                exceeded=tuple(_exceeded(st, cert, delay_tolerance_s)),
                longest_run=st.longest_run,
                max_held_age_s=st.max_held_age_s,
                certified_n_max=cert.n_max,
                certified_age_bound_s=cert.age_bound_s,
            )
        )
        parts.append(st)
    total = pooled(parts)
    exceeded = {x for s in segments for x in s.exceeded}

    def strictest(vals: list[float | None]) -> float | None:
        return min((v for v in vals if v is not None), default=None)

    return BroadcasterReport(
        vehicle_id=vid,
        samples=total.samples,
        interval_s=total.interval_s,
        loss_rate=total.loss_rate,
        delay_p50_s=total.delay(0.5),
        delay_p99_s=total.delay(0.99),
        delay_max_s=total.delay_max_s,
        certified_T_s=strictest([s.certified_T_s for s in segments]),
        certified_theta_m=strictest([s.certified_theta_m for s in segments]),
        certified_tau_dm=strictest([s.certified_tau_dm for s in segments]),
        monitor_max_loss_rate=max((r.loss_rate for r in reports), default=None),
        exceeded=tuple(x for x in ("T_s", "theta_m", "tau_dm", "n_max", "age_bound") if x in exceeded),
        restarts=max(0, len(segments) - 1),
        segments=tuple(segments),
        longest_run=total.longest_run,
        max_held_age_s=total.max_held_age_s,
        certified_n_max=strictest([s.certified_n_max for s in segments]),
        certified_age_bound_s=strictest([s.certified_age_bound_s for s in segments]),
    )
