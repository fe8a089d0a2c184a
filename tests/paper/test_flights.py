"""Section IV one-obstacle runs, shortened: the qualitative results the paper reports."""

import pytest

from utm.paper.flights import RUNS, fly_run, summarise

RUN = {r.key: r for r in RUNS}


@pytest.mark.parametrize("key", ["one-A", "one-B"])
def test_with_condition_iii_e_o_stays_above_and_no_collision(key: str) -> None:
    run = RUN[key]
    s = summarise(run, fly_run(run, duration=15.0))
    assert s.condition_iii
    assert s.e_o_first_below is None
    assert s.true_first_below is None
    assert s.agreement == "agrees"


def test_case_c_breaks_e_o_but_not_the_true_distance() -> None:
    run = RUN["one-C"]
    s = summarise(run, fly_run(run, duration=15.0))
    assert not s.condition_iii
    assert s.e_o_first_below is not None and 0 < s.e_o_first_below < 15
    assert s.true_first_below is None
    assert s.agreement.startswith("agrees qualitatively")


def test_case_b_radius_is_table_i() -> None:
    run = RUN["one-B"]
    s = summarise(run, fly_run(run, duration=1.0))
    assert round(s.r_s, 2) == 14.30
    assert s.r_s_plus_r_o == pytest.approx(s.r_s + 10.0)
