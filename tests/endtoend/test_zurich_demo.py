"""The real-data demo (`utm run --scenario zurich`) end to end: the real Rega helicopter flight of `traffic`'s
samples, replayed by `utm bridge adsb` onto the secured bus, is judged by the monitor against simulated drones.

The same run as the demo (router, `utm serve`, REST certification, `utm sim run`, the bridge process, audit),
shortened: the drones fly 25 s instead of 60, and the replay starts 285 s into the recording instead of 270,
so the helicopter passes survey-1 about 13 s into the flight.  About 60-90 s.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from utm.endtoend_zurich import CREWED_OPERATOR, HELICOPTER, run_zurich

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SCENARIO = Path(__file__).resolve().parents[2] / "sim_agents" / "scenarios" / "zurich.toml"


def test_zurich_demo_raises_violations_on_the_real_helicopter_track(tmp_path: Path) -> None:
    short = tmp_path / "zurich_short.toml"
    text = SCENARIO.read_text(encoding="utf-8")
    assert "duration = 60.0" in text
    short.write_text(text.replace("duration = 60.0", "duration = 25.0"), encoding="utf-8")
    lines: list[str] = []
    result = run_zurich(tmp_path / "run", echo=lines.append, scenario=short, from_s=285.0)
    out = "\n".join(lines)

    (live,) = result.outcomes
    assert live.alerts["violation"] >= 1, out
    assert live.first_violation is not None and live.first_violation.obstacle_id == HELICOPTER
    assert live.first_violation.ownship_id in ("survey-1", "survey-2")
    # every violation printed live is a drone against the real helicopter, never mapper (1.2 km away) ...
    violations = [line for line in lines if re.search(r"\] VIOLATION ", line)]
    assert violations and all(f"<- {HELICOPTER}" in line for line in violations), out
    assert not any("mapper <- " in line for line in violations), out
    # ... whose certificates were issued on its provisional registration (the worst row: no emitter category)
    certified = {c.pair: c for c in live.certified}
    heli = certified[f"survey-1 <- {HELICOPTER}"]
    assert heli.v_o == pytest.approx(155.0) and heli.r_m_plus_r_o == pytest.approx(1.0 + 50.0)
    assert "provisional registration created" in out, out
    # the bridge published the replayed states and dropped none
    m = re.search(r"ADS-B bridge: published (\d+) states of 1 vehicles.*\| dropped 0 \|", out)
    assert m is not None and int(m.group(1)) >= 20, out

    from utm.registry.db import create_engine_for, session_factory
    from utm.registry.models import Vehicle
    from utm.settings import Settings

    engine = create_engine_for(Settings(data_dir=tmp_path / "run" / "data").resolved_database_url())
    try:
        with session_factory(engine)() as s:
            row = s.get(Vehicle, HELICOPTER)
            assert row is not None and row.provisional and row.operator_id == CREWED_OPERATOR
            assert row.kind == "obstacle" and (row.r_o, row.v_o) == (50.0, 155.0)
    finally:
        engine.dispose()
    # the recorder kept the real trajectory, and the monitor's plausibility gate refused none of it
    assert result.report is not None and result.report.rejections_by_kind == {}, result.report.rejections_by_kind
    pairs = {(p.ownship_id, p.obstacle_id): p for p in result.report.pairs}
    recorded = pairs[("survey-1", HELICOPTER)]
    assert recorded.violation_s > 0 and recorded.min_e_o is not None and recorded.min_e_o < 100.0  # passes close
    assert pairs[("mapper", HELICOPTER)].violation_s == 0
