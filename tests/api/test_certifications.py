"""Certifications through the API: one pair, both directions, a fleet, in force at t, revocation."""

from __future__ import annotations

import datetime as dt

import pytest

from tests.api.conftest import LINK_B, UAV_A, World
from utm.core import FORMULA2_NAME, TAU_DM_MEANING, RadiusInputs, certify, certify_held_age, n_max_for_risk
from utm.registry import links
from utm.registry.certification import verify_certificate
from utm.registry.db import unit_of_work
from utm.registry.models import Certificate


def test_pair_certificate_matches_table_i_case_b(world: World) -> None:
    """a1 <- b1 is Table I case B with a UAV obstacle of the same model (v_o = v_m = 10)."""
    api = world.api
    cert = api.client.get(f"/v1/certifications/{world.ids['cert_a1_b1']}", headers=api.auth("operator")).json()
    inputs = RadiusInputs(**UAV_A, r_o=5.0, v_o=10.0, **LINK_B)
    expected = certify_held_age(inputs, n_max_for_risk(inputs.theta_m, inputs.T_s, 1e-6)[0])  # type: ignore[arg-type]
    assert cert["r_s"] == float(expected.r_s)  # issued by the default, formula 2
    assert cert["formula"]["name"] == FORMULA2_NAME and cert["formula"]["tau_dm_meaning"] == TAU_DM_MEANING
    assert cert["held_age"]["age_bound"] == float(expected.age_bound) == pytest.approx(1.12)
    assert cert["r_s"] > float(certify(inputs).r_s)
    assert cert["inputs"]["v_o"] == 10.0
    assert cert["cooperative"] is True
    assert cert["issued_by"].startswith("key_")
    with api.session() as s:
        assert verify_certificate(s.get(Certificate, cert["id"]))


def test_both_directions_and_reissue_supersedes(world: World) -> None:
    api = world.api
    c, h = api.client, api.auth("authority")
    r = c.post("/v1/certifications", json={"ownship_id": "a1", "obstacle_id": "a2", "both_directions": True}, headers=h)
    assert r.status_code == 201, r.text
    certs = r.json()["certificates"]
    assert [(x["ownship_id"], x["obstacle_id"]) for x in certs] == [("a1", "a2"), ("a2", "a1")]
    assert all(x["status"] == "valid" for x in certs)
    again = c.post("/v1/certifications", json={"ownship_id": "a1", "obstacle_id": "a2"}, headers=h).json()
    old = c.get(f"/v1/certifications/{certs[0]['id']}", headers=h).json()
    assert old["status"] == "superseded"
    assert old["superseded_at"] is not None
    listed = c.get("/v1/certifications?vehicle_id=a1&as_role=ownship&status=valid", headers=h).json()
    assert {x["id"] for x in listed["items"]} == {again["certificates"][0]["id"], world.ids["cert_a1_b1"]}


def test_non_cooperative_obstacle_cannot_be_an_ownship(world: World) -> None:
    api = world.api
    r = api.client.post(
        "/v1/certifications",
        json={"ownship_id": "b1", "obstacle_id": "balloon", "both_directions": True},
        headers=api.auth("authority"),
    )
    assert r.status_code == 422
    assert r.json()["field"] == "ownship_id"


def test_in_force_at_t_answers_the_audit_question(world: World) -> None:
    api = world.api
    c, h = api.client, api.auth("auditor")
    first = c.get(f"/v1/certifications/{world.ids['cert_b']}", headers=h).json()
    issued = dt.datetime.fromisoformat(first["issued_at"])
    # b1 changes: the certificate is superseded; the new one is in force from its issue time
    assert c.patch("/v1/vehicles/b1", json={"b": 4.0}, headers=api.auth("operator_b")).status_code == 200
    second = c.post(
        "/v1/certifications", json={"ownship_id": "b1", "obstacle_id": "balloon"}, headers=api.auth("authority")
    ).json()["certificates"][0]
    assert second["r_s"] == pytest.approx(first["r_s"] + 1.0)  # b enters r_e once

    def in_force(at: dt.datetime | None) -> str | None:
        q = "" if at is None else "&at=" + at.isoformat().replace("+00:00", "Z")
        r = c.get(f"/v1/certifications/in-force?ownship=b1&obstacle=balloon{q}", headers=h)
        assert r.status_code == 200, r.text
        cert = r.json()["certificate"]
        return None if cert is None else str(cert["id"])

    assert in_force(issued - dt.timedelta(seconds=1)) is None
    assert in_force(issued + dt.timedelta(microseconds=1)) == first["id"]
    assert in_force(None) == second["id"]
    r = c.get("/v1/certifications/in-force?ownship=b1&obstacle=balloon&at=2026-01-01T00:00:00", headers=h)
    assert r.status_code == 422
    assert r.json()["field"] == "at"


def test_revoke(world: World) -> None:
    api = world.api
    c = api.client
    url = f"/v1/certifications/{world.ids['cert_b']}"
    r = c.post(url + "/revoke", json={"reason": "link no longer trusted"}, headers=api.auth("authority"))
    assert r.status_code == 200, r.text
    assert (r.json()["status"], r.json()["revoked_reason"]) == ("revoked", "link no longer trusted")
    assert c.get(url, headers=api.auth("operator_b")).json()["status"] == "revoked"
    now = c.get("/v1/certifications/in-force?ownship=b1&obstacle=balloon", headers=api.auth("auditor")).json()
    assert now["certificate"] is None
    assert c.post(url + "/revoke", json={"reason": ""}, headers=api.auth("authority")).json()["field"] == "reason"


def test_fleet_certification_returns_a_summary(world: World) -> None:
    api = world.api
    ids = ["a1", "a2", "b1", "balloon"]
    r = api.client.post("/v1/certifications/fleet", json={"vehicle_ids": ids}, headers=api.auth("authority"))
    assert r.status_code == 201, r.text
    out = r.json()
    # 3 UAVs, each against the 3 others; the balloon is never an ownship
    assert (out["vehicles"], out["issued"]) == (4, 9)
    assert out["superseded"] == 2  # the two certificates the world started with
    assert "certificates" not in out
    listed = api.client.get(
        "/v1/certifications?vehicle_id=a1&as_role=ownship&status=valid&limit=2", headers=api.auth("auditor")
    ).json()
    assert (listed["total"], len(listed["items"])) == (3, 2)
    r = api.client.post("/v1/certifications/fleet", json={"vehicle_ids": ["a1", "a1"]}, headers=api.auth("authority"))
    assert r.status_code == 422


def test_measured_links_written_by_the_monitor_are_visible(world: World) -> None:
    api = world.api
    services = api.client.app.state.services  # type: ignore[attr-defined]
    with unit_of_work(services.sessions) as s:
        links.record_measured_link(
            s, vehicle_id="b1", source="monitor", observed_at=dt.datetime.now(dt.UTC), loss_rate=0.05, samples=900
        )
    current = api.client.get("/v1/vehicles/b1/links/current", headers=api.auth("operator_b")).json()
    assert current["measured"]["loss_rate"] == 0.05
    assert current["measured"]["origin"] == "measured"
    assert current["declared"]["theta_m"] == LINK_B["theta_m"]
