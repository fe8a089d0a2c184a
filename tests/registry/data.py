"""Registry test data: Table I case B of the paper, as registry rows."""

from __future__ import annotations

import datetime as dt

from sqlalchemy.orm import Session

from utm.registry import links, operators, vehicles

T0 = dt.datetime(2026, 5, 1, 12, 0, tzinfo=dt.UTC)
HOUR = dt.timedelta(hours=1)
DAY = dt.timedelta(days=1)

# Section IV.A.1, case B: r_m = 5, l = 5, v_m = 10, b = 3, v_b = 3; obstacle r_o = 10, v_o = 5;
# link T_s = 0.01, tau_dm = 1, theta_m = 0.1, b_o = 1, v_bo = 1.  Published r_s = 14.30.
UAV_B = {"r_m": 5.0, "l": 5.0, "v_m": 10.0, "b": 3.0, "v_b": 3.0}
BALLOON_B = {"r_o": 10.0, "v_o": 5.0}
LINK_B = {"T_s": 0.01, "tau_dm": 1.0, "theta_m": 0.1, "b_o": 1.0, "v_bo": 1.0}


def seed_operator(s: Session, op: str = "op1") -> None:
    operators.create_operator(s, id=op, name=f"Operator {op}", now=T0)


def seed_uav(s: Session, vid: str, *, op: str = "op1", link: bool = True, **params: float | None) -> None:
    vehicles.create_vehicle(s, id=vid, operator_id=op, kind="uav", now=T0, **{**UAV_B, **params})
    if link:
        links.declare_link(s, vehicle_id=vid, source="test", now=T0, **LINK_B)


def seed_balloon(s: Session, vid: str, *, op: str = "op1", link: bool = True, **params: float | None) -> None:
    vehicles.create_vehicle(s, id=vid, operator_id=op, kind="obstacle", now=T0, **{**BALLOON_B, **params})
    if link:
        links.declare_link(s, vehicle_id=vid, source="test", now=T0, **LINK_B)
