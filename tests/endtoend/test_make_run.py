"""The main job (`make run` = `utm run`) end to end: a real `utm serve`, REST, Zenoh, `utm sim run`, MCAP, audit.

The flights are the scenario's full 30 s each, in real time, so this test takes about 100 s: shortened
flights end with the pair still close, and its stale tracks are then judged against the next case's radius.
"""

from pathlib import Path

import pytest

from utm.endtoend import run_end_to_end

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_make_run_flags_case_c_and_not_case_b(tmp_path: Path) -> None:
    lines: list[str] = []
    result = run_end_to_end(tmp_path / "run", cases=("B", "C"), echo=lines.append)
    text = "\n".join(lines)

    by_case = {o.case: o for o in result.outcomes}
    assert set(by_case) == {"B", "C"}
    # radii certified through the REST API, from the paper's Table I (r_s + r_o = 14.30 + 10, 22.31 + 10)
    assert by_case["B"].radii == {"uav <- obstacle": pytest.approx(24.3026, abs=1e-4)}
    assert by_case["C"].radii == {"uav <- obstacle": pytest.approx(32.3096, abs=1e-4)}
    assert by_case["B"].alerts["violation"] == 0, text
    assert by_case["C"].alerts["violation"] >= 1, text
    assert "VIOLATION" in text  # printed live as it arrived

    assert result.recordings and all(p.stat().st_size > 0 for p in result.recordings)
    assert result.report_html is not None and result.report_html.is_file()
    assert "audit report of the recordings" in text
