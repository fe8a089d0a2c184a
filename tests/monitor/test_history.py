"""Ownship-time alignment: the monitor reproduces the on-board e_o when both estimates reach it late.

Alignment belongs to ``threshold="fixed"``; under ``held_age`` the ownship's age term covers the delay.
"""

from __future__ import annotations

import numpy as np

from tests.monitor.helpers import T0, S, certify, obs, obstacle, uav
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot
from utm.monitor.history import StateHistory

VS = (uav("u", l=5.0), obstacle("o"))
CERT = certify(VS, "u", "o")
TAU = S  # both broadcasts reach the monitor 1 s after sending; the obstacle's reaches the ownship alike


def test_aligned_e_o_is_the_on_board_one() -> None:
    """Obstacle at 5 m/s toward a hovering ownship; packets every 0.1 s, delayed by 1 s."""
    eng = MonitorEngine(MonitorConfig(threshold="fixed", history_step_s=0.05), RegistrySnapshot(VS, (CERT,)))
    plain = MonitorEngine(MonitorConfig(threshold="fixed", align_ownship_time=False), RegistrySnapshot(VS, (CERT,)))
    x = lambda t_s: 100.0 - 5.0 * t_s  # noqa: E731
    for k in range(60):
        t = T0 + k * S // 10
        batch = obs([("u", k, t, (0, 0, 100), (0, 0, 0)), ("o", k, t, (x(k / 10), 0, 100), (-5, 0, 0))], delay_ns=TAU)
        for e in (eng, plain):
            e.ingest(batch)
    now = T0 + 59 * S // 10 + TAU
    eng.evaluate(now)
    plain.evaluate(now)
    # on board at the ownship's latest send time s = 5.9 s: it held the obstacle packet sent at 4.9 s
    s_i = 5.9
    xi_own = np.array([0.0, 0, 100])
    xi_obs_held = np.array([x(s_i - 1.0) - 5.0 / 5.0, 0, 100])
    on_board = float(np.linalg.norm(xi_own - xi_obs_held))
    assert abs(float(eng._last_eval.e_norm[0]) - on_board) < 1e-9
    # without alignment the monitor pairs it with the packet sent at 5.9 s: 5 m too close
    assert abs(float(plain._last_eval.e_norm[0]) - (on_board - 5.0)) < 1e-9
    assert int(eng._last_eval.obs_send_ns[0]) == T0 + 49 * S // 10


def test_history_buckets_and_lookup() -> None:
    h = StateHistory(depth=4, step_s=1.0)
    h.grow(2)
    rows = np.array([0])
    for k, recv in enumerate([10 * S, 10 * S + S // 2, 11 * S, 12 * S, 13 * S, 14 * S]):
        h.record(rows, np.array([recv]), np.array([recv - 1]), np.array([[float(k), 0, 0]]), np.zeros((1, 3)))
    # buckets 10 (two packets, the later wins), 11, 12, 13, 14 -> depth 4 keeps 11..14
    found, pos, _, _ = h.as_of(np.array([0, 0, 0]), np.array([11 * S + 1, 14 * S, 10 * S + S // 2]))
    assert found.tolist() == [True, True, False]
    assert pos[0, 0] == 2.0 and pos[1, 0] == 5.0
    found, _, _, _ = h.as_of(np.array([1]), np.array([20 * S]))
    assert not found[0]  # nothing recorded for row 1
