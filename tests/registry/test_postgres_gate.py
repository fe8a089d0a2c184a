"""The PostgreSQL gate: skip with a reason locally, fail when CI requires the server."""

from __future__ import annotations

import pytest

from tests.registry.conftest import PG_REQUIRED_ENV, PG_URL_ENV, postgres_base_url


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
