"""Certificate format 2 on both back ends: compact rows, one signature per batch, the same numbers as format 1."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import pytest
from alembic import command
from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import DAY, HOUR, LINK_B, T0, seed_balloon, seed_operator, seed_uav
from utm.core import FORMULA_1, FORMULA_2
from utm.monitor.registry_source import SqlRegistry, ns_of
from utm.registry import certificates, links
from utm.registry.batches import certificate_document
from utm.registry.certification import certify_fleet_bulk, verify_certificate
from utm.registry.db import alembic_config, unit_of_work
from utm.registry.models import Certificate, CertificateBatch
from utm.registry.radius_policy import FormulaChoice
from utm.registry.signatures import last_expiry_signed_by, revoked_unexpired, sign_unsigned
from utm.signing.claims import revocation_claims
from utm.signing.jws import KeyringSigner
from utm.signing.verify import read_revocation_list
from utm.signing.verify_batch import verify_document

FLEET = ["a", "b", "c", "balloon", "kite"]
_NUMBERS = (
    "r_v", "r_e", "r_s", "r_s_plus_r_o", "v_o", "condition_iii", "speed_margin", "cooperative",
    "n_max", "age_bound", "risk_per_hour", "run_probability", "formula_name", "formula_version", "tau_dm_meaning",
)  # fmt: skip


def _seed(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b", l=3.0, v_m=14.0, r_m=2.5)
        seed_uav(s, "c", l=7.5, b=1.0)
        seed_balloon(s, "balloon")
        seed_balloon(s, "kite", link=False, r_o=4.0, v_o=2.5)
        links.declare_link(s, vehicle_id="kite", source="test", now=T0, uncertainty_policy="adsb-category@1", **LINK_B)


def _by_pair(s: Session, *, batch: bool) -> dict[tuple[str, str], Certificate]:
    rows = s.scalars(
        select(Certificate).where(Certificate.batch_id.is_not(None) if batch else Certificate.batch_id.is_(None))
    )
    return {(c.ownship_id, c.obstacle_id): c for c in rows}


@pytest.mark.parametrize(
    "formula",
    [FormulaChoice.of(FORMULA_2.name), FormulaChoice.of(FORMULA_1.name), FormulaChoice.of(FORMULA_2.name, n_max=3)],
)
def test_a_batch_stores_compact_rows_with_the_numbers_and_inputs_of_format_1(
    factory: sessionmaker[Session], signer: KeyringSigner, formula: FormulaChoice
) -> None:
    _seed(factory)
    s1 = signer.signer()
    with unit_of_work(factory) as s:
        old = certify_fleet_bulk(s, vehicle_ids=FLEET, issued_by="k", validity=DAY, now=T0, signer=s1, formula=formula)
    with unit_of_work(factory) as s:
        new = certify_fleet_bulk(
            s, vehicle_ids=FLEET, issued_by="k", validity=DAY, now=T0 + HOUR, signer=s1, formula=formula, batch=True
        )
    assert new.issued == old.issued == 3 * 4 and new.superseded == old.issued
    with factory() as s:
        f1, f2 = _by_pair(s, batch=False), _by_pair(s, batch=True)
        assert f1.keys() == f2.keys()
        for pair, c2 in f2.items():
            c1 = f1[pair]
            assert c2.stored_inputs is None and c2.stored_inputs_hash is None and c2.jws is None
            for name in _NUMBERS:  # the same floats, bit for bit
                assert getattr(c2, name) == getattr(c1, name), (pair, name)
            assert c2.inputs == c1.inputs and c2.inputs_hash == c1.inputs_hash
            assert verify_certificate(c2)  # recomputed with the scalar utm.core from its (rebuilt) inputs
            assert c2.signing_kid is None and c2.batch is not None and c2.batch.signing_kid == s1.kid
            assert c2.status == "valid" and c1.status == "superseded"
        assert f2[("a", "kite")].inputs["uncertainty_policy"] == "adsb-category@1"
        (batch,) = s.scalars(select(CertificateBatch))
        assert batch.certificates == 12 and batch.jws is not None and len(batch.ownship_roots) == 3 * 64
        assert last_expiry_signed_by(s, kid=s1.kid) == T0 + HOUR + DAY


@pytest.mark.parametrize("chunk_size", [20_000, 5])  # 5: chunks cut across an ownship's 4 pairs
def test_every_certificate_of_a_batch_verifies_offline_and_a_changed_one_does_not(
    factory: sessionmaker[Session], signer: KeyringSigner, chunk_size: int
) -> None:
    _seed(factory)
    seen: list[int] = []
    with unit_of_work(factory) as s:
        certify_fleet_bulk(
            s,
            vehicle_ids=FLEET,
            issued_by="k",
            validity=DAY,
            now=T0,
            signer=signer.signer(),
            batch=True,
            chunk_size=chunk_size,
            progress=seen.append,
        )
    assert seen == ([12] if chunk_size > 12 else [5, 10, 12])
    jwks = signer.keyring().jwks()
    with factory() as s:
        docs = {c.id: certificate_document(s, c) for c in _by_pair(s, batch=True).values()}
    at = T0 + HOUR
    for cid, doc in docs.items():
        v = verify_document(json.dumps(doc), jwks, at=at)
        assert v.valid, (cid, v.reason)
        assert [c.name for c in v.checks] == ["signature", "inclusion", "formula", "validity", "revocation"]
        assert v.claims is not None and v.claims["jti"] == cid
    doc = next(iter(docs.values()))

    def fails(change: dict[str, Any], check: str) -> str:
        v = verify_document(json.dumps({**doc, **change}), jwks, at=at)
        assert not v.valid and v.checks[-1].name == check, v.checks
        assert v.reason is not None
        return v.reason

    assert "not in the signed batch" in fails({"r_s": doc["r_s"] + 1e-9}, "inclusion")
    assert "not in the signed batch" in fails({"ownship": {**doc["ownship"], "v_m": 99.0}}, "inclusion")
    assert "not in the signed batch" in fails({"leaf_index": (doc["leaf_index"] + 1) % doc["leaves"]}, "inclusion")
    assert "not in the signed batch" in fails({"path": ["0" * 64, *doc["path"][1:]]}, "inclusion")
    assert "expired" in verify_document(json.dumps(doc), jwks, at=T0 + 2 * DAY).reason  # type: ignore[operator]
    forged = doc["batch"].rsplit(".", 1)[0] + ".AAAA"
    fails({"batch": forged}, "signature")


def test_a_batch_certificate_is_revoked_by_its_own_id_and_backfill_leaves_batches_alone(
    factory: sessionmaker[Session], signer: KeyringSigner
) -> None:
    _seed(factory)
    s1 = signer.signer()
    with unit_of_work(factory) as s:
        certify_fleet_bulk(s, vehicle_ids=FLEET, issued_by="k", validity=DAY, now=T0, signer=s1, batch=True)
    with unit_of_work(factory) as s:
        target = _by_pair(s, batch=True)[("a", "balloon")]
        certificates.revoke_certificate(s, certificate_id=target.id, reason="test", revoked_by="k", now=T0 + HOUR)
        assert sign_unsigned(s, signer=s1, now=T0 + HOUR) == 0
    with factory() as s:
        doc = certificate_document(s, certificates.get_certificate(s, certificate_id=target.id))
        listed = revoked_unexpired(s, now=T0 + 2 * HOUR)
    jwks = signer.keyring().jwks()
    token = s1.sign(
        revocation_claims(issuer=s1.issuer, now=T0 + 2 * HOUR, ttl=HOUR, revoked=listed, retired_kids=[]),
        typ="utm-revocations+jwt",
    )
    rl = read_revocation_list(token, jwks)
    v = verify_document(json.dumps(doc), jwks, at=T0 + 2 * HOUR, revocations=rl)
    assert not v.valid and v.checks[-1].name == "revocation" and "revoked at" in (v.reason or "")


def test_migration_0010_down_writes_the_batch_inputs_into_the_rows_and_up_again(
    engine: Engine, factory: sessionmaker[Session], signer: KeyringSigner
) -> None:
    _seed(factory)
    with unit_of_work(factory) as s:
        certify_fleet_bulk(
            s, vehicle_ids=FLEET, issued_by="k", validity=DAY, now=T0, signer=signer.signer(), batch=True
        )
    with factory() as s:
        before = {c.id: (c.inputs, c.inputs_hash, c.tau_dm_meaning) for c in _by_pair(s, batch=True).values()}
    cfg = alembic_config(engine)
    try:
        command.downgrade(cfg, "0009")
        with engine.connect() as conn:
            rows = conn.exec_driver_sql("SELECT id, inputs, inputs_hash, tau_dm_meaning FROM certificates").all()
        got = {cid: (json.loads(i) if isinstance(i, str) else i, h, r) for cid, i, h, r in rows}
        assert got == before
    finally:
        command.upgrade(cfg, "head")
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(CertificateBatch)) == 0
        assert all(c.batch_id is None and c.stored_inputs == before[c.id][0] for c in s.scalars(select(Certificate)))


def test_an_empty_fleet_writes_no_batch(factory: sessionmaker[Session], signer: KeyringSigner) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "solo")
    with unit_of_work(factory) as s:
        done = certify_fleet_bulk(s, vehicle_ids=["solo"], issued_by="k", validity=DAY, now=T0, batch=True)
    assert done.issued == 0
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(CertificateBatch)) == 0


def test_the_monitor_reads_a_batch_as_it_reads_format_1(factory: sessionmaker[Session], signer: KeyringSigner) -> None:
    """Every field the monitor takes from a certificate is the same for a batch row as for a format 1 row."""
    _seed(factory)
    with unit_of_work(factory) as s:
        certify_fleet_bulk(s, vehicle_ids=FLEET, issued_by="k", validity=DAY, now=T0, signer=signer.signer())
    reader = SqlRegistry(factory)
    at = ns_of(T0 + HOUR)
    old = {(c.ownship_id, c.obstacle_id): c for c in reader.load(at).certificates}
    with unit_of_work(factory) as s:
        certify_fleet_bulk(s, vehicle_ids=FLEET, issued_by="k", validity=DAY, now=T0 + HOUR, batch=True)
    new = {(c.ownship_id, c.obstacle_id): c for c in reader.load(ns_of(T0 + 2 * HOUR)).certificates}
    assert reader.incremental_loads == 1 and old.keys() == new.keys() and len(new) == 12
    for pair, c in new.items():
        assert dataclasses.replace(c, certificate_id="", valid_from_ns=0, valid_until_ns=0) == dataclasses.replace(
            old[pair], certificate_id="", valid_from_ns=0, valid_until_ns=0
        ), pair
