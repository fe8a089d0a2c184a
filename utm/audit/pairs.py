"""One directed pair ownship <- obstacle, judged period by period against the certificate in force.

For every period (:func:`utm.audit.periods.pair_periods`) only the
broadcasts, truth samples and alerts of that period are used: the
ownship's broadcasts *sent* in it, the obstacle's *received* in it (so a
hold-last-value never carries a state across a certificate change, e.g.
from one flight into the next), the alerts *evaluated* in it.  The radius
``r_s + r_o``, the guarantee ``r_m + r_o`` and the ownship's ``l`` are
those of the period's certificate (``l`` and radii that a certificate does
not carry come from the registry rows loaded by the period's start).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from utm.audit.evidence import Certificate, Evidence, Track
from utm.audit.findings import VERDICT_RANK, PairPeriod, PairReport, PairSeries, RadiusStep
from utm.audit.periods import Period, pair_periods
from utm.audit.proof import proof_margin
from utm.wire import Alert

__all__ = ["pair_report"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def _subset(track: Track, keep: npt.NDArray[np.bool_]) -> Track:
    return Track(track.recv_ns[keep], track.send_ns[keep], track.seq[keep], track.pos[keep], track.vel[keep])


def _in_order(track: Track) -> Track:
    """Drop packets older than one already received (the monitor ignores them)."""
    if len(track) == 0:
        return track
    prev_max = np.maximum.accumulate(np.r_[np.iinfo(np.int64).min, track.send_ns[:-1]])
    return _subset(track, track.send_ns > prev_max)


def _held(times: IntArray, t: IntArray) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.bool_]]:
    """Index of the latest sample at or before each ``t`` in the sorted ``times``."""
    idx = np.searchsorted(times, t, side="right") - 1
    return idx, idx >= 0


def _e_o_series(own: Track, obs: Track, l_own: float) -> tuple[IntArray, FloatArray]:
    """On-board ``||e_o(s_i)||`` at each ownship broadcast's send time ``s_i``.

    The ownship's estimate sent at ``s_i`` against the obstacle's estimate
    as held (received) by ``s_i`` — what the ownship itself held then — both
    filtered with the ownship's ``l`` (``xi = p + v / l``).  This is the
    monitor's ownship-time alignment.
    """
    t = own.send_ns
    j, ok = _held(obs.recv_ns, t)
    t, i, j = t[ok], np.flatnonzero(ok), j[ok]
    xi_own = own.pos[i] + own.vel[i] / l_own
    xi_obs = obs.pos[j] + obs.vel[j] / l_own
    return t, np.linalg.norm(xi_own - xi_obs, axis=1)


def _true_series(own: Track, obs: Track) -> tuple[IntArray, FloatArray]:
    """``||p - p_o||`` at every truth time stamp of either vehicle (hold-last-value by send time)."""
    o1, o2 = np.argsort(own.send_ns, kind="stable"), np.argsort(obs.send_ns, kind="stable")
    s1, s2 = own.send_ns[o1], obs.send_ns[o2]
    t = np.union1d(s1, s2)
    i, ok_i = _held(s1, t)
    j, ok_j = _held(s2, t)
    ok = ok_i & ok_j
    return t[ok], np.linalg.norm(own.pos[o1[i[ok]]] - obs.pos[o2[j[ok]]], axis=1)


def _number(row: dict[str, Any], *names: str) -> float | None:
    for name in names:
        v = row.get(name)
        if isinstance(v, int | float) and not isinstance(v, bool):
            return float(v)
    return None


def _first(*values: float | None) -> float | None:
    return next((v for v in values if v is not None), None)


def _levels(alerts: Sequence[Alert], end_ns: int | None) -> tuple[list[tuple[int, int, str]], str | None]:
    """``(from, until, level)`` spans of advisory / violation from the pair's alerts (a level lasts to the next).

    Also the level still open at the end of the recording (counted up to ``end_ns``), or ``None``.
    """
    spans: list[tuple[int, int, str]] = []
    level: str | None = None
    since = 0
    for a in alerts:
        if a.kind not in ("advisory", "violation", "clear"):
            continue
        if level is not None:
            spans.append((since, a.eval_time_ns, level))
        level = None if a.kind == "clear" else a.kind
        since = a.eval_time_ns
    if level is not None and end_ns is not None:
        spans.append((since, max(since, end_ns), level))
    return spans, level


def _time_in(spans: list[tuple[int, int, str]], p: Period, level: str) -> float:
    lo = -(2**63) if p.start_ns is None else p.start_ns
    hi = 2**63 - 1 if p.end_ns is None else p.end_ns
    return sum(max(0, min(b, hi) - max(a, lo)) for a, b, k in spans if k == level) / 1e9


class _PairData:
    """The pair's recorded material, filtered for the monitor's view, once."""

    def __init__(self, ev: Evidence, own: str, obs: str) -> None:
        self.ev, self.own_id, self.obs_id = ev, own, obs
        self.own = _in_order(ev.tracks[own]) if own in ev.tracks else None
        self.obs = _in_order(ev.tracks[obs]) if obs in ev.tracks else None
        self.t_own = ev.truth.get(own)
        self.t_obs = ev.truth.get(obs)
        self.alerts = sorted(
            (a for _, a in ev.alerts if a.ownship_id == own and a.obstacle_id == obs), key=lambda a: a.eval_time_ns
        )
        self.spans, self.open_level = _levels(self.alerts, ev.info.end_ns)

    def inputs(self, p: Period, certs: Sequence[Certificate]) -> tuple[float | None, float | None, float | None]:
        """``l`` of the ownship, ``r_m``, ``r_o`` in force during ``p``."""
        at = p.start_ns
        own_row, obs_row = self.ev.vehicle_at(self.own_id, at), self.ev.vehicle_at(self.obs_id, at)
        c = p.certificate
        l_own = _first(c.value("l") if c else None, _number(own_row, "l"))
        if l_own is None or l_own <= 0:
            l_own = next((v for c2 in reversed(certs) if (v := c2.value("l"))), None)
        r_m = _first(c.value("r_m") if c else None, _number(own_row, "r_m", "radius"))
        r_o = _first(c.value("r_o") if c else None, _number(obs_row, "r_o", "radius"))
        return l_own, r_m, r_o

    def proof_inputs(self, p: Period, c: Certificate | None) -> dict[str, float] | None:
        """``v_m``, ``v_o``, ``b``, ``b_o`` of the certificate (the registry's rows for what it does not say)."""
        if c is None:
            return None
        own_row, obs_row = self.ev.vehicle_at(self.own_id, p.start_ns), self.ev.vehicle_at(self.obs_id, p.start_ns)
        values = {
            "v_m": _first(c.value("v_m"), _number(own_row, "v_m")),
            "v_o": c.value("v_o"),
            "b": _first(c.value("b"), _number(own_row, "b")),
            "b_o": _first(c.value("b_o"), _number(obs_row, "b_o")),
        }
        return (
            {k: v for k, v in values.items() if v is not None} if all(v is not None for v in values.values()) else None
        )


_Period = tuple[PairPeriod, IntArray, FloatArray, IntArray, FloatArray]


def _period_report(d: _PairData, p: Period, certs: Sequence[Certificate]) -> _Period:
    """The period's findings, its ``||e_o||`` series and its true-distance series (ns, m)."""
    notes: list[str] = []
    c = p.certificate
    l_own, r_m, r_o = d.inputs(p, certs)
    radius = c.r_s_plus_r_o if c else None
    r_m_plus_r_o = r_m + r_o if r_m is not None and r_o is not None else None
    t_e: IntArray = np.zeros(0, dtype=np.int64)
    e_o: FloatArray = np.zeros(0)
    proof: tuple[float, int] | None = None
    if d.own is not None and d.obs is not None:
        if l_own is None:
            notes.append("ownship l unknown (no certificate inputs, no registry row): ||e_o|| not re-evaluated")
        else:
            own = _subset(d.own, p.mask(d.own.send_ns))
            obs = _subset(d.obs, p.mask(d.obs.recv_ns))
            t_e, e_o = _e_o_series(own, obs, l_own)
            bounds = d.proof_inputs(p, c)
            if bounds is not None and r_m is not None and r_o is not None:
                proof = proof_margin(
                    own, _subset(d.obs, p.mask(d.obs.send_ns)), l_own=l_own, r_m=r_m, r_o=r_o, **bounds
                )
    t_d: IntArray = np.zeros(0, dtype=np.int64)
    dist: FloatArray = np.zeros(0)
    if d.t_own is not None and d.t_obs is not None:
        t_d, dist = _true_series(_subset(d.t_own, p.mask(d.t_own.send_ns)), _subset(d.t_obs, p.mask(d.t_obs.send_ns)))
    alerts = [a for a in d.alerts if p.contains(a.eval_time_ns)]
    kinds = Counter(a.kind for a in alerts)
    alerted = [a.e_o_norm for a in alerts if a.e_o_norm is not None]
    violations = [a.eval_time_ns for a in alerts if a.kind == "violation"]
    k = int(np.argmin(e_o)) if e_o.size else None
    kd = int(np.argmin(dist)) if dist.size else None
    min_e_o = float(e_o[k]) if k is not None else None
    min_d = float(dist[kd]) if kd is not None else None
    margin = min_e_o - radius if min_e_o is not None and radius is not None else None
    true_margin = min_d - r_m_plus_r_o if min_d is not None and r_m_plus_r_o is not None else None
    below = margin < 0 if margin is not None else None
    true_below = true_margin < 0 if true_margin is not None else None
    if true_below:
        verdict = "collision"
    elif below or kinds.get("violation"):
        verdict = "violation"
    elif kinds.get("advisory"):
        verdict = "advisory"
    elif c is None:
        verdict = "uncertified" if (e_o.size or dist.size or alerts) else "no data"
    else:
        verdict = "clear" if (e_o.size or dist.size or alerts) else "no data"
    period = PairPeriod(
        certificate_id=c.certificate_id if c else None,
        from_ns=p.start_ns,
        until_ns=p.end_ns,
        ended_by=p.ended_by,
        verdict=verdict,
        r_s=c.r_s if c else None,
        r_s_plus_r_o=radius,
        r_m_plus_r_o=r_m_plus_r_o,
        e_o_samples=int(e_o.size),
        min_e_o=min_e_o,
        min_e_o_at_ns=int(t_e[k]) if k is not None else None,
        margin=margin,
        e_o_below_radius=below,
        min_e_o_alerted=min(alerted) if alerted else None,
        alerts_by_kind=dict(sorted(kinds.items())),
        first_violation_ns=min(violations) if violations else None,
        advisory_s=_time_in(d.spans, p, "advisory"),
        violation_s=_time_in(d.spans, p, "violation"),
        min_true_distance=min_d,
        min_true_distance_at_ns=int(t_d[kd]) if kd is not None else None,
        true_margin=true_margin,
        true_below_r_m_plus_r_o=true_below,
        notes=tuple(notes),
        proof_margin=proof[0] if proof else None,
        proof_margin_at_ns=proof[1] if proof else None,
    )
    return period, t_e, e_o, t_d, dist


def _deciding(periods: Sequence[PairPeriod]) -> PairPeriod:
    """The worst period; among equals the one with the smallest margin (``||e_o||``, then true distance)."""

    def key(p: PairPeriod) -> tuple[int, float, float]:
        inf = float("inf")
        return (
            -VERDICT_RANK[p.verdict],
            inf if p.margin is None else p.margin,
            inf if p.true_margin is None else p.true_margin,
        )

    return min(periods, key=key)


def _join(parts: list[tuple[IntArray, FloatArray]], t0: int) -> tuple[FloatArray, FloatArray]:
    """Concatenate per-period series with a NaN between periods, so the curve breaks at a certificate change."""
    ts: list[FloatArray] = []
    vs: list[FloatArray] = []
    for t, v in parts:
        if t.size:
            if ts:
                ts.append(np.array([np.nan]))
                vs.append(np.array([np.nan]))
            ts.append((t - t0) / 1e9)
            vs.append(v)
    if not ts:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(ts), np.concatenate(vs)


def _steps(periods: Sequence[PairPeriod], lo_ns: int, hi_ns: int, t0: int) -> tuple[RadiusStep, ...]:
    out = []
    for p in periods:
        a = lo_ns if p.from_ns is None else max(p.from_ns, lo_ns)
        b = hi_ns if p.until_ns is None else min(p.until_ns, hi_ns)
        if b > a:
            out.append(RadiusStep((a - t0) / 1e9, (b - t0) / 1e9, p.r_s_plus_r_o, p.r_m_plus_r_o, p.certificate_id))
    return tuple(out)


def pair_report(
    ev: Evidence, own: str, obs: str, certs: Sequence[Certificate], t0: int
) -> tuple[PairReport, PairSeries]:
    """The pair's audit, period by period, and its plot series (times relative to ``t0``, ns)."""
    d = _PairData(ev, own, obs)
    periods: list[PairPeriod] = []
    e_parts: list[tuple[IntArray, FloatArray]] = []
    d_parts: list[tuple[IntArray, FloatArray]] = []
    for p in pair_periods(certs):
        period, t_e, e_o, t_d, dist = _period_report(d, p, certs)
        if period.verdict == "no data" and period.certificate_id is None:
            continue  # an uncertified stretch with nothing in it
        periods.append(period)
        e_parts.append((t_e, e_o))
        d_parts.append((t_d, dist))
    if not periods:
        periods.append(_period_report(d, Period(None, None, None), certs)[0])
    dec = _deciding(periods)
    kinds = Counter(a.kind for a in d.alerts)
    violations = [a.eval_time_ns for a in d.alerts if a.kind == "violation"]
    report = PairReport(
        ownship_id=own,
        obstacle_id=obs,
        verdict=max((p.verdict for p in periods), key=VERDICT_RANK.__getitem__),
        certificate_id=dec.certificate_id,
        certificate_ids=tuple(c.certificate_id for c in certs),
        r_s=dec.r_s,
        r_s_plus_r_o=dec.r_s_plus_r_o,
        r_m_plus_r_o=dec.r_m_plus_r_o,
        min_e_o=dec.min_e_o,
        min_e_o_at_ns=dec.min_e_o_at_ns,
        margin=dec.margin,
        e_o_below_radius=any(p.e_o_below_radius for p in periods) if dec.e_o_below_radius is not None else None,
        min_e_o_alerted=dec.min_e_o_alerted,
        alerts_by_kind=dict(sorted(kinds.items())),
        first_violation_ns=min(violations) if violations else None,
        advisory_s=sum(p.advisory_s for p in periods),
        violation_s=sum(p.violation_s for p in periods),
        open_at_end=d.open_level,
        min_true_distance=dec.min_true_distance,
        min_true_distance_at_ns=dec.min_true_distance_at_ns,
        true_below_r_m_plus_r_o=dec.true_below_r_m_plus_r_o,
        periods=tuple(periods),
        notes=tuple(n for p in periods for n in p.notes),
    )
    times = [t for t, _ in e_parts + d_parts if t.size] + [np.array([a.eval_time_ns for a in d.alerts], np.int64)]
    flat = np.concatenate(times) if times else np.zeros(0, np.int64)
    lo, hi = (int(flat.min()), int(flat.max())) if flat.size else (t0, t0)
    t_e_all, e_all = _join(e_parts, t0)
    t_d_all, d_all = _join(d_parts, t0)
    series = PairSeries(
        t_e_o=t_e_all,
        e_o=e_all,
        t_true=t_d_all,
        d_true=d_all,
        t_alerts=np.array([(a.eval_time_ns - t0) / 1e9 for a in d.alerts]),
        e_o_alerts=np.array([np.nan if a.e_o_norm is None else a.e_o_norm for a in d.alerts]),
        kinds_alerts=tuple(a.kind for a in d.alerts),
        steps=_steps(periods, lo, hi, t0),
    )
    return report, series
