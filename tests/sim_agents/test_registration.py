"""Registering a scenario: through the registry library on SQLite, and through the real REST API."""

import dataclasses as dc

import pytest
from fastapi.testclient import TestClient

from sim_agents.registration import (
    RegistrationError,
    register_in_database,
    register_through_api,
    registry_records,
)
from sim_agents.scenario import load_scenario
from utm.api import create_app
from utm.registry import keys, links, vehicles
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.settings import Settings


def test_records_are_what_the_vehicles_declare():
    recs = {r.vehicle_id: r for r in registry_records(load_scenario("paper_one_obstacle", case="B"))}
    assert recs["uav"].kind == "uav"
    assert recs["uav"].params == {"r_m": 5.0, "l": 5.0, "v_m": 10.0, "b": 3.0, "v_b": 3.0}
    assert recs["obstacle"].params == {"r_o": 10.0, "v_o": 5.0}
    assert recs["obstacle"].link == {"T_s": 0.01, "tau_dm": 1.0, "theta_m": 0.1, "b_o": 1.0, "v_bo": 1.0}
    three = {r.vehicle_id: r for r in registry_records(load_scenario("paper_three_obstacles", case="B"))}
    assert [three[f"obstacle-{i}"].params["v_o"] for i in (1, 2, 3)] == [3.0, 4.0, 5.0]


def test_library_registration_is_idempotent_and_follows_changes(tmp_path):
    url = f"sqlite:///{tmp_path / 'reg.sqlite3'}"
    spec = load_scenario("paper_one_obstacle", case="B")
    first = register_in_database(registry_records(spec), url, certify=True)
    assert sorted(first.created) == ["obstacle", "uav"] and first.certificates == 1
    again = register_in_database(registry_records(spec), url)
    assert sorted(again.unchanged) == ["obstacle", "uav"] and not again.links_declared
    faster = dc.replace(spec, vehicles=tuple(dc.replace(v, v_m=12.0) if v.kind == "uav" else v for v in spec.vehicles))
    changed = register_in_database(registry_records(faster), url)
    assert changed.updated == ["uav"] and changed.unchanged == ["obstacle"]
    case_c = register_in_database(registry_records(load_scenario("paper_one_obstacle", case="C")), url)
    assert sorted(case_c.links_declared) == ["obstacle", "uav"]
    engine = create_engine_for(url)
    try:
        with unit_of_work(session_factory(engine)) as s:
            assert vehicles.get_vehicle(s, vehicle_id="uav").v_m == 10.0
            link = links.current_declared_link(s, vehicle_id="obstacle")
            assert (link.tau_dm, link.theta_m, link.b_o, link.v_bo) == (2.0, 0.2, 2.0, 5.0)
    finally:
        engine.dispose()


@pytest.fixture
def api(tmp_path):
    settings = Settings(data_dir=tmp_path, database_url=None)
    engine = create_engine_for(settings.resolved_database_url())
    try:
        upgrade_to_head(engine)
        with unit_of_work(session_factory(engine)) as s:
            _, admin = keys.create_api_key(s, role="admin", operator_id=None, label="sim test")
    finally:
        engine.dispose()
    with TestClient(create_app(settings), raise_server_exceptions=True) as client:
        client.headers["Authorization"] = f"Bearer {admin}"
        yield client


def test_api_registration_registers_declares_and_certifies(api):
    spec = load_scenario("paper_cooperative")
    report = register_through_api(registry_records(spec), api, certify=True)
    assert len(report.created) == 4 and len(report.links_declared) == 4
    assert report.certificates == 4 * 3
    assert api.get("/v1/vehicles/coop-3").json()["v_m"] == 5.0
    again = register_through_api(registry_records(spec), api)
    assert len(again.unchanged) == 4 and not again.links_declared and not again.created


def test_api_refusal_is_reported_with_the_problem(api):
    records = registry_records(load_scenario("paper_one_obstacle", case="B"))
    register_through_api(records, api)
    wrong_kind = [dc.replace(records[0], kind="obstacle", params={"r_o": 5.0, "v_o": 1.0})]
    with pytest.raises(RegistrationError, match="registered as 'uav'"):
        register_through_api(wrong_kind, api)
    api.headers["Authorization"] = "Bearer utm_not_a_key_not_a_key_not_a_key_x"
    with pytest.raises(RegistrationError, match="HTTP 401"):
        register_through_api(records, api)
