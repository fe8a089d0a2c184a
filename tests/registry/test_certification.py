"""Certification from registry data: values, refusals, supersede/reissue, in force at t, revoke, bit-for-bit."""

from __future__ import annotations

import datetime as dt

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import BALLOON_B, DAY, HOUR, LINK_B, T0, UAV_B, seed_balloon, seed_operator, seed_uav
from utm.core import FORMULA_NAME, FORMULA_VERSION, RadiusInputs, certify, filtered_rate_bound
from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry import certificates, links, vehicles
from utm.registry.certification import (
    certify_fleet,
    certify_fleet_bulk,
    certify_many,
    certify_pair,
    fleet_from_registry,
    inputs_hash,
    recompute,
    verify_certificate,
)
from utm.registry.db import unit_of_work
from utm.registry.models import Base, Certificate
from utm.registry.radius_policy import DEFAULT_CHOICE, FORMULA_1_CHOICE, FormulaChoice

CASE_B = RadiusInputs(**UAV_B, **BALLOON_B, **LINK_B)


def _issue(
    s: Session,
    own: str,
    obs: str,
    now: dt.datetime = T0,
    validity: dt.timedelta = DAY,
    formula: FormulaChoice = FORMULA_1_CHOICE,
) -> Certificate:
    # formula 1 unless asked: these tests compare with the paper's Theorem 2 (formula 2: test_formula2.py)
    return certify_pair(
        s, ownship_id=own, obstacle_id=obs, issued_by="key_test", validity=validity, now=now, formula=formula
    )


def test_pair_certificate_matches_the_core_and_the_paper(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_balloon(s, "balloon")
        cert_id = _issue(s, "a", "balloon").id
    expected = certify(CASE_B)
    with factory() as s:
        cert = certificates.get_certificate(s, certificate_id=cert_id)
        assert round(cert.r_s, 2) == 14.30  # Table I case B
        assert (cert.r_v, cert.r_e, cert.r_s) == (float(expected.r_v), float(expected.r_e), float(expected.r_s))
        assert cert.r_s_plus_r_o == float(expected.r_s_plus_r_o)
        assert (cert.condition_iii, cert.speed_margin) == (bool(expected.condition_iii), float(expected.speed_margin))
        assert (cert.v_o, cert.cooperative, cert.phase, cert.status) == (5.0, False, "design", "valid")
        assert (cert.formula_name, cert.formula_version) == (FORMULA_NAME, FORMULA_VERSION)
        assert (cert.issued_at, cert.expires_at, cert.issued_by) == (T0, T0 + DAY, "key_test")
        link = links.current_declared_link(s, vehicle_id="balloon")
        assert link is not None
        assert cert.inputs["link_id"] == link.id
        assert (cert.inputs["ownship_version"], cert.inputs["obstacle_version"]) == (1, 1)
        assert cert.inputs_hash == inputs_hash(cert.inputs)
        assert verify_certificate(cert)


def test_uav_obstacle_rate_comes_from_the_filtered_rate_bound(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")  # l = 5
        seed_uav(s, "fast", l=8.0, v_m=6.0)
        cert = _issue(s, "a", "fast")
    v_o = float(filtered_rate_bound(6.0, 8.0, 5.0))
    assert v_o == pytest.approx(6.0 * (2 * 8 / 5 - 1))
    assert (cert.v_o, cert.inputs["v_o"], cert.inputs["obstacle_l"], cert.cooperative) == (v_o, v_o, 8.0, True)
    assert cert.r_s == float(certify(RadiusInputs(**UAV_B, r_o=5.0, v_o=v_o, **LINK_B)).r_s)


@pytest.mark.parametrize(
    ("setup", "own", "obs", "field"),
    [
        (lambda s: (seed_uav(s, "a", b=None), seed_uav(s, "c")), "a", "c", "b"),
        (lambda s: (seed_uav(s, "a"), seed_uav(s, "c", l=None)), "a", "c", "l"),
        (lambda s: (seed_uav(s, "a"), seed_balloon(s, "c", v_o=None)), "a", "c", "v_o"),
        (lambda s: (seed_uav(s, "a"), seed_uav(s, "c", link=False)), "a", "c", "link"),
        (lambda s: (seed_balloon(s, "a"), seed_uav(s, "c")), "a", "c", "ownship_id"),
        (lambda s: seed_uav(s, "a"), "a", "a", "obstacle_id"),
    ],
)
def test_incomplete_data_is_refused_naming_what_is_missing(
    factory: sessionmaker[Session], setup: object, own: str, obs: str, field: str
) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        setup(s)  # type: ignore[operator]
    with pytest.raises(DomainError) as err, unit_of_work(factory) as s:
        _issue(s, own, obs)
    assert err.value.field == field
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(Certificate)) == 0


def test_the_ownships_own_link_is_not_needed(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a", link=False)
        seed_balloon(s, "c")
        assert _issue(s, "a", "c").r_s == float(certify(CASE_B).r_s)
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        _issue(s, "a", "nope")


def test_reissue_supersedes_and_in_force_at_answers_for_any_time(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        first = _issue(s, "a", "b", now=T0)
    with unit_of_work(factory) as s:
        second = _issue(s, "a", "b", now=T0 + HOUR)
    with unit_of_work(factory) as s:
        certificates.revoke_certificate(
            s, certificate_id=second.id, reason="operator grounded", revoked_by="key_auth", now=T0 + 3 * HOUR
        )

    def at(t: dt.datetime, own: str = "a", obs: str = "b") -> str | None:
        with factory() as s:
            c = certificates.in_force_at(s, ownship_id=own, obstacle_id=obs, t=t)
            return None if c is None else c.id

    assert at(T0 - dt.timedelta(microseconds=1)) is None  # before issue
    assert at(T0) == first.id
    assert at(T0 + HOUR - dt.timedelta(microseconds=1)) == first.id
    assert at(T0 + HOUR) == second.id  # superseded at the instant the new one is issued
    assert at(T0 + 2 * HOUR) == second.id
    assert at(T0 + 3 * HOUR) is None  # revoked
    assert at(T0 + 2 * HOUR, own="b", obs="a") is None  # directed: the other direction was never certified
    with factory() as s:
        old = certificates.get_certificate(s, certificate_id=first.id)
        assert (old.status, old.superseded_at, old.superseded_reason) == ("superseded", T0 + HOUR, "reissued")
        rows, total = certificates.list_for_vehicle(s, vehicle_id="b", as_role="obstacle")
        assert total == 2 and [c.id for c in rows] == [second.id, first.id]
        assert certificates.list_for_vehicle(s, vehicle_id="b", as_role="ownship")[1] == 0
        assert certificates.list_for_vehicle(s, vehicle_id="a", status="revoked")[1] == 1


def test_expiry_ends_the_interval(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        cert = _issue(s, "a", "b", validity=HOUR)
    with factory() as s:
        assert certificates.in_force_at(s, ownship_id="a", obstacle_id="b", t=T0 + HOUR / 2) is not None
        assert certificates.in_force_at(s, ownship_id="a", obstacle_id="b", t=T0 + HOUR) is None
        got = certificates.get_certificate(s, certificate_id=cert.id)
        assert certificates.effective_status(got, now=T0 + HOUR / 2) == "valid"
        assert certificates.effective_status(got, now=T0 + HOUR) == "expired"
        with pytest.raises(DomainError, match="timezone"):
            certificates.in_force_at(s, ownship_id="a", obstacle_id="b", t=dt.datetime(2026, 5, 1))


def test_revoke_rules(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b")
        first = _issue(s, "a", "b")
        second = _issue(s, "a", "b", now=T0 + HOUR)
    with pytest.raises(ConflictError, match="superseded"), unit_of_work(factory) as s:
        certificates.revoke_certificate(s, certificate_id=first.id, reason="x", revoked_by="k", now=T0 + HOUR)
    with pytest.raises(DomainError, match="reason"), unit_of_work(factory) as s:
        certificates.revoke_certificate(s, certificate_id=second.id, reason=" ", revoked_by="k")
    with pytest.raises(NotFoundError), unit_of_work(factory) as s:
        certificates.revoke_certificate(s, certificate_id="nope", reason="x", revoked_by="k")
    with unit_of_work(factory) as s:
        c = certificates.revoke(s, certificate_id=second.id, reason="bad data", revoked_by="k", now=T0 + 2 * HOUR)
        assert (c.status, c.revoked_at, c.revoked_reason, c.revoked_by) == ("revoked", T0 + 2 * HOUR, "bad data", "k")
    with pytest.raises(ConflictError, match="revoked"), unit_of_work(factory) as s:
        certificates.revoke_certificate(s, certificate_id=second.id, reason="again", revoked_by="k")


@pytest.mark.parametrize("formula", [FORMULA_1_CHOICE, DEFAULT_CHOICE], ids=["formula1", "formula2"])
def test_stored_radius_equals_recomputation_bit_for_bit(factory: sessionmaker[Session], formula: FormulaChoice) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a", b=0.1 + 0.2, l=3.3)
        seed_uav(s, "b", l=7.1, v_m=2.0 / 3.0)
        ids = [_issue(s, "a", "b", formula=formula).id, _issue(s, "b", "a", formula=formula).id]
    with factory() as s:
        stored = [certificates.get_certificate(s, certificate_id=i) for i in ids]
        again = recompute(s, pairs=[("a", "b"), ("b", "a")], formula=formula)
    for cert, rec in zip(stored, again, strict=True):
        assert (cert.ownship_id, cert.obstacle_id) == (rec.ownship_id, rec.obstacle_id)
        assert (cert.r_v, cert.r_e, cert.r_s, cert.r_s_plus_r_o) == (rec.r_v, rec.r_e, rec.r_s, rec.r_s_plus_r_o)
        assert (cert.v_o, cert.speed_margin, cert.condition_iii) == (rec.v_o, rec.speed_margin, rec.condition_iii)
        assert cert.inputs == rec.inputs and cert.inputs_hash == rec.inputs_hash
        assert verify_certificate(cert)
    stored[0].inputs = {**stored[0].inputs, "b": 0.3}  # 0.1 + 0.2 != 0.3: one ulp changes the hash
    assert not verify_certificate(stored[0])


bounds = st.floats(min_value=0.0, max_value=50.0, allow_subnormal=False)


@pytest.mark.parametrize("formula", [FORMULA_1_CHOICE, DEFAULT_CHOICE], ids=["formula1", "formula2"])
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    r_m=bounds,
    l=st.floats(min_value=0.05, max_value=20.0),
    v_m=bounds,
    b=bounds,
    l_o=st.floats(min_value=0.05, max_value=20.0),
    T_s=st.floats(min_value=1e-4, max_value=2.0),
    tau_dm=bounds,
    theta_m=st.floats(min_value=0.0, max_value=0.99),
)
def test_round_trip_through_the_database_is_exact(
    engine: Engine, factory: sessionmaker[Session], formula: FormulaChoice, **p: float
) -> None:
    link = {**LINK_B, "T_s": p["T_s"], "tau_dm": p["tau_dm"], "theta_m": p["theta_m"]}
    try:
        with unit_of_work(factory) as s:
            seed_operator(s)
            seed_uav(s, "a", r_m=p["r_m"], l=p["l"], v_m=p["v_m"], b=p["b"])
            vehicles.create_vehicle(s, id="o", operator_id="op1", kind="uav", **{**UAV_B, "l": p["l_o"]})
            links.declare_link(s, vehicle_id="o", source="t", now=T0, **link)
            cid = _issue(s, "a", "o", formula=formula).id
        with factory() as s:
            cert = certificates.get_certificate(s, certificate_id=cid)
            (rec,) = recompute(s, pairs=[("a", "o")], formula=formula)
            assert cert.r_s == rec.r_s and cert.r_e == rec.r_e and cert.inputs_hash == rec.inputs_hash
            assert verify_certificate(cert)
    finally:
        with engine.begin() as conn:
            for table in reversed(Base.metadata.sorted_tables):
                conn.execute(table.delete())


def _fleet(s: Session) -> list[str]:
    seed_operator(s)
    seed_uav(s, "u1")
    seed_uav(s, "u2", l=2.5, v_m=4.0, b=0.5)
    seed_uav(s, "u3", l=9.0, v_m=12.0, r_m=0.7)
    seed_balloon(s, "bal", r_o=3.0, v_o=1.5)
    links.declare_link(s, vehicle_id="u3", source="t", now=T0, **{**LINK_B, "theta_m": 0.3, "tau_dm": 0.05})
    return ["u1", "u2", "bal", "u3"]


@pytest.mark.parametrize("formula", [FORMULA_1_CHOICE, DEFAULT_CHOICE], ids=["formula1", "formula2"])
def test_fleet_certification_equals_pairwise(factory: sessionmaker[Session], formula: FormulaChoice) -> None:
    with unit_of_work(factory) as s:
        ids = _fleet(s)
        fleet_certs = certify_fleet(s, vehicle_ids=ids, issued_by="k", validity=DAY, now=T0, formula=formula)
    assert len(fleet_certs) == 3 * 3  # 3 UAV ownships x 3 others; the balloon is never an ownship
    assert [(c.ownship_id, c.obstacle_id) for c in fleet_certs[:3]] == [("u1", "u2"), ("u1", "bal"), ("u1", "u3")]
    with factory() as s:
        fleet, fleet_ids = fleet_from_registry(s, ids)
        assert fleet_ids == ids and len(fleet) == 4
        for c in fleet_certs:
            (rec,) = recompute(s, pairs=[(c.ownship_id, c.obstacle_id)], formula=formula)
            assert (c.r_s, c.r_e, c.r_v, c.inputs_hash) == (rec.r_s, rec.r_e, rec.r_v, rec.inputs_hash)
            assert (c.formula_name, c.n_max, c.age_bound) == (rec.formula_name, rec.n_max, rec.age_bound)
    with unit_of_work(factory) as s:
        pair = _issue(s, "u2", "u3", now=T0 + HOUR, formula=formula)
    assert pair.r_s == next(c.r_s for c in fleet_certs if (c.ownship_id, c.obstacle_id) == ("u2", "u3"))


def test_bulk_fleet_certification_writes_the_same_rows_and_supersedes(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        ids = _fleet(s)
        orm = {
            (c.ownship_id, c.obstacle_id): c
            for c in certify_fleet(s, vehicle_ids=ids, issued_by="k", validity=DAY, now=T0)
        }
    with unit_of_work(factory) as s:
        summary = certify_fleet_bulk(s, vehicle_ids=ids, issued_by="k", validity=DAY, now=T0 + HOUR, chunk_size=4)
    assert (summary.issued, summary.superseded, summary.issued_at) == (9, 9, T0 + HOUR)
    with factory() as s:
        bulk = list(s.scalars(select(Certificate).where(Certificate.status == "valid")))
        assert len(bulk) == 9
        for c in bulk:
            old = orm[(c.ownship_id, c.obstacle_id)]
            assert (c.r_s, c.inputs_hash, c.inputs, c.issued_at) == (old.r_s, old.inputs_hash, old.inputs, T0 + HOUR)
            assert (c.phase, c.cooperative, c.condition_iii, c.expires_at) == (
                old.phase,
                old.cooperative,
                old.condition_iii,
                T0 + HOUR + DAY,
            )
            assert certificates.get_certificate(s, certificate_id=old.id).status == "superseded"
            assert verify_certificate(c)


def test_fleet_with_incomplete_vehicle_changes_nothing(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        ids = _fleet(s)
        before = _issue(s, "u1", "u2").id
        seed_uav(s, "nolink", link=False)
    for fn in (certify_fleet, certify_fleet_bulk):
        with pytest.raises(DomainError) as err, unit_of_work(factory) as s:
            fn(s, vehicle_ids=[*ids, "nolink"], issued_by="k", validity=DAY, now=T0 + HOUR)
        assert err.value.field == "link" and "nolink" in str(err.value)
    with pytest.raises(DomainError, match="more than once"), unit_of_work(factory) as s:
        certify_fleet(s, vehicle_ids=["u1", "u1"], issued_by="k", validity=DAY)
    with pytest.raises(DomainError, match="validity"), unit_of_work(factory) as s:
        certify_fleet(s, vehicle_ids=ids, issued_by="k", validity=dt.timedelta(0))
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(Certificate)) == 1
        assert certificates.get_certificate(s, certificate_id=before).status == "valid"


def test_both_directions_at_once_and_held_objects_see_the_supersede(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "a")
        seed_uav(s, "b", l=2.0)
        first = _issue(s, "a", "b")
        both = certify_many(s, pairs=[("a", "b"), ("b", "a")], issued_by="k", validity=DAY, now=T0 + HOUR)
        # the row this session already held is updated in memory too, not left stale
        assert (first.status, first.superseded_at) == ("superseded", T0 + HOUR)
    assert [(c.ownship_id, c.obstacle_id, c.status) for c in both] == [("a", "b", "valid"), ("b", "a", "valid")]
    assert both[0].r_s != both[1].r_s  # directed: different l on each side
    with factory() as s:
        assert certificates.get_certificate(s, certificate_id=first.id).status == "superseded"
    with pytest.raises(DomainError, match="more than once"), unit_of_work(factory) as s:
        certify_many(s, pairs=[("a", "b"), ("a", "b")], issued_by="k", validity=DAY)
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(Certificate)) == 3


def test_many_pairs_supersede_exactly_those_pairs(factory: sessionmaker[Session]) -> None:
    ids = [f"u{k:02d}" for k in range(12)]
    pairs = [(a, b) for a in ids for b in ids if a != b]  # 132 pairs: more than one statement's worth
    with unit_of_work(factory) as s:
        seed_operator(s)
        for vid in ids:
            seed_uav(s, vid)
        certify_many(s, pairs=pairs, issued_by="k", validity=DAY, now=T0)
    with unit_of_work(factory) as s:
        certify_many(s, pairs=pairs[:-1], issued_by="k", validity=DAY, now=T0 + HOUR)
    with factory() as s:
        by_status = {
            st: n for st, n in s.execute(select(Certificate.status, func.count()).group_by(Certificate.status))
        }
        assert by_status == {"valid": 132, "superseded": 131}
        last = certificates.in_force_at(s, ownship_id=pairs[-1][0], obstacle_id=pairs[-1][1], t=T0 + 2 * HOUR)
        assert last is not None and last.issued_at == T0
