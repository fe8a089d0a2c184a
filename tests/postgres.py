"""The test PostgreSQL server and its throw-away schemas, for every test (and bench) that needs one.

The server comes from ``UTM_TEST_POSTGRES_URL`` (``.ci/run`` starts a private server and sets it). Without
it a PostgreSQL test skips with a reason, unless ``UTM_REQUIRE_POSTGRES=1`` (CI), where it fails. Each user
gets a schema of its own, dropped with everything in it afterwards; the database itself is never dropped.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from sqlalchemy import URL, Engine, create_engine, make_url, text

from utm.registry.db import create_engine_for

PG_URL_ENV = "UTM_TEST_POSTGRES_URL"
PG_REQUIRED_ENV = "UTM_REQUIRE_POSTGRES"


def postgres_base_url() -> str:
    """The test server's URL, or skip / fail as the environment says."""
    url = os.environ.get(PG_URL_ENV)
    if url:
        return url
    if os.environ.get(PG_REQUIRED_ENV) == "1":
        pytest.fail(f"{PG_REQUIRED_ENV}=1 but {PG_URL_ENV} is not set: the PostgreSQL tests must run here")
    pytest.skip(f"PostgreSQL variant: set {PG_URL_ENV} (e.g. postgresql+psycopg://postgres@127.0.0.1:5432/utm_test)")


@contextmanager
def throwaway_schema(prefix: str, base_url: str | None = None) -> Iterator[URL]:
    """A new, empty schema ``<prefix>_<random>`` on the server: the URL whose connections use it.

    The schema is dropped (``CASCADE``) on the way out, whatever happened inside. Dispose of the engines made
    from the URL inside the block, so that no open transaction holds a lock the drop would wait for. Without
    ``base_url``, the test server (:func:`postgres_base_url`).
    """
    base = base_url or postgres_base_url()
    schema = f"{prefix}_{uuid.uuid4().hex[:12]}"
    admin = create_engine(base, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        try:
            yield make_url(base).update_query_dict({"options": f"-csearch_path={schema}"})
        finally:
            with admin.connect() as conn:
                conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
    finally:
        admin.dispose()


@contextmanager
def throwaway_engine(prefix: str, base_url: str | None = None) -> Iterator[Engine]:
    """The registry's engine (:func:`utm.registry.db.create_engine_for`) on a :func:`throwaway_schema`, unmigrated;
    disposed of before the schema is dropped."""
    with throwaway_schema(prefix, base_url) as url:
        engine = create_engine_for(url)
        try:
            yield engine
        finally:
            engine.dispose()
