"""Vehicles and link statistics through the API: CRUD, pagination, history, supersession."""

from __future__ import annotations

from tests.api.conftest import LINK_B, UAV_A, Api, World


def test_vehicle_crud_round_trip(api: Api) -> None:
    c, h = api.client, api.auth("operator")
    r = c.post("/v1/vehicles", json={"id": "uav-1", "kind": "uav", **UAV_A}, headers=h)
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["operator_id"] == "op-a"  # an operator key registers for its own operator
    assert created["version"] == 1
    assert {k: created[k] for k in UAV_A} == UAV_A
    assert c.get("/v1/vehicles/uav-1", headers=h).json() == created

    r = c.patch("/v1/vehicles/uav-1", json={"v_m": 12.0, "expected_version": 1}, headers=h)
    assert r.status_code == 200, r.text
    assert (r.json()["v_m"], r.json()["version"]) == (12.0, 2)
    r = c.patch("/v1/vehicles/uav-1", json={"b": None}, headers=h)  # null clears
    assert r.json()["b"] is None
    assert r.json()["r_m"] == 5.0  # fields not given are untouched

    assert c.delete("/v1/vehicles/uav-1", headers=h).status_code == 204
    assert c.get("/v1/vehicles/uav-1", headers=h).status_code == 404
    # ids are never reused
    assert c.post("/v1/vehicles", json={"id": "uav-1", "kind": "uav"}, headers=h).status_code == 409


def test_admin_must_name_the_operator(api: Api) -> None:
    r = api.client.post("/v1/vehicles", json={"id": "x1", "kind": "uav"}, headers=api.auth("admin"))
    assert r.status_code == 422
    assert r.json()["field"] == "operator_id"
    r = api.client.post(
        "/v1/vehicles", json={"id": "x1", "kind": "uav", "operator_id": "op-b"}, headers=api.auth("admin")
    )
    assert r.status_code == 201
    assert r.json()["operator_id"] == "op-b"


def test_list_is_paginated_with_total_and_filtered_by_operator(world: World) -> None:
    api = world.api
    c = api.client
    page = c.get("/v1/vehicles?limit=3", headers=api.auth("auditor")).json()
    assert (page["total"], page["offset"], page["limit"]) == (4, 0, 3)
    assert [v["id"] for v in page["items"]] == ["a1", "a2", "b1"]
    rest = c.get("/v1/vehicles?offset=3&limit=3", headers=api.auth("auditor")).json()
    assert [v["id"] for v in rest["items"]] == ["balloon"]
    only_b = c.get("/v1/vehicles?operator_id=op-b", headers=api.auth("auditor")).json()
    assert [v["id"] for v in only_b["items"]] == ["b1", "balloon"]
    obstacles = c.get("/v1/vehicles?kind=obstacle", headers=api.auth("auditor")).json()
    assert [v["id"] for v in obstacles["items"]] == ["balloon"]
    # an operator key sees its own fleet only, without asking
    mine = c.get("/v1/vehicles", headers=api.auth("operator")).json()
    assert (mine["total"], [v["id"] for v in mine["items"]]) == (2, ["a1", "a2"])
    assert c.get("/v1/vehicles?limit=0", headers=api.auth("auditor")).json()["field"] == "limit"
    assert c.get("/v1/vehicles?limit=1001", headers=api.auth("auditor")).status_code == 422


def test_link_history_current_and_supersession(world: World) -> None:
    api = world.api
    c, h = api.client, api.auth("operator_b")
    current = c.get("/v1/vehicles/b1/links/current", headers=h).json()
    assert current["declared"]["origin"] == "declared"
    assert current["measured"] is None
    assert {k: current["declared"][k] for k in LINK_B} == LINK_B

    # a1 <- b1 used b1's link; declaring it anew supersedes that certificate
    cert = c.get(f"/v1/certifications/{world.ids['cert_a1_b1']}", headers=h).json()
    assert cert["status"] == "valid"
    worse = LINK_B | {"theta_m": 0.2, "source": "field test 3"}
    r = c.post("/v1/vehicles/b1/links", json=worse, headers=h)
    assert r.status_code == 201, r.text
    assert r.json()["source"] == "field test 3"
    cert = c.get(f"/v1/certifications/{world.ids['cert_a1_b1']}", headers=h).json()
    assert cert["status"] == "superseded"

    history = c.get("/v1/vehicles/b1/links", headers=h).json()
    assert history["total"] == 2
    assert [row["theta_m"] for row in history["items"]] == [0.2, 0.1]  # newest first
    assert c.get("/v1/vehicles/b1/links/current", headers=h).json()["declared"]["theta_m"] == 0.2
    assert c.get("/v1/vehicles/b1/links?origin=measured", headers=h).json()["total"] == 0


def test_declared_link_is_validated(world: World) -> None:
    api = world.api
    r = api.client.post("/v1/vehicles/a1/links", json=LINK_B | {"theta_m": 1.0}, headers=api.auth("operator"))
    assert r.status_code == 422
    assert r.json()["field"] == "theta_m"
    r = api.client.post(
        "/v1/vehicles/a1/links", json=LINK_B | {"observed_at": "2026-01-01T00:00:00"}, headers=api.auth("operator")
    )
    assert r.status_code == 422
    assert r.json()["field"] == "observed_at"  # a time without a zone is ambiguous


def test_transfer_gives_a_vehicle_to_another_operator(world: World) -> None:
    """Admin only; the version goes up, the certificates stay in force, the new operator owns it from then on."""
    api = world.api
    c = api.client
    url = "/v1/vehicles/b1/transfer"
    before = c.get("/v1/vehicles/b1", headers=api.auth("admin")).json()
    assert before["operator_id"] == "op-b"
    # not the operators themselves (giving away or taking), not the authority
    for who in ("operator", "operator_b", "authority", "auditor"):
        assert c.post(url, json={"operator_id": "op-a"}, headers=api.auth(who)).status_code == 403
    # bad requests change nothing
    r = c.post(url, json={"operator_id": "op-nobody"}, headers=api.auth("admin"))
    assert r.status_code == 404, r.text
    r = c.post(url, json={"operator_id": "op-a", "expected_version": before["version"] + 1}, headers=api.auth("admin"))
    assert r.status_code == 409, r.text
    assert c.post(url, json={"operator_id": "bad/id"}, headers=api.auth("admin")).status_code == 422
    assert (
        c.post("/v1/vehicles/nope/transfer", json={"operator_id": "op-a"}, headers=api.auth("admin")).status_code == 404
    )
    assert c.get("/v1/vehicles/b1", headers=api.auth("admin")).json() == before

    r = c.post(url, json={"operator_id": "op-a", "expected_version": before["version"]}, headers=api.auth("admin"))
    assert r.status_code == 200, r.text
    assert (r.json()["operator_id"], r.json()["version"]) == ("op-a", before["version"] + 1)
    # to its own operator again: nothing written
    again = c.post(url, json={"operator_id": "op-a"}, headers=api.auth("admin")).json()
    assert again["version"] == before["version"] + 1
    # no certified number depends on the operator: its certificate stays in force
    cert = c.get(f"/v1/certifications/{world.ids['cert_a1_b1']}", headers=api.auth("admin")).json()
    assert cert["status"] == "valid"
    # the new operator manages it, the old one no longer sees it
    assert c.get("/v1/vehicles/b1", headers=api.auth("operator")).status_code == 200
    assert c.get("/v1/vehicles/b1", headers=api.auth("operator_b")).status_code == 403
    assert c.patch("/v1/vehicles/b1", json={"v_m": 11.0}, headers=api.auth("operator")).status_code == 200


def test_provisional_crewed_aircraft_and_link_provenance_are_visible(api: Api) -> None:
    import datetime as dt

    from utm.bridge.linkstats import LinkMeter, record_measured
    from utm.registry.links import declare_link_from_accuracy
    from utm.registry.provisional import register_crewed

    t0 = dt.datetime(2026, 5, 1, 12, 0, tzinfo=dt.UTC)
    with api.session() as s:
        register_crewed(s, vehicle_id="icao-4b1a2c", operator_id="op-a", emitter_category=8, observed_speed_mps=20.0)
        declare_link_from_accuracy(
            s, vehicle_id="icao-4b1a2c", accuracy_h="HA30m", speed_accuracy="SA10mps", T_s=0.5, tau_dm=1.0,
            theta_m=0.2, source="utm bridge adsb", now=t0,
        )  # fmt: skip
        meter = LinkMeter()
        for k in range(3):
            meter.observe_state("icao-4b1a2c", int(t0.timestamp() * 1e9) + k * 500_000_000)
        record_measured(s, meter.reports(), source="utm bridge adsb")
        s.commit()
    h = api.auth("auditor")
    v = api.client.get("/v1/vehicles/icao-4b1a2c", headers=h).json()
    assert (v["kind"], v["provisional"], v["r_o"], v["v_o"]) == ("obstacle", True, 10.0, 90.0)
    assert "A7" in v["provisional_basis"]
    items = api.client.get("/v1/vehicles/icao-4b1a2c/links", headers=h).json()["items"]
    measured = next(r for r in items if r["origin"] == "measured")
    declared = next(r for r in items if r["origin"] == "declared")
    assert (measured["measured_by"], measured["delay_basis"], measured["loss_basis"]) == (
        "bridge",
        "receive_time",
        None,
    )
    assert (declared["b_o"], declared["v_bo"], declared["uncertainty_policy"]) == (
        30.0,
        10.0,
        "utm/containment-95@1.0.0",
    )
