"""The post-flight audit: "what happened, and was it safe?", per directed pair and per broadcaster.

Every finding is judged against the certificate **in force at the time**:
one recording may hold several flights of the same vehicle ids, with their
certificates superseded and new ones issued in between.

Per directed pair ownship ``i`` <- obstacle ``j`` (:class:`PairReport`,
:mod:`utm.audit.pairs`), one :class:`PairPeriod` per certificate period
(:mod:`utm.audit.periods`):

- ``||e_o||`` **re-evaluated** from the recorded broadcasts, as the ownship
  formed it on board: at the send time ``s_i`` of each ownship broadcast,
  ``e_o = xi_hat_i - xi_hat_j`` with both filtered positions ``p + v / l_i``,
  the obstacle's estimate being the latest one received by ``s_i``
  (hold-last-value within the period, out-of-order packets ignored; the
  monitor's ownship-time alignment); its minimum against that period's
  ``r_s + r_o``, with the margin;
- the same minimum **as the monitor reported it** in its alerts, and the time
  spent in advisory and in violation **from the recorded alerts**;
- where the file holds ground truth (truth keys), the minimum **true**
  distance ``||p_i - p_j||`` against the period's ``r_m + r_o``.

The pair's verdict is the worst over its periods.

Per broadcaster (:class:`BroadcasterReport`, :mod:`utm.audit.links`): the
restarts (sequence numbers starting again), and per segment between them
the measured interval, loss and delay (receive minus send time; assumes
synchronised clocks) against the ``T_s``, ``theta_m``, ``tau_dm`` of the
certificates relying on its link during that segment.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

from utm.audit.evidence import Certificate, Evidence, collect
from utm.audit.findings import (
    AuditReport,
    BroadcasterReport,
    CertificateLine,
    LinkSegment,
    PairPeriod,
    PairReport,
    PairSeries,
    RadiusStep,
)
from utm.audit.links import DELAY_TOLERANCE_S, broadcaster_report
from utm.audit.pairs import pair_report
from utm.audit.periods import Period, pair_periods

__all__ = [
    "AuditReport",
    "BroadcasterReport",
    "CertificateLine",
    "LinkSegment",
    "PairPeriod",
    "PairReport",
    "PairSeries",
    "RadiusStep",
    "build_report",
    "report_files",
]

_METHOD = {
    "periods": "each directed pair is judged per certificate period: from the certificate's issue (or the registry "
    "load that first showed it) to its supersession, revocation, expiry or removal, or the next certificate of the "
    "pair; the verdict is the worst period",
    "min_e_o": "re-evaluated from the recorded broadcasts: at each ownship send time in the period, its estimate "
    "against the obstacle's latest received in the period by then (on-board e_o, xi = p + v / l_own)",
    "min_e_o_alerted": "smallest ||e_o|| carried by the monitor's recorded alerts for the pair in the period",
    "advisory_s, violation_s": "from the recorded alerts: time from entering the level to the next alert of the pair, "
    "cut at the period's bounds",
    "min_true_distance": "from the truth keys (simulation ground truth), hold-last-value over their time stamps",
    "proof_margin": "Theorem A on the recorded broadcasts (utm.audit.proof): at each ownship send time, against the "
    "obstacle broadcast sent closest to it, minus b + b_o, v_o times their time apart, (v_m + v_o) times half the "
    "gap to the next ownship broadcast, and S; >= 0 proves the pair apart throughout the period",
    "segments": "a broadcaster restarts when its sequence number falls back with a send time later than any before; "
    "statistics are per segment between restarts, overall ones pool the segments",
    "delay": "log time (receive) - publish time (send); assumes sender and recorder clocks are synchronised",
    "loss_rate": "1 - distinct sequence numbers received / sequence span, per segment (overall: sums of both)",
    "interval_s": "median send-time step per sequence step within a segment",
}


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
        rep, ser = pair_report(ev, own, obs, certs, t0)
        pairs.append(rep)
        series[(own, obs)] = ser
    relying: dict[str, list[Period]] = {}
    for (_, obs), certs in by_pair.items():
        relying.setdefault(obs, []).extend(pair_periods(certs))
    tolerance = _delay_tolerance_s(ev.info.extra)
    broadcasters = [
        broadcaster_report(ev, vid, tr, relying.get(vid, []), tolerance) for vid, tr in sorted(ev.tracks.items())
    ]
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
        method={
            **_METHOD,
            "tau_dm": f"a delay counts against tau_dm only beyond tau_dm + {tolerance * 1000:g} ms, the monitor's "
            "delay_tolerance_s (the receiving side's own path); the recorded monitor's value when the file has it",
        },
        series=series,
    )


def _delay_tolerance_s(extra: Mapping[str, Mapping[str, str]]) -> float:
    """The recorded monitor's ``delay_tolerance_s`` (``utm.monitor`` metadata), else the default."""
    try:
        value = json.loads(extra.get("utm.monitor", {}).get("monitor_config", "{}")).get("delay_tolerance_s")
    except (json.JSONDecodeError, AttributeError):
        value = None
    return float(value) if isinstance(value, int | float) and value >= 0 else DELAY_TOLERANCE_S


def report_files(files: Sequence[Path]) -> AuditReport:
    """:func:`build_report` of :func:`utm.audit.evidence.collect` of ``files``."""
    return build_report(collect(files))
