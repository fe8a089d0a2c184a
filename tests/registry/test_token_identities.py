"""The access table's token identities (iss + sub) beside API keys, and migration 0004, on SQLite and PostgreSQL."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic import command
from sqlalchemy import Engine, select, text
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import HOUR, T0, seed_operator
from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry import keys
from utm.registry.db import alembic_config, create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import ApiKey

ISS = "https://auth.example/"


def test_first_token_records_the_identity_and_later_ones_find_it(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s, "op1")
        row = keys.record_token_identity(s, issuer=ISS, subject="alice", role="auditor", operator_id=None, now=T0)
    assert row.id.startswith(keys.TOKEN_ID_PREFIX) and row.key_hash is None
    with unit_of_work(factory) as s:  # the same subject again: same row, role follows its latest token
        again = keys.record_token_identity(s, issuer=ISS, subject="alice", role="operator", operator_id="op1")
    assert again.id == row.id and (again.role, again.operator_id) == ("operator", "op1")
    with unit_of_work(factory) as s:  # another issuer's "alice" is somebody else
        other = keys.record_token_identity(s, issuer="https://other/", subject="alice", role="admin", operator_id=None)
    assert other.id != row.id
    with factory() as s:
        found = keys.find_token_identity(s, issuer=ISS, subject="alice")
        assert found is not None and (found.id, found.role, found.created_at) == (row.id, "operator", T0)
        assert "sub=alice" in found.label and ISS in found.label
        assert keys.find_token_identity(s, issuer=ISS, subject="bob") is None
        assert keys.list_api_keys(s)[1] == 2  # one table: listed with the keys


def test_revoked_subject_stays_revoked(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        keys.record_token_identity(s, issuer=ISS, subject="mallory", role="admin", operator_id=None)
    with unit_of_work(factory) as s:
        revoked = keys.revoke_token_subject(s, issuer=ISS, subject="mallory", now=T0 + HOUR)
    assert revoked.revoked_at == T0 + HOUR
    with unit_of_work(factory) as s:  # a new token of the subject neither un-revokes it nor changes it
        row = keys.record_token_identity(s, issuer=ISS, subject="mallory", role="auditor", operator_id=None)
    assert (row.role, row.revoked_at) == ("admin", T0 + HOUR)
    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        keys.revoke_key(s, key_id=row.id)
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        keys.revoke_token_subject(s, issuer=ISS, subject="never-seen")


def test_token_identities_are_checked_like_keys(factory: sessionmaker[Session]) -> None:
    for role, op, error in [
        ("operator", None, DomainError),
        ("auditor", "op1", DomainError),
        ("root", None, DomainError),
        ("operator", "nobody", NotFoundError),
    ]:
        with pytest.raises(error), unit_of_work(factory) as s:
            keys.record_token_identity(s, issuer=ISS, subject="x", role=role, operator_id=op)
    with factory() as s:
        assert keys.list_api_keys(s)[1] == 0


def test_a_row_is_a_key_or_a_token_identity_never_both(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        _, secret = keys.create_api_key(s, role="admin", now=T0)
    bad = [
        {"key_hash": "0" * 64, "issuer": ISS, "subject": "x"},  # both
        {"key_hash": None, "issuer": None, "subject": None},  # neither
        {"key_hash": None, "issuer": ISS, "subject": None},  # half a token identity
    ]
    for i, cols in enumerate(bad):
        with pytest.raises(ConflictError), unit_of_work(factory) as s:
            s.add(ApiKey(id=f"bad{i}", role="auditor", operator_id=None, label="", created_at=T0, **cols))
    with factory() as s:
        assert keys.authenticate(s, secret=secret) is not None
        assert s.scalars(select(ApiKey.id)).all() != [] and keys.list_api_keys(s)[1] == 1


def test_an_admin_token_identity_is_not_a_bootstrap_admin_key(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        keys.record_token_identity(s, issuer=ISS, subject="root", role="admin", operator_id=None)
    secret = "utm_" + "b" * 40
    with unit_of_work(factory) as s:
        assert keys.ensure_bootstrap_admin_key(s, secret=secret) is not None
    with factory() as s:
        assert keys.authenticate(s, secret=secret) is not None


def test_migration_0004_keeps_keys_and_goes_back(empty_engine: Engine) -> None:
    command.upgrade(alembic_config(empty_engine), "0003")
    with empty_engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO api_keys (id, key_hash, role, operator_id, label, created_at)"
                " VALUES ('key_old', :h, 'auditor', NULL, 'old', '2026-05-01 12:00:00+00:00')"
            ),
            {"h": keys.hash_secret("utm_" + "a" * 40)},
        )
    upgrade_to_head(empty_engine)
    factory = session_factory(empty_engine)
    with factory() as s:
        found = keys.authenticate(s, secret="utm_" + "a" * 40)
        assert found is not None and found.key_id == "key_old"
    with unit_of_work(factory) as s:
        keys.record_token_identity(s, issuer=ISS, subject="alice", role="auditor", operator_id=None)
    with pytest.raises(ConflictError), unit_of_work(factory) as s:  # unique (issuer, subject)
        s.add(ApiKey(id="tok_dup", issuer=ISS, subject="alice", role="auditor", label="", created_at=T0))
    command.downgrade(alembic_config(empty_engine), "0003")  # token identities go, keys stay
    with empty_engine.connect() as conn:
        assert conn.execute(text("SELECT id FROM api_keys")).scalars().all() == ["key_old"]
    upgrade_to_head(empty_engine)
    with factory() as s:
        assert keys.authenticate(s, secret="utm_" + "a" * 40) is not None
        assert keys.find_token_identity(s, issuer=ISS, subject="alice") is None


def test_cli_lists_and_revokes_a_token_subject(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from utm.cli import keys as keys_cli

    url = f"sqlite:///{tmp_path / 'cli.sqlite3'}"
    upgrade_to_head(url)
    engine = create_engine_for(url)
    try:
        with unit_of_work(session_factory(engine)) as s:
            row = keys.record_token_identity(s, issuer=ISS, subject="gw-7", role="auditor", operator_id=None)
    finally:
        engine.dispose()
    runner = CliRunner()
    listed = runner.invoke(keys_cli.app, ["list", "--url", url])
    assert row.id in listed.stdout and "sub=gw-7" in listed.stdout and "active" in listed.stdout
    args = ["revoke-token", "--issuer", ISS, "--subject", "gw-7", "--url", url]
    done = runner.invoke(keys_cli.app, args)
    assert done.exit_code == 0 and row.id in done.stdout
    again = runner.invoke(keys_cli.app, args)
    assert again.exit_code == 2 and "already revoked" in again.stderr
    unknown = runner.invoke(keys_cli.app, ["revoke-token", "--issuer", ISS, "--subject", "nobody", "--url", url])
    assert unknown.exit_code == 2 and "not found" in unknown.stderr
    assert "revoked" in runner.invoke(keys_cli.app, ["list", "--url", url]).stdout
