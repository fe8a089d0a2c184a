"""The bus_credentials migration: up from the previous head with data in place, down, and up again."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic import command
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from utm.registry.db import alembic_config, create_engine_for, upgrade_to_head

REVISION = "0003"
PREVIOUS = "0002"


def test_bus_credentials_migrates_up_and_down_keeping_the_rest(tmp_path: Path) -> None:
    engine = create_engine_for(f"sqlite:///{tmp_path / 'old.sqlite3'}")
    try:
        command.upgrade(alembic_config(engine), PREVIOUS)
        with engine.begin() as conn:
            conn.execute(text("INSERT INTO operators VALUES ('op1', 'Op', '2026-05-01 12:00:00.000000')"))
        command.upgrade(alembic_config(engine), REVISION)
        assert "bus_credentials" in inspect(engine).get_table_names()
        insert = text(
            "INSERT INTO bus_credentials (serial, common_name, role, operator_id, label, not_before, not_after,"
            " issued_at) VALUES (:serial, :cn, :role, :op, '', '2026-05-01 12:00:00.000000',"
            " '2026-05-02 12:00:00.000000', '2026-05-01 12:00:00.000000')"
        )
        with engine.begin() as conn:
            conn.execute(insert, {"serial": "01", "cn": "op.op1.01", "role": "operator", "op": "op1"})
        for bad in (
            {"serial": "02", "cn": "op.x.02", "role": "operator", "op": None},  # an operator role with no operator
            {"serial": "03", "cn": "service.03", "role": "service", "op": "op1"},  # the service acts for no operator
            {"serial": "04", "cn": "op.op1.01", "role": "operator", "op": "op1"},  # a common name used twice
            {"serial": "05", "cn": "x.05", "role": "pilot", "op": None},
        ):
            with pytest.raises(IntegrityError), engine.begin() as conn:
                conn.execute(insert, bad)
        command.downgrade(alembic_config(engine), PREVIOUS)
        assert "bus_credentials" not in inspect(engine).get_table_names()
        with engine.connect() as conn:
            assert conn.execute(text("SELECT id FROM operators")).scalars().all() == ["op1"]
        upgrade_to_head(engine)
    finally:
        engine.dispose()
