"""The PostgreSQL gate: skip with a reason locally, fail when CI requires the server; and the throw-away schema."""

from __future__ import annotations

import pytest
from sqlalchemy import create_engine, text

from tests.postgres import PG_REQUIRED_ENV, PG_URL_ENV, postgres_base_url, throwaway_engine


def test_without_a_url_the_postgres_variant_skips_with_a_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(PG_URL_ENV, raising=False)
    monkeypatch.delenv(PG_REQUIRED_ENV, raising=False)
    with pytest.raises(pytest.skip.Exception, match=PG_URL_ENV):
        postgres_base_url()


def test_when_required_a_missing_url_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(PG_URL_ENV, raising=False)
    monkeypatch.setenv(PG_REQUIRED_ENV, "1")
    with pytest.raises(pytest.fail.Exception, match="must run"):
        postgres_base_url()


def test_a_given_url_is_used(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(PG_URL_ENV, "postgresql+psycopg://u@127.0.0.1:1/db")
    assert postgres_base_url() == "postgresql+psycopg://u@127.0.0.1:1/db"


def _schemas() -> set[str]:
    admin = create_engine(postgres_base_url())
    try:
        with admin.connect() as conn:
            return set(conn.scalars(text("SELECT schema_name FROM information_schema.schemata")))
    finally:
        admin.dispose()


@pytest.mark.postgres
def test_a_throwaway_schema_is_used_and_dropped_even_when_the_block_fails() -> None:
    with pytest.raises(RuntimeError, match="inside"), throwaway_engine("gate") as engine:
        with engine.begin() as conn:
            conn.execute(text("CREATE TABLE t (x int)"))
            (schema,) = conn.scalars(text("SELECT table_schema FROM information_schema.tables WHERE table_name = 't'"))
        assert schema.startswith("gate_") and schema in _schemas()
        raise RuntimeError("inside")
    assert schema not in _schemas()
