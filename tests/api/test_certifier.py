"""Group commit of certifications: shared transactions, errors stay with their request, order kept."""

from __future__ import annotations

import asyncio
import datetime as dt
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from tests.api.conftest import Template
from utm.api.certifier import CertificationOrder, GroupCommitCertifier, _rounds, _Waiting
from utm.errors import DomainError, NotFoundError
from utm.registry import certificates
from utm.registry.db import create_engine_for, session_factory


@pytest.fixture
def sessions(tmp_path: Path, world_template: Template) -> Iterator[sessionmaker[Session]]:
    shutil.copy(world_template.path, tmp_path / "utm.sqlite3")
    engine = create_engine_for(f"sqlite:///{tmp_path / 'utm.sqlite3'}")
    try:
        yield session_factory(engine)
    finally:
        engine.dispose()


def order(*pairs: tuple[str, str], by: str = "key_test") -> CertificationOrder:
    return CertificationOrder(pairs=pairs, issued_by=by, validity=dt.timedelta(hours=1), phase="design")


def _run(certifier: GroupCommitCertifier, orders: list[CertificationOrder]) -> list[object]:
    async def go() -> list[object]:
        certifier.write_lock = asyncio.Lock()  # as the app makes it for SQLite, inside the loop
        return list(await asyncio.gather(*(certifier.issue(o) for o in orders), return_exceptions=True))

    return asyncio.run(go())


def test_concurrent_orders_share_one_transaction(sessions: sessionmaker[Session]) -> None:
    certifier = GroupCommitCertifier(sessions, None)
    orders = [order(("a1", "a2")), order(("a2", "a1"), ("a2", "b1")), order(("b1", "balloon"), by="key_other")]
    results = _run(certifier, orders)
    assert certifier.rounds == 1
    assert [[(c.ownship_id, c.obstacle_id) for c in r] for r in results] == [  # type: ignore[attr-defined]
        [("a1", "a2")],
        [("a2", "a1"), ("a2", "b1")],
        [("b1", "balloon")],
    ]
    assert results[2][0].issued_by == "key_other"  # type: ignore[index]
    with sessions() as s:
        for r in results:
            for c in r:  # type: ignore[attr-defined]
                assert certificates.get_certificate(s, certificate_id=c.id).status == "valid"


def test_a_bad_order_fails_alone_and_the_others_are_stored(sessions: sessionmaker[Session]) -> None:
    certifier = GroupCommitCertifier(sessions, None)
    good, ghost, good2 = order(("a1", "a2")), order(("a1", "ghost")), order(("a2", "b1"))
    ok1, error, ok2 = _run(certifier, [good, ghost, good2])
    assert isinstance(error, NotFoundError)
    with sessions() as s:
        for r in (ok1, ok2):
            assert certificates.get_certificate(s, certificate_id=r[0].id).status == "valid"  # type: ignore[index]
    bad_domain = _run(GroupCommitCertifier(sessions, None), [order(("balloon", "a1"))])[0]
    assert isinstance(bad_domain, DomainError)


def test_same_pair_twice_is_issued_in_arrival_order(sessions: sessionmaker[Session]) -> None:
    certifier = GroupCommitCertifier(sessions, None)
    first, second = _run(certifier, [order(("a1", "a2")), order(("a1", "a2"))])
    assert certifier.rounds == 2
    with sessions() as s:
        assert certificates.get_certificate(s, certificate_id=first[0].id).status == "superseded"  # type: ignore[index]
        assert certificates.get_certificate(s, certificate_id=second[0].id).status == "valid"  # type: ignore[index]


def test_rounds_keep_per_pair_order() -> None:
    loop = asyncio.new_event_loop()
    try:
        p, q = ("a", "b"), ("c", "d")
        w = [_Waiting(order(*pairs), loop.create_future()) for pairs in ((p,), (p, q), (q,), (("e", "f"),))]
        rounds = _rounds(w)
    finally:
        loop.close()
    # r3 (q) must come after r2 (p, q) although round 0 has room for it
    assert [[x.order.pairs for x in r] for r in rounds] == [[(p,), (("e", "f"),)], [(p, q)], [(q,)]]
