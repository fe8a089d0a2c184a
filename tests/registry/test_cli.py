"""``utm db upgrade`` and ``utm keys create|list|revoke`` on a real SQLite file."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from utm.cli import db as db_cli
from utm.cli import keys as keys_cli
from utm.registry import keys
from utm.registry.db import create_engine_for, session_factory

runner = CliRunner()


def test_first_admin_key_on_a_fresh_install(tmp_path: Path) -> None:
    env = {"UTM_DATA_DIR": str(tmp_path / "var"), "UTM_DATABASE_URL": ""}
    up = runner.invoke(db_cli.app, ["upgrade"], env=env)
    assert up.exit_code == 0, up.output
    assert (tmp_path / "var" / "utm.sqlite3").is_file()
    assert runner.invoke(db_cli.app, ["current"], env=env).exit_code == 0

    made = runner.invoke(keys_cli.app, ["create", "--role", "admin", "--label", "first"], env=env)
    assert made.exit_code == 0, made.output
    secret = made.stdout.strip()
    assert secret.startswith("utm_") and "\n" not in secret  # stdout is the secret alone
    assert "shown only now" in made.stderr

    engine = create_engine_for(f"sqlite:///{tmp_path / 'var' / 'utm.sqlite3'}")
    try:
        with session_factory(engine)() as s:
            principal = keys.authenticate(s, secret=secret)
    finally:
        engine.dispose()
    assert principal is not None and principal.role == "admin"

    listed = runner.invoke(keys_cli.app, ["list"], env=env)
    assert principal.key_id in listed.stdout and secret not in listed.stdout
    assert runner.invoke(keys_cli.app, ["revoke", principal.key_id], env=env).exit_code == 0
    again = runner.invoke(keys_cli.app, ["revoke", principal.key_id], env=env)
    assert again.exit_code == 2 and "already revoked" in again.stderr


def test_bad_role_is_a_clear_error(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'r.sqlite3'}"
    bad = runner.invoke(keys_cli.app, ["create", "--role", "root", "--url", url])
    assert bad.exit_code == 2 and "role" in bad.stderr
    no_op = runner.invoke(keys_cli.app, ["create", "--role", "operator", "--operator", "nobody", "--url", url])
    assert no_op.exit_code == 2 and "nobody" in no_op.stderr
