"""Section IV.C: formation under delay and the symmetric head-on encounter."""

import numpy as np

from utm.paper.discussion import formation_run, head_on_run, settling_time


def test_settling_time() -> None:
    t = np.arange(5.0)
    assert settling_time(t, np.array([5, 2, 0.5, 0.2, 0.1])) == 2.0
    assert settling_time(t, np.array([5, 0.5, 2, 0.2, 3])) is None
    assert settling_time(t, np.zeros(5)) == 0.0


def test_formation_settles_without_delay_and_not_with_a_long_equal_delay() -> None:
    t, err = formation_run(0.0, T=20.0)
    assert settling_time(t, err) is not None
    t, err = formation_run(1.0, T=20.0)
    assert settling_time(t, err) is None
    t, err = formation_run(1.0, own_delayed=False, T=20.0)
    assert settling_time(t, err) is not None


def test_symmetric_head_on_deadlocks_without_keep_right_and_not_with_it() -> None:
    stuck, _ = head_on_run(0.0, False, duration=20.0, step=0.02)
    assert stuck.deadlock and stuck.stalled_s > 10.0
    assert stuck.min_true_margin > 0
    free, _ = head_on_run(0.25, False, duration=20.0, step=0.02)
    assert not free.deadlock
