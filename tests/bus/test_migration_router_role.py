"""Migration 0009 (the ``router`` role of bus credentials): up with data in place, down, up again; SQLite and
PostgreSQL.  Down is refused while router credentials are recorded, and then changes nothing."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import Engine, text
from sqlalchemy.exc import IntegrityError

from utm.registry.db import alembic_config, upgrade_to_head

REVISION = "0009"
PREVIOUS = "0008"
INSERT = text(
    "INSERT INTO bus_credentials (serial, common_name, role, operator_id, label, not_before, not_after,"
    " issued_at) VALUES (:serial, :cn, :role, NULL, '', '2026-05-01 12:00:00', '2026-05-02 12:00:00',"
    " '2026-05-01 12:00:00')"
)


def _roles(engine: Engine) -> list[str]:
    with engine.connect() as conn:
        return list(conn.execute(text("SELECT role FROM bus_credentials ORDER BY serial")).scalars())


def test_router_role_migrates_up_and_down(empty_engine: Engine) -> None:
    engine = empty_engine
    command.upgrade(alembic_config(engine), PREVIOUS)
    with engine.begin() as conn:
        conn.execute(INSERT, {"serial": "01", "cn": "service.01", "role": "service"})
    with pytest.raises(IntegrityError), engine.begin() as conn:  # no router role before it
        conn.execute(INSERT, {"serial": "02", "cn": "router.02", "role": "router"})

    command.upgrade(alembic_config(engine), REVISION)
    with engine.begin() as conn:
        conn.execute(INSERT, {"serial": "02", "cn": "router.02", "role": "router"})
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(INSERT, {"serial": "03", "cn": "x.03", "role": "pilot"})
    assert _roles(engine) == ["service", "router"]

    with pytest.raises(RuntimeError, match="router credential"):
        command.downgrade(alembic_config(engine), PREVIOUS)
    assert _roles(engine) == ["service", "router"]  # refused: nothing changed
    with engine.begin() as conn:
        conn.execute(text("DELETE FROM bus_credentials WHERE role = 'router'"))
    command.downgrade(alembic_config(engine), PREVIOUS)
    assert _roles(engine) == ["service"]
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(INSERT, {"serial": "02", "cn": "router.02", "role": "router"})
    upgrade_to_head(engine)
    with engine.begin() as conn:
        conn.execute(INSERT, {"serial": "02", "cn": "router.02", "role": "router"})
