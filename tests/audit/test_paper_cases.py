"""The paper's Table I cases B and C, flown by sim_agents, watched by the real monitor, recorded and audited.

Case B satisfies condition (iii): the monitor raises no violation and the
report shows ``||e_o||`` staying above ``r_s + r_o``.  Case C violates it
on purpose: the monitor raises a violation and the report shows the radius
crossed.  In both, replay through a fresh monitor reproduces every alert.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.audit.paper_cases import record_paper_case
from utm.audit.render import render_html
from utm.audit.replay import replay
from utm.audit.report import report_files


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[list, Path]]:
    out = {}
    for case in ("B", "C"):
        # 16 s: the obstacle passes the UAV at t = 8 s; the rest of the paper's 30 s is the UAV flying home
        live, path, _ = record_paper_case(tmp_path_factory.mktemp(case), "paper_one_obstacle", case, duration_s=16.0)
        out[case] = (live, path)
    return out


def _pair(path: Path):  # type: ignore[no-untyped-def]
    r = report_files([path])
    return r, next(p for p in r.pairs if (p.ownship_id, p.obstacle_id) == ("uav", "obstacle"))


@pytest.mark.slow
def test_case_b_stays_outside_its_radius(cases: dict[str, tuple[list, Path]]) -> None:
    live, path = cases["B"]
    _, p = _pair(path)
    assert not [a for a in live if a.kind == "violation"]
    assert p.r_s_plus_r_o == pytest.approx(14.30 + 10.0, abs=0.01)
    assert p.alerts_by_kind.get("violation", 0) == 0 and p.violation_s == 0.0
    assert p.min_true_distance is not None and p.true_below_r_m_plus_r_o is False
    assert p.min_e_o is not None and p.e_o_below_radius is False, p


@pytest.mark.slow
def test_case_c_crosses_its_radius(cases: dict[str, tuple[list, Path]], tmp_path: Path) -> None:
    live, path = cases["C"]
    r, p = _pair(path)
    violations = [a for a in live if a.kind == "violation" and a.ownship_id == "uav"]
    assert violations
    assert p.r_s_plus_r_o == pytest.approx(22.31 + 10.0, abs=0.01)
    assert p.alerts_by_kind["violation"] == len(violations)
    assert p.first_violation_ns == violations[0].eval_time_ns
    assert p.e_o_below_radius is True and p.violation_s > 0
    assert p.min_e_o_alerted == min(a.e_o_norm for a in live if a.ownship_id == "uav" and a.e_o_norm is not None)
    render_html(r, tmp_path / "html")
    assert (tmp_path / "html" / "pair_uav__obstacle.png").stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.parametrize("case", ["B", "C"])
def test_replay_reproduces_the_paper_case(cases: dict[str, tuple[list, Path]], case: str) -> None:
    live, path = cases[case]
    result = replay([path])
    assert result.mode == "exact", result.notes
    assert result.ok and result.matched == len(live), (result.missing, result.extra)
