"""Link checks of formula 2 certificates: a loss run beyond n_max and a held age beyond the bound, at once.

And the stale bound's false-alarm rate per flight hour for formula 1 links.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.monitor.helpers import T0, S, certify, obs, obstacle, uav
from utm.core import FORMULA2_NAME, age_bound
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot
from utm.monitor.config import stale_false_alarm_per_hour

T_S, TAU, N_MAX = 0.1, 0.5, 3
VS = (uav("u"), obstacle("o", T_s=T_S, theta_m=0.1, tau_dm=TAU))
BOUND = float(age_bound(TAU, T_S, N_MAX))
CERT2 = dataclasses.replace(
    certify(VS, "u", "o"),
    formula_name=FORMULA2_NAME,
    n_max=N_MAX,
    age_bound_s=BOUND,
    run_probability_per_hour=2.5e-7,
)


def fly(eng: MonitorEngine, seqs: list[int], delay_s: float = 0.05) -> None:
    for seq in seqs:
        t = T0 + int(seq * T_S * S)
        eng.ingest(obs([("u", seq, t, (0, 0, 100), (0, 0, 0))], recv_ns=t + int(delay_s * S)))
        eng.ingest(obs([("o", seq, t, (500, 0, 100), (0, 0, 0))], recv_ns=t + int(delay_s * S)))


def at(seq: float) -> int:
    return T0 + int(seq * T_S * S) + int(0.06 * S)


def test_a_run_of_n_max_losses_is_within_and_one_more_is_violated_at_once() -> None:
    eng = MonitorEngine(MonitorConfig(), RegistrySnapshot(VS, (CERT2,)))
    fly(eng, [0, 1, 2, 6, 7])  # 3, 4, 5 missing: a run of n_max
    assert eng.check_links(at(7)).alerts == []
    fly(eng, [12, 13])  # 8..11 missing: a run of n_max + 1, one check, no statistics
    (alert,) = eng.check_links(at(13)).alerts
    assert alert.kind == "assumption_violated" and alert.assumption == "loss"
    assert alert.detail.startswith("run: 4 sequence numbers missing in a row vs n_max 3")
    assert "2.5e-07 per flight hour" in alert.detail
    assert (alert.measured, alert.certified) == (4.0, 3.0) and alert.certificate_id == CERT2.certificate_id
    fly(eng, [14, 15])
    (back,) = eng.check_links(at(15)).alerts
    assert back.kind == "clear"


def test_held_age_beyond_the_bound_is_violated_while_it_lasts() -> None:
    eng = MonitorEngine(MonitorConfig(), RegistrySnapshot(VS, (CERT2,)))
    fly(eng, list(range(10)))
    last_send = T0 + int(9 * T_S * S)
    tol = MonitorConfig().delay_tolerance_s
    assert eng.check_links(last_send + int((BOUND + tol - 0.01) * S)).alerts == []
    (alert,) = eng.check_links(last_send + int((BOUND + tol + 0.01) * S)).alerts
    assert alert.assumption == "stale" and alert.detail.startswith("age: ")
    assert alert.measured == pytest.approx(BOUND + tol + 0.01) and alert.certified == pytest.approx(BOUND)
    # the statistical stale bound of formula 1 would wait far longer (7 T_s + tau_dm + 0.5 s)
    assert BOUND + tol < 7 * T_S + TAU + 0.5


def test_formula_1_certificate_keeps_the_statistical_checks() -> None:
    cert1 = certify(VS, "u", "o")
    eng = MonitorEngine(MonitorConfig(), RegistrySnapshot(VS, (cert1,)))
    fly(eng, [0, 1, 2, 12, 13])  # a run of 9: no alarm from one run (not statistically clear yet)
    assert eng.check_links(at(13)).alerts == []


def test_stale_false_alarm_rate_per_flight_hour() -> None:
    alpha = 1e-6
    n = 3600 / T_S
    assert float(stale_false_alarm_per_hour(alpha, T_S)) == pytest.approx(1 - (1 - alpha) ** n, rel=1e-9)
    assert float(stale_false_alarm_per_hour(alpha, T_S)) == pytest.approx(0.0354, abs=1e-4)  # not 1e-6
    eng = MonitorEngine(MonitorConfig(stale_alpha=alpha), RegistrySnapshot(VS, (CERT2,)))
    fly(eng, [0, 1, 5])
    report = {r.vehicle_id: r for r in eng.check_links(at(5)).reports}
    assert report["o"].longest_run == 3
    assert report["o"].stale_false_alarm_per_hour == pytest.approx(float(stale_false_alarm_per_hour(alpha, T_S)))
    assert np.isclose(report["u"].stale_false_alarm_per_hour or 0.0, float(stale_false_alarm_per_hour(alpha, 0.1)))
