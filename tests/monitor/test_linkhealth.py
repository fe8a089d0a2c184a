"""Link statistics and assumption alerts: loss, delay, silence; the stale bound's derivation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.monitor.helpers import T0, S, certify, obs, obstacle, uav
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot, stale_after_s
from utm.monitor.linkhealth import wilson_lower

T_S = 0.1
VS = (uav("u"), obstacle("o", T_s=T_S, theta_m=0.1, tau_dm=0.5))
CERT = certify(VS, "u", "o")


def fly(eng: MonitorEngine, n: int, lost: np.ndarray, delay_s: np.ndarray, start: int = 0) -> None:
    """Obstacle broadcasts seq ``start..start+n-1`` every T_s; ``lost`` ones never arrive."""
    for k in range(n):
        seq = start + k
        t = T0 + int(seq * T_S * S)
        rows = [("u", seq, t, (0, 0, 100), (0, 0, 0))]
        if not lost[k]:
            rows.append(("o", seq, t, (500, 0, 100), (0, 0, 0)))
        eng.ingest(obs(rows, recv_ns=t + int(delay_s[k] * S)))


def test_loss_above_theta_m_raises_assumption_violated_then_clears() -> None:
    rng = np.random.default_rng(1)
    eng = MonitorEngine(MonitorConfig(link_window=128), RegistrySnapshot(VS, (CERT,)))
    fly(eng, 300, rng.random(300) < 0.5, np.full(300, 0.05))
    check = eng.check_links(T0 + int(300 * T_S * S))
    (alert,) = check.alerts
    assert alert.kind == "assumption_violated" and alert.certificate_id == CERT.certificate_id
    assert alert.ownship_id == "u" and alert.obstacle_id == "o" and alert.detail.startswith("loss")
    report = {r.vehicle_id: r for r in check.reports}["o"]
    assert report.loss_rate is not None and 0.3 < report.loss_rate < 0.7
    # the same alert is not repeated while it lasts
    assert eng.check_links(T0 + int(300 * T_S * S) + 1).alerts == []
    fly(eng, 300, np.zeros(300, dtype=bool), np.full(300, 0.05), start=300)
    (back,) = eng.check_links(T0 + int(600 * T_S * S)).alerts
    assert back.kind == "clear" and "hold again" in back.detail


def test_loss_within_theta_m_gives_no_alarm() -> None:
    rng = np.random.default_rng(2)
    eng = MonitorEngine(MonitorConfig(), RegistrySnapshot(VS, (CERT,)))
    alarms = 0
    for block in range(20):
        fly(eng, 64, rng.random(64) < 0.1, np.full(64, 0.05), start=block * 64)
        alarms += len(eng.check_links(T0 + int((block + 1) * 64 * T_S * S)).alerts)
    assert alarms == 0


def test_delay_beyond_tau_dm_counts_as_loss() -> None:
    eng = MonitorEngine(MonitorConfig(), RegistrySnapshot(VS, (CERT,)))
    fly(eng, 100, np.zeros(100, dtype=bool), np.full(100, 0.9))  # tau_dm = 0.5 s
    (alert,) = eng.check_links(T0 + int(101 * T_S * S)).alerts
    assert alert.kind == "assumption_violated" and alert.detail.startswith("delay")
    report = {r.vehicle_id: r for r in eng.check_links(T0 + int(101 * T_S * S)).reports}["o"]
    assert report.delay_p50_s == pytest.approx(0.9) and report.delay_max_s == pytest.approx(0.9)
    assert report.interval_mean_s == pytest.approx(T_S) and report.loss_rate == 0.0


def test_silent_track_is_stale() -> None:
    eng = MonitorEngine(MonitorConfig(), RegistrySnapshot(VS, (CERT,)))
    fly(eng, 50, np.zeros(50, dtype=bool), np.full(50, 0.05))
    last = T0 + int(49 * T_S * S) + int(0.05 * S)
    limit = stale_after_s(T_S, 0.1, 0.5, 1e-6, 0.5)
    assert eng.check_links(last + int((limit - 0.01) * S)).alerts == []
    check = eng.check_links(last + int((limit + 0.01) * S))
    assert [a.kind for a in check.alerts] == ["assumption_violated"] and "stale" in check.alerts[0].detail
    assert {r.vehicle_id: r.stale for r in check.reports}["o"] is True


def test_stale_bound_derivation() -> None:
    # theta_m = 0: one interval plus the worst delay plus the tolerance
    assert stale_after_s(0.1, 0.0, 0.2, 1e-6, 0.5) == pytest.approx(0.1 + 0.2 + 0.5)
    # theta_m = 0.1: k = 6 losses in a row have probability 1e-6
    k = math.ceil(math.log(1e-6) / math.log(0.1))
    assert k == 6
    assert stale_after_s(0.1, 0.1, 0.2, 1e-6, 0.0) == pytest.approx((k + 1) * 0.1 + 0.2)
    # and the probability that a link within its assumptions exceeds it is <= alpha (simulated)
    rng = np.random.default_rng(3)
    theta, T_s, tau = 0.3, 0.1, 0.2
    limit = stale_after_s(T_s, theta, tau, 1e-3, 0.0)
    n = 200_000
    recv = np.arange(n) * T_s + rng.uniform(0, tau, n)
    recv = np.sort(recv[rng.random(n) >= theta])
    assert np.mean(np.diff(recv) > limit) <= 1e-3


def test_wilson_lower_bound() -> None:
    assert wilson_lower(0, 0, 3.0) == 0.0
    lo = float(wilson_lower(50, 100, 1.96))
    assert 0.40 < lo < 0.41  # the textbook 95% Wilson interval of 50/100 is [0.404, 0.596]
