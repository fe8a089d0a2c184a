"""Certificates are stored with their JWS on both back ends: single pairs, fleets (ORM and bulk), reissue, revoke."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.orm import Session, sessionmaker

from tests.postgres import throwaway_engine
from tests.registry.data import DAY, HOUR, T0, seed_balloon, seed_operator, seed_uav
from tests.signing.helpers import claims_of
from utm.registry import certificates
from utm.registry.certification import certify_fleet, certify_fleet_bulk, certify_pair
from utm.registry.db import alembic_config, create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import Certificate
from utm.registry.signatures import last_expiry_signed_by, revoked_unexpired, sign_unsigned
from utm.signing import verify_certificate
from utm.signing.jws import KeyringSigner


def _seed(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        for vid in ("a", "b", "c"):
            seed_uav(s, vid)
        seed_balloon(s, "balloon")


def test_every_way_of_issuing_stores_a_jws_that_verifies_and_reads_back_byte_identical(
    factory: sessionmaker[Session], signer: KeyringSigner
) -> None:
    _seed(factory)
    s1 = signer.signer()
    with unit_of_work(factory) as s:
        single = certify_pair(s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY, now=T0, signer=s1)
        single_id, single_jws = single.id, single.jws
        orm = certify_fleet(s, vehicle_ids=["a", "b", "balloon"], issued_by="k", validity=DAY, now=T0, signer=s1)
        orm_ids = {c.id: c.jws for c in orm}
    with unit_of_work(factory) as s:
        done = certify_fleet_bulk(
            s, vehicle_ids=["a", "b", "c", "balloon"], issued_by="k", validity=DAY, now=T0 + HOUR, signer=s1
        )
    assert done.issued == 9
    jwks = signer.keyring().jwks()
    with factory() as s:
        rows = s.query(Certificate).all()
        assert len(rows) == 1 + 4 + 9
        assert certificates.get_certificate(s, certificate_id=single_id).jws == single_jws
        for cid, jws in orm_ids.items():
            assert certificates.get_certificate(s, certificate_id=cid).jws == jws
        for row in rows:
            assert row.jws is not None and row.signing_kid == s1.kid
            claims = claims_of(row.jws)
            assert claims["jti"] == row.id and claims["inputs_hash"] == row.inputs_hash
            assert (claims["r_s"], claims["ownship_id"], claims["obstacle_id"]) == (
                row.r_s,
                row.ownship_id,
                row.obstacle_id,
            )
            assert verify_certificate(row.jws, jwks, at=T0 + HOUR).valid, row.id
        assert last_expiry_signed_by(s, kid=s1.kid) == T0 + HOUR + DAY
        assert last_expiry_signed_by(s, kid="other") is None


def test_unsigned_issue_still_works_and_revocations_list_only_the_unexpired(
    factory: sessionmaker[Session], signer: KeyringSigner
) -> None:
    _seed(factory)
    with unit_of_work(factory) as s:
        unsigned = certify_pair(s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY, now=T0)
        short = certify_pair(
            s, ownship_id="b", obstacle_id="balloon", issued_by="k", validity=HOUR, now=T0, signer=signer.signer()
        )
        assert unsigned.jws is None and unsigned.signing_kid is None
        certificates.revoke_certificate(s, certificate_id=unsigned.id, reason="r", revoked_by="k", now=T0 + HOUR / 2)
        certificates.revoke_certificate(s, certificate_id=short.id, reason="r", revoked_by="k", now=T0 + HOUR / 4)
        ids = (unsigned.id, short.id)
    with factory() as s:
        assert revoked_unexpired(s, now=T0 + HOUR / 2) == [
            (ids[1], T0 + HOUR / 4, T0 + HOUR),
            (ids[0], T0 + HOUR / 2, T0 + DAY),
        ]
        assert [r[0] for r in revoked_unexpired(s, now=T0 + 2 * HOUR)] == [ids[0]]


def test_migration_0005_adds_the_jws_columns_and_goes_back_on_sqlite(tmp_path: Path) -> None:
    from alembic import command

    engine = create_engine_for(f"sqlite:///{tmp_path / 'm.sqlite3'}")
    try:
        _migrate_round_trip(engine, command)
    finally:
        engine.dispose()


@pytest.mark.postgres
def test_migration_0005_on_postgresql() -> None:
    from alembic import command

    with throwaway_engine("utm_test") as engine:
        _migrate_round_trip(engine, command)


def _migrate_round_trip(engine: Engine, command: Any) -> None:
    from sqlalchemy import inspect

    command.upgrade(alembic_config(engine), "0004")
    assert "jws" not in {c["name"] for c in inspect(engine).get_columns("certificates")}
    upgrade_to_head(engine)
    assert {"jws", "signing_kid"} <= {c["name"] for c in inspect(engine).get_columns("certificates")}
    assert "ix_certificates_revoked" in {i["name"] for i in inspect(engine).get_indexes("certificates")}
    factory = session_factory(engine)
    _seed(factory)
    with unit_of_work(factory) as s:
        certify_pair(s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY, now=T0)
    command.downgrade(alembic_config(engine), "0004")
    assert "jws" not in {c["name"] for c in inspect(engine).get_columns("certificates")}
    assert "ix_certificates_revoked" not in {i["name"] for i in inspect(engine).get_indexes("certificates")}
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM certificates")).scalar() == 1  # the rows stay
    upgrade_to_head(engine)
    with factory() as s:
        (row,) = s.query(Certificate).all()
        assert row.jws is None


def test_backfill_signs_the_valid_unsigned_certificates_only(
    factory: sessionmaker[Session], signer: KeyringSigner
) -> None:
    _seed(factory)
    with unit_of_work(factory) as s:
        kw = {"issued_by": "k", "validity": DAY, "now": T0}
        keep = certify_pair(s, ownship_id="a", obstacle_id="balloon", **kw)  # type: ignore[arg-type]
        gone = certify_pair(s, ownship_id="b", obstacle_id="balloon", **kw)  # type: ignore[arg-type]
        certificates.revoke_certificate(s, certificate_id=gone.id, reason="r", revoked_by="k", now=T0 + HOUR)
        short = certify_pair(
            s, ownship_id="c", obstacle_id="balloon", issued_by="k", validity=HOUR, now=T0
        )  # expired by T0 + 2 h
        ids = (keep.id, gone.id, short.id)
    with unit_of_work(factory) as s:
        assert sign_unsigned(s, signer=signer.signer(), now=T0 + 2 * HOUR, batch=1) == 1
    with factory() as s:
        kept, revoked, expired = (certificates.get_certificate(s, certificate_id=i) for i in ids)
        assert revoked.jws is None and expired.jws is None
        assert kept.jws is not None and kept.signing_kid == signer.signer().kid
        v = verify_certificate(kept.jws, signer.keyring().jwks(), at=T0 + 2 * HOUR)
        assert v.valid, v.checks
        assert claims_of(kept.jws)["iat"] == int(T0.timestamp())
