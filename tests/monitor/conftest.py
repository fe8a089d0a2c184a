"""Fixtures of the monitor's service tests: a real SQLite registry seeded with the paper's case B."""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from utm.registry import certification, links, operators, vehicles
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head

# Section IV.A.1, case B (T_s = 0.01 s in the paper; 0.1 s here so tests stay short)
UAV_B = {"r_m": 5.0, "l": 5.0, "v_m": 10.0, "b": 3.0, "v_b": 3.0}
BALLOON_B = {"r_o": 10.0, "v_o": 5.0}
LINK_B = {"T_s": 0.1, "tau_dm": 1.0, "theta_m": 0.1, "b_o": 1.0, "v_bo": 1.0}
ISSUED = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)


@pytest.fixture
def registry_sessions(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    engine = create_engine_for(f"sqlite:///{tmp_path / 'registry.sqlite3'}")
    upgrade_to_head(engine)
    factory = session_factory(engine)
    with unit_of_work(factory) as s:
        operators.create_operator(s, id="op1", name="Operator 1", now=ISSUED)
        vehicles.create_vehicle(s, id="uav-1", operator_id="op1", kind="uav", now=ISSUED, **UAV_B)
        vehicles.create_vehicle(s, id="balloon-1", operator_id="op1", kind="obstacle", now=ISSUED, **BALLOON_B)
        for vid in ("uav-1", "balloon-1"):
            links.declare_link(s, vehicle_id=vid, source="test", now=ISSUED, **LINK_B)
        certification.certify_pair(
            s,
            ownship_id="uav-1",
            obstacle_id="balloon-1",
            issued_by="test",
            validity=dt.timedelta(days=3650),
            now=ISSUED,
        )
    yield factory
    engine.dispose()
