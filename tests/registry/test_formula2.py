"""Formula 2 certificates: the default, what they state, bit-for-bit recomputation, refusals, the database's checks."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest
from sqlalchemy import text, update
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import BALLOON_B, DAY, LINK_B, T0, UAV_B, seed_balloon, seed_operator, seed_uav
from utm.core import (
    FORMULA_1,
    FORMULA_2,
    TAU_DM_MEANING,
    RadiusInputs,
    certify,
    certify_held_age,
    n_max_for_risk,
    packets_per_hour,
    run_probability_bound,
)
from utm.errors import ConflictError, DomainError
from utm.registry import certificates, links
from utm.registry.certification import certify_fleet_bulk, certify_pair, recompute, verify_certificate
from utm.registry.db import alembic_config, create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import Certificate
from utm.registry.radius_policy import DEFAULT_RISK_PER_HOUR, FORMULA_1_CHOICE, FormulaChoice

CASE_B = RadiusInputs(**UAV_B, **BALLOON_B, **LINK_B)


def _seed_pair(s: Session) -> None:
    seed_operator(s)
    seed_uav(s, "a")
    seed_balloon(s, "balloon")


def test_the_default_certificate_is_formula_2_at_one_in_a_million_per_hour(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        _seed_pair(s)
        cid = certify_pair(s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY, now=T0).id
    n, p = n_max_for_risk(0.1, 0.01, 1e-6)
    expected = certify_held_age(CASE_B, n)
    with factory() as s:
        cert = certificates.get_certificate(s, certificate_id=cid)
        assert (cert.formula_name, cert.formula_version) == (FORMULA_2.name, FORMULA_2.version)
        assert cert.tau_dm_meaning == TAU_DM_MEANING
        assert (cert.n_max, cert.risk_per_hour, cert.run_probability) == (n, DEFAULT_RISK_PER_HOUR, p)
        assert n == 11 and p <= 1e-6 < run_probability_bound(0.1, packets_per_hour(0.01), n - 1)
        assert cert.age_bound == pytest.approx(1.0 + 12 * 0.01) and cert.age_bound == float(expected.age_bound)
        assert (cert.r_v, cert.r_e, cert.r_s) == (float(expected.r_v), float(expected.r_e), float(expected.r_s))
        assert cert.r_s_plus_r_o == float(expected.r_s_plus_r_o)
        assert cert.r_s > float(certify(CASE_B).r_s)  # the loss runs cost more than their mean
        assert (cert.inputs["n_max"], cert.inputs["risk_per_hour"]) == (n, DEFAULT_RISK_PER_HOUR)
        assert verify_certificate(cert)
        cert.inputs = {**cert.inputs, "n_max": n - 1}  # a snapshot that no longer gives the stored radius
        assert not verify_certificate(cert)


def test_a_given_n_max_states_its_probability_and_no_risk(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        _seed_pair(s)
        choice = FormulaChoice.of(FORMULA_2.name, n_max=3)
        cert = certify_pair(s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY, formula=choice)
        assert (cert.n_max, cert.risk_per_hour, cert.inputs["risk_per_hour"]) == (3, None, None)
        assert cert.run_probability == run_probability_bound(0.1, 360_000, 3)  # about 1: a run of 4 is near certain
        assert cert.r_s == float(certify_held_age(CASE_B, 3).r_s)
        assert verify_certificate(cert)


def test_formula_1_on_request_has_no_loss_run_fields(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        _seed_pair(s)
        cert = certify_pair(
            s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY, formula=FORMULA_1_CHOICE
        )
        assert (cert.formula_name, cert.formula_version, cert.tau_dm_meaning) == (
            FORMULA_1.name,
            FORMULA_1.version,
            TAU_DM_MEANING,
        )
        assert (cert.n_max, cert.age_bound, cert.risk_per_hour, cert.run_probability) == (None, None, None, None)
        assert "n_max" not in cert.inputs and round(cert.r_s, 2) == 14.30
        assert verify_certificate(cert)


def test_each_obstacle_link_gets_its_own_n_max_in_a_bulk_fleet(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        seed_operator(s)
        seed_uav(s, "u1")
        seed_balloon(s, "calm", link=False)
        seed_balloon(s, "lossy", link=False)
        links.declare_link(s, vehicle_id="calm", source="t", now=T0, **{**LINK_B, "theta_m": 0.0})
        links.declare_link(s, vehicle_id="lossy", source="t", now=T0, **{**LINK_B, "theta_m": 0.5, "T_s": 0.2})
        done = certify_fleet_bulk(s, vehicle_ids=["u1", "calm", "lossy"], issued_by="k", validity=DAY, now=T0)
        assert done.issued == 2
    with factory() as s:
        rows, _ = certificates.list_for_vehicle(
            s, vehicle_id="u1", as_role="ownship", status="valid", offset=0, limit=10
        )
        by_obstacle = {c.obstacle_id: c for c in rows}
        assert by_obstacle["calm"].n_max == 0 and by_obstacle["calm"].run_probability == 0.0
        assert by_obstacle["lossy"].n_max == n_max_for_risk(0.5, 0.2, 1e-6)[0]
        assert by_obstacle["lossy"].age_bound == pytest.approx(1.0 + (by_obstacle["lossy"].n_max + 1) * 0.2)
        for c in rows:
            assert verify_certificate(c)
            (rec,) = recompute(s, pairs=[("u1", c.obstacle_id)])
            assert (rec.r_s, rec.inputs_hash, rec.n_max) == (c.r_s, c.inputs_hash, c.n_max)


@pytest.mark.parametrize(
    ("name", "kwargs", "field"),
    [
        ("no-such-formula", {}, "formula"),
        (FORMULA_1.name, {"n_max": 3}, "n_max"),
        (FORMULA_1.name, {"risk_per_hour": 1e-6}, "risk_per_hour"),
        (FORMULA_2.name, {"n_max": 3, "risk_per_hour": 1e-6}, "n_max"),
        (FORMULA_2.name, {"n_max": -1}, "n_max"),
        (FORMULA_2.name, {"risk_per_hour": 0.0}, "risk_per_hour"),
        (FORMULA_2.name, {"risk_per_hour": 1.0}, "risk_per_hour"),
        (FORMULA_2.name, {"risk_per_hour": float("nan")}, "risk_per_hour"),
    ],
)
def test_choices_that_mean_nothing_are_refused(name: str, kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(DomainError) as exc:
        FormulaChoice.of(name, **kwargs)  # type: ignore[arg-type]
    assert exc.value.field == field


def test_the_database_refuses_a_formula_2_row_without_its_age_bound(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        _seed_pair(s)
        cid = certify_pair(s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY).id
    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        s.execute(update(Certificate).where(Certificate.id == cid).values(age_bound=None))
    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        s.execute(update(Certificate).where(Certificate.id == cid).values(risk_per_hour=1.0))
    with factory() as s:
        assert certificates.get_certificate(s, certificate_id=cid).age_bound is not None


def test_formula_2_survives_a_reissue_with_a_different_choice(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        _seed_pair(s)
        first = certify_pair(s, ownship_id="a", obstacle_id="balloon", issued_by="k", validity=DAY, now=T0)
        second = certify_pair(
            s,
            ownship_id="a",
            obstacle_id="balloon",
            issued_by="k",
            validity=DAY,
            now=T0 + dt.timedelta(minutes=1),
            formula=FormulaChoice.of(risk_per_hour=1e-9),
        )
        assert first.status == "superseded" and second.status == "valid"
        assert second.n_max is not None and first.n_max is not None and second.n_max > first.n_max
        assert second.r_s > first.r_s


def test_migration_0002_keeps_older_rows_and_says_their_tau_dm_meaning_was_not_stated(tmp_path: Path) -> None:
    from alembic import command

    engine = create_engine_for(f"sqlite:///{tmp_path / 'old.sqlite3'}")
    try:
        command.upgrade(alembic_config(engine), "0001")
        row = {
            "id": "c-old",
            "ownship_id": "a",
            "obstacle_id": "balloon",
            "phase": "design",
            "inputs": "{}",
            "inputs_hash": "0" * 64,
            "issued_at": "2026-05-01 12:00:00.000000",
            "expires_at": "2026-05-02 12:00:00.000000",
        }
        with engine.begin() as conn:
            conn.execute(text("INSERT INTO operators VALUES ('op1', 'Op', '2026-05-01 12:00:00.000000')"))
            for vid in ("a", "balloon"):
                conn.execute(
                    text(
                        "INSERT INTO vehicles (id, operator_id, kind, created_at, updated_at, version)"
                        " VALUES (:id, 'op1', 'obstacle', :t, :t, 1)"
                    ),
                    {"id": vid, "t": row["issued_at"]},
                )
            conn.execute(
                text(
                    "INSERT INTO certificates (id, ownship_id, obstacle_id, phase, inputs, inputs_hash, r_v, r_e, r_s,"
                    " r_s_plus_r_o, v_o, condition_iii, speed_margin, cooperative, formula_name, formula_version,"
                    " issued_at, expires_at, issued_by, status) VALUES (:id, :ownship_id, :obstacle_id, :phase,"
                    " :inputs, :inputs_hash, 3, 9, 14.3, 24.3, 5, 1, 1, 0, 'quan-fu-cai-2022/theorem-2', '1.0.0',"
                    " :issued_at, :expires_at, 'k', 'valid')"
                ),
                row,
            )
        upgrade_to_head(engine)
        with session_factory(engine)() as s:
            old = certificates.get_certificate(s, certificate_id="c-old")
            assert (old.r_s, old.formula_name, old.tau_dm_meaning, old.n_max, old.age_bound) == (
                14.3,
                FORMULA_1.name,
                None,
                None,
                None,
            )
        command.downgrade(alembic_config(engine), "0001")  # and back: the revision is reversible
        upgrade_to_head(engine)
    finally:
        engine.dispose()
