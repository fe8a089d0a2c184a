"""API keys: created once, stored hashed, authenticated, revoked; bootstrap admin."""

from __future__ import annotations

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import HOUR, T0, seed_operator
from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry import keys
from utm.registry.db import unit_of_work
from utm.registry.models import ApiKey


def test_secret_is_shown_once_and_only_its_hash_is_stored(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        row, secret = keys.create_api_key(s, role="admin", label="first", now=T0)
    assert secret.startswith("utm_") and len(secret) >= 40
    with factory() as s:
        stored = s.scalars(select(ApiKey)).one()
        assert stored.key_hash == keys.hash_secret(secret) and secret not in stored.key_hash
        assert (stored.id, stored.role, stored.label, stored.created_at) == (row.id, "admin", "first", T0)
        assert keys.authenticate(s, secret=secret) == keys.Principal(key_id=row.id, role="admin", operator_id=None)
        assert keys.authenticate(s, secret=secret + "x") is None
        assert keys.authenticate(s, secret="not-a-key") is None


def test_operator_keys_are_scoped(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s, "op1")
        _, secret = keys.create_api_key(s, role="operator", operator_id="op1")
    with factory() as s:
        p = keys.authenticate(s, secret=secret)
        assert p is not None and (p.role, p.operator_id) == ("operator", "op1")
    for role, op, error in [
        ("operator", None, DomainError),
        ("auditor", "op1", DomainError),
        ("root", None, DomainError),
        ("operator", "nobody", NotFoundError),
    ]:
        with pytest.raises(error), unit_of_work(factory) as s:
            keys.create_api_key(s, role=role, operator_id=op)
    with factory() as s:
        assert keys.list_api_keys(s)[1] == 1


def test_revoked_keys_stop_working(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        row, secret = keys.create_api_key(s, role="authority", now=T0)
    with unit_of_work(factory) as s:
        keys.revoke_key(s, key_id=row.id, now=T0 + HOUR)
    with factory() as s:
        assert keys.authenticate(s, secret=secret, now=T0 + HOUR / 2) is not None
        assert keys.authenticate(s, secret=secret, now=T0 + HOUR) is None
        assert keys.authenticate(s, secret=secret) is None
    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        keys.revoke_key(s, key_id=row.id)
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        keys.revoke_key(s, key_id="key_nope")


def test_bootstrap_admin_key_only_on_a_fresh_install(factory: sessionmaker[Session]) -> None:
    chosen = "utm_" + "x" * 40
    with pytest.raises(DomainError, match="bootstrap"), unit_of_work(factory) as s:
        keys.ensure_bootstrap_admin_key(s, secret="changeme")
    with unit_of_work(factory) as s:
        assert keys.ensure_bootstrap_admin_key(s, secret=chosen) is not None
    with unit_of_work(factory) as s:
        assert keys.ensure_bootstrap_admin_key(s, secret=chosen) is None  # restart with the variable still set
        p = keys.authenticate(s, secret=chosen)
        assert p is not None and p.role == "admin"
        assert keys.list_api_keys(s)[1] == 1
