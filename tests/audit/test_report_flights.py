"""Two flights of the same vehicle ids in one recording: each judged against the certificate in force then.

Flight 1 (10 Hz) under ``cert-1`` (``r_s + r_o`` = 3 m), flight 2 (5 Hz, sequence
numbers from 0 again) under ``cert-2`` (6 m), issued when ``cert-1`` was
superseded.  The geometry is the same in both: ``a`` flies east at 5 m/s past
``b`` hovering 4 m north of its track, so ``min ||e_o|| = 4`` m each time — safe
against 3 m, a violation against 6 m.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from tests.audit.conftest import AIRSPACE, FRAME, T0, alert
from utm.audit import FileInfo, LogFile
from utm.audit.evidence import Certificate
from utm.audit.links import restart_points
from utm.audit.periods import pair_periods
from utm.audit.render import _step_line, render_json, render_text
from utm.audit.report import AuditReport, report_files
from utm.wire import VehicleState, encode, keys

S = 1_000_000_000
L_OWN = 2.5  # 5 m/s / l = 2 m: the minimum falls on a sample in both flights (x_a = -2 m)
SUPERSEDED_AT = T0 + 20 * S
FLIGHT2 = T0 + 30 * S
# flight: (start, period ns, samples, lose b's seq where seq % k == k - 1, delay ns)
FLIGHTS = ((T0, S // 10, 121, 10, 20_000_000), (FLIGHT2, S // 5, 61, 4, 80_000_000))
INPUTS = (
    {"l": L_OWN, "r_m": 1.0, "r_o": 1.0, "T_s": 0.1, "theta_m": 0.1, "tau_dm": 0.05},
    {"l": L_OWN, "r_m": 1.0, "r_o": 1.0, "T_s": 0.2, "theta_m": 0.2, "tau_dm": 0.1},
)


def _states(vid: str, enu: np.ndarray, vel: tuple[float, float, float], t_ns: np.ndarray) -> list[VehicleState]:
    lat, lon, alt = FRAME.to_geodetic(enu)
    return [
        VehicleState(vid, i, int(t), float(la), float(lo), float(al), *vel)
        for i, (t, la, lo, al) in enumerate(zip(t_ns, lat, lon, alt, strict=True))
    ]


def _fly(log: LogFile, start: int, period: int, n: int, lose: int, delay: int, alerts: dict[int, str]) -> None:
    t = start + np.arange(n) * period
    x_a = -30.0 + 5.0 * (t - start) / 1e9
    a = _states("a", np.column_stack([x_a, np.zeros_like(x_a), np.full_like(x_a, 20.0)]), (5.0, 0.0, 0.0), t)
    b = _states("b", np.tile([0.0, 4.0, 20.0], (n, 1)), (0.0, 0.0, 0.0), t)
    for i in range(n):
        for s in (a[i], b[i]):
            log.write(keys.truth_key(AIRSPACE, "op", s.vehicle_id), encode(s), s.send_time_ns, s.send_time_ns)
            if s.vehicle_id == "b" and i % lose == lose - 1:
                continue
            log.write(keys.state_key(AIRSPACE, "op", s.vehicle_id), encode(s), s.send_time_ns + delay, s.send_time_ns)
        if i in alerts:
            at = int(t[i]) + delay
            log.write(keys.alert_key(AIRSPACE, "op", "a", "b"), encode(alert(alerts[i], at, 5.0, 6.0)), at, at)


def _write(path: Path) -> None:
    from utm.audit.records import CertificateEvent

    buf = io.BytesIO()
    log = LogFile(buf, FileInfo(airspace=AIRSPACE, started_at_ns=T0 - S, frame=FRAME), chunk_size=8192)

    def cert(event: str, cid: str, r_s: float, at: int, inputs: dict[str, float]) -> None:
        ev = CertificateEvent(event, cid, "a", "b", r_s, r_s + 1.0, at, r_m=1.0, r_o=1.0, inputs=inputs)  # type: ignore[arg-type]
        log.write_certificate(ev, at)

    cert("issued", "cert-1", 2.0, T0 - S, INPUTS[0])
    _fly(log, *FLIGHTS[0], alerts={50: "advisory", 65: "clear"})  # advisory 1.5 s
    cert("superseded", "cert-1", 2.0, SUPERSEDED_AT, INPUTS[0])
    cert("issued", "cert-2", 5.0, SUPERSEDED_AT, INPUTS[1])
    _fly(log, *FLIGHTS[1], alerts={20: "violation", 30: "clear"})  # violation 2.0 s
    log.finish()
    path.write_bytes(buf.getvalue())


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> AuditReport:
    path = tmp_path_factory.mktemp("flights") / "two-flights.mcap"
    _write(path)
    return report_files([path])


def test_each_flight_is_judged_against_its_own_certificate(report: AuditReport) -> None:
    [p] = [p for p in report.pairs if (p.ownship_id, p.obstacle_id) == ("a", "b")]
    one, two = p.periods
    assert (one.certificate_id, one.from_ns, one.until_ns) == ("cert-1", T0 - S, SUPERSEDED_AT)
    assert (two.certificate_id, two.from_ns, two.until_ns) == ("cert-2", SUPERSEDED_AT, None)
    # flight 1: min ||e_o|| = 4 at x_a = -2 m (t = 5.6 s, sample 56) against 3 m: safe
    assert one.min_e_o == pytest.approx(4.0, abs=1e-3) and one.min_e_o_at_ns == T0 + 56 * S // 10
    assert one.r_s_plus_r_o == 3.0 and one.margin == pytest.approx(1.0, abs=1e-3)
    assert one.e_o_below_radius is False and one.verdict == "advisory"
    assert one.advisory_s == pytest.approx(1.5) and one.violation_s == 0.0
    assert one.e_o_samples == 121 - 1  # the first ownship broadcast precedes any obstacle one received
    # flight 2: the same 4 m (t = 5.6 s, sample 28) against 6 m: violation
    assert two.min_e_o == pytest.approx(4.0, abs=1e-3) and two.min_e_o_at_ns == FLIGHT2 + 28 * S // 5
    assert two.r_s_plus_r_o == 6.0 and two.margin == pytest.approx(-2.0, abs=1e-3)
    assert two.e_o_below_radius is True and two.verdict == "violation"
    assert two.violation_s == pytest.approx(2.0) and two.advisory_s == 0.0
    assert two.e_o_samples == 61 - 1  # no state of flight 1 is held into flight 2
    # truth: 4 m at x_a = 0 in both, against r_m + r_o = 2 m
    for q, start in ((one, T0), (two, FLIGHT2)):
        assert q.min_true_distance == pytest.approx(4.0, abs=1e-3) and q.min_true_distance_at_ns == start + 6 * S
        assert q.r_m_plus_r_o == 2.0 and q.true_below_r_m_plus_r_o is False
    # the pair: worst period, with its own certificate; totals over both
    assert p.verdict == "violation" and p.certificate_id == "cert-2" and p.r_s_plus_r_o == 6.0
    assert p.margin == pytest.approx(-2.0, abs=1e-3) and p.e_o_below_radius is True
    assert p.advisory_s == pytest.approx(1.5) and p.violation_s == pytest.approx(2.0) and p.open_at_end is None


def test_broadcaster_statistics_per_segment_between_restarts(report: AuditReport) -> None:
    b = {x.vehicle_id: x for x in report.broadcasters}["b"]
    assert b.restarts == 1
    one, two = b.segments
    assert (one.first_seq, one.last_seq, one.samples) == (0, 120, 121 - 12)  # 9, 19, ..., 119 lost
    assert (two.first_seq, two.last_seq, two.samples) == (0, 60, 61 - 15)  # 3, 7, ..., 59 lost
    assert one.loss_rate == pytest.approx(12 / 121) and two.loss_rate == pytest.approx(15 / 61)
    assert one.interval_s == pytest.approx(0.1) and two.interval_s == pytest.approx(0.2)
    assert one.delay_max_s == pytest.approx(0.02) and two.delay_max_s == pytest.approx(0.08)
    assert one.certificate_ids == ("cert-1",) and two.certificate_ids == ("cert-2",)
    assert (one.certified_T_s, one.certified_theta_m, one.certified_tau_dm) == (0.1, 0.1, 0.05)
    assert (two.certified_T_s, two.certified_theta_m, two.certified_tau_dm) == (0.2, 0.2, 0.1)
    assert one.exceeded == () and two.exceeded == ("theta_m",)  # 0.246 > 0.2; 80 ms <= its own 0.1 s
    # overall: segments pooled, each judged against its own certificate (80 ms is not held against 0.05 s)
    assert b.samples == 109 + 46 and b.loss_rate == pytest.approx(27 / 182)
    assert b.interval_s == pytest.approx(0.1)  # median of 108 steps of 0.1 s and 45 of 0.2 s
    assert b.delay_p50_s == pytest.approx(0.02) and b.delay_max_s == pytest.approx(0.08)
    assert b.exceeded == ("theta_m",)
    a = {x.vehicle_id: x for x in report.broadcasters}["a"]
    assert a.restarts == 1 and a.loss_rate == 0.0 and [s.interval_s for s in a.segments] == pytest.approx([0.1, 0.2])
    assert all(s.interval_s is not None and s.interval_s > 0 for x in report.broadcasters for s in x.segments)


def test_text_and_json_show_every_period(report: AuditReport) -> None:
    text = render_text(report)
    assert "a <- b: VIOLATION" in text and "worst period: certificate cert-2" in text
    assert "certificate cert-1" in text and "margin +1.000" in text and "margin -2.000" in text
    assert "1 restart(s)" in text and "segment 1 seq 0..60" in text
    import json

    doc = json.loads(render_json(report))
    assert [q["certificate_id"] for q in doc["pairs"][0]["periods"]] == ["cert-1", "cert-2"]
    assert [q["verdict"] for q in doc["pairs"][0]["periods"]] == ["advisory", "violation"]


def test_the_plot_radius_follows_the_certificate_in_force(report: AuditReport) -> None:
    s = report.series[("a", "b")]
    xs, ys = _step_line(s, "r_s")
    change = (SUPERSEDED_AT - T0) / 1e9  # plots start at the first broadcast, T0
    assert xs == pytest.approx([0.0, change, change, 30.0 + 12.0])  # to the last sample of flight 2
    assert ys == [3.0, 3.0, 6.0, 6.0]
    assert np.isnan(s.e_o).sum() == 1  # the ||e_o|| curve breaks once, at the certificate change


def test_restarts_are_not_reordered_packets() -> None:
    seq = np.array([0, 1, 2, 4, 3, 5, 0, 1, 2], dtype=np.int64)
    send = np.array([0, 1, 2, 4, 3, 5, 100, 101, 102], dtype=np.int64)  # 3 arrives late with its old send time
    assert restart_points(seq, send) == [0, 6]
    replayed = send.copy()
    replayed[6:] = [0, 1, 2]  # old packets again, with their old send times: not a restart
    assert restart_points(seq, replayed) == [0]


def _cert(cid: str, start: int | None, end: int | None) -> Certificate:
    c = Certificate(cid, "a", "b", 1.0, 2.0, {}, start)
    c.in_force_until_ns = end
    return c


def test_periods_fill_gaps_and_cut_overlaps() -> None:
    ps = pair_periods([_cert("late", 50, None), _cert("early", None, 30), _cert("mid", 40, 60)])
    got = [(p.certificate.certificate_id if p.certificate else None, p.start_ns, p.end_ns) for p in ps]
    assert got == [("early", None, 30), (None, 30, 40), ("mid", 40, 50), ("late", 50, None)]
    assert ps[2].ended_by == "superseded by the next certificate of the pair"
    assert [(p.certificate, p.start_ns, p.end_ns) for p in pair_periods([])] == [(None, None, None)]
