"""The main job (`make run` = `utm run`) end to end: a real `utm serve`, REST, Zenoh, `utm sim run`, MCAP, audit.

Certificates are formula 2's (the service's default); the paper's formula 1 radius is printed beside each.

The flights are the scenario's full 30 s each, in real time, so this test takes about 100 s: shortened
flights end with the pair still close, and its stale tracks are then judged against the next case's radius.
"""

from pathlib import Path

import pytest

from utm.endtoend import run_end_to_end
from utm.endtoend_explain import explain_case

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_make_run_certifies_by_formula_2_and_flags_case_c(tmp_path: Path) -> None:
    lines: list[str] = []
    result = run_end_to_end(tmp_path / "run", cases=("B", "C"), echo=lines.append)
    text = "\n".join(lines)

    by_case = {o.case: o for o in result.outcomes}
    assert set(by_case) == {"B", "C"}
    # certified through the REST API by the service's default, formula 2 at 1e-6 per flight hour ...
    assert by_case["B"].radii == {"uav <- obstacle": pytest.approx(26.0171, abs=1e-4)}  # r_s 16.02 + r_o 10
    assert by_case["C"].radii == {"uav <- obstacle": pytest.approx(43.9971, abs=1e-4)}  # r_s 34.00 + r_o 10
    (b,), (c,) = by_case["B"].certified, by_case["C"].certified
    assert (b.formula, b.n_max, c.n_max) == ("utm/held-age-bound 2.0.0", 11, 16)
    assert b.age_bound_s == pytest.approx(1.0 + 12 * 0.01) and c.age_bound_s == pytest.approx(2.0 + 17 * 0.01)
    assert b.tau_dm_meaning is not None and b.tau_dm_meaning.startswith("transport delay")
    assert b.run_probability is not None and b.run_probability <= 1e-6
    # ... with the paper's formula 1 on the same inputs beside it (Table I: r_s + r_o = 14.30 + 10, 22.31 + 10)
    assert b.paper_r_s_plus_r_o == pytest.approx(24.3026, abs=1e-4)
    assert c.paper_r_s_plus_r_o == pytest.approx(32.3096, abs=1e-4)
    assert by_case["C"].alerts["violation"] >= 1, text
    assert "VIOLATION" in text  # printed live as it arrived
    # Both cases fly at the radius just certified (formula 2). Nothing touches, and case B's on-board estimate
    # stays outside r_s + r_o (Theorem B's premise), yet the monitor, holding both tracks 1 s old, cannot prove
    # the pair apart (Theorem A'): the explanation says so, from the run's own numbers.
    why_b = "\n".join(explain_case(by_case["B"], result.report))
    assert "no collision" in why_b and "Theorem B's premise held" in why_b, why_b
    # ... and once every packet is in, the recording does prove it (ages of T_s = 0.01 s instead of 1 s)
    assert "proves the pair apart throughout" in why_b, why_b
    why_c = "\n".join(explain_case(by_case["C"], result.report))
    assert "first violation" in why_c and "no collision" in why_c, why_c
    assert "condition (iii) v_m >= v_o + v_b + v_bo fails here" in why_c, why_c  # case C breaks (iii) on purpose

    assert result.recordings and all(p.stat().st_size > 0 for p in result.recordings)
    assert result.report_html is not None and result.report_html.is_file()
    assert "audit report of the recordings" in text
    # every real broadcast of both flights was accepted: case C flies the same ids as case B from other
    # starting points, and the plausibility gate once refused 316 of its states against case B's old tracks
    assert result.report is not None and result.report.rejections_by_kind == {}, result.report.rejections_by_kind
