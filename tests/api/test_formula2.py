"""Formula 2 through the API: the default, what answers state, choices, refusals, inverse design, certificates."""

from __future__ import annotations

from typing import Any

import pytest

from tests.api.conftest import LINK_B, UAV_A, Api, World
from utm.core import (
    FORMULA2_NAME,
    FORMULA2_VERSION,
    FORMULA_1,
    FORMULA_2,
    TAU_DM_MEANING,
    RadiusInputs,
    certify_held_age,
    n_max_for_risk,
    packets_per_hour,
    run_probability_bound,
)
from utm.registry.certification import verify_certificate
from utm.registry.models import Certificate

CASE_B = {
    "ownship": {"r_m": 5, "l": 5, "v_m": 10, "b": 3, "v_b": 3},
    "obstacle": {"r_o": 10, "v_o": 5, "b_o": 1, "v_bo": 1},
    "link": {"T_s": 0.01, "tau_dm": 1, "theta_m": 0.1},
}
INPUTS_B = RadiusInputs(**CASE_B["ownship"], **CASE_B["obstacle"], **CASE_B["link"])  # type: ignore[arg-type]


def _radius(api: Api, body: dict[str, Any]) -> Any:
    return api.client.post("/v1/radius", json=body, headers=api.auth("auditor"))


def test_the_default_is_formula_2_at_one_in_a_million_per_flight_hour(api: Api) -> None:
    resp = _radius(api, CASE_B)
    assert resp.status_code == 200, resp.text
    out = resp.json()
    held = certify_held_age(INPUTS_B, 11)
    assert out["formula"] == {
        "name": FORMULA2_NAME,
        "version": FORMULA2_VERSION,
        "loss_model": FORMULA_2.loss_model,
        "guarantee": FORMULA_2.guarantee,
        "tau_dm_meaning": TAU_DM_MEANING,
    }
    assert out["held_age"] == {
        "n_max": 11,
        "age_bound": float(held.age_bound),
        "risk_per_hour": 1e-6,
        "run_probability": n_max_for_risk(0.1, 0.01, 1e-6)[1],
    }
    assert (out["r_e"], out["r_s"], out["r_s_plus_r_o"]) == (float(held.r_e), float(held.r_s), float(held.r_s_plus_r_o))


def test_n_max_or_another_risk_on_request(api: Api) -> None:
    given = _radius(api, CASE_B | {"n_max": 3}).json()
    assert given["held_age"]["n_max"] == 3 and given["held_age"]["risk_per_hour"] is None
    assert given["held_age"]["run_probability"] == run_probability_bound(0.1, packets_per_hour(0.01), 3)
    assert given["r_s"] == float(certify_held_age(INPUTS_B, 3).r_s)
    stricter = _radius(api, CASE_B | {"risk_per_hour": 1e-9}).json()
    n, p = n_max_for_risk(0.1, 0.01, 1e-9)
    assert (stricter["held_age"]["n_max"], stricter["held_age"]["run_probability"]) == (n, p) and n > 11
    assert stricter["r_s"] == float(certify_held_age(INPUTS_B, n).r_s)


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ({"formula": FORMULA_1.name, "n_max": 3}, "n_max"),
        ({"formula": FORMULA_1.name, "risk_per_hour": 1e-6}, "risk_per_hour"),
        ({"n_max": 3, "risk_per_hour": 1e-6}, "n_max"),
        ({"risk_per_hour": 0.0}, "risk_per_hour"),
        ({"risk_per_hour": 1.0}, "risk_per_hour"),
        ({"n_max": -1}, "n_max"),
        ({"n_max": 2.5}, "n_max"),
        ({"formula": "quan-fu-cai-2022/theorem-3"}, "formula"),
    ],
)
def test_meaningless_choices_are_422_naming_the_field(api: Api, extra: dict[str, Any], field: str) -> None:
    resp = _radius(api, CASE_B | extra)
    assert resp.status_code == 422, resp.text
    assert resp.json()["field"] == field


def test_inverse_by_formula_2_round_trips_and_answers_n_max(api: Api) -> None:
    body = CASE_B | {"budget": 20.0}
    resp = api.client.post("/v1/radius/inverse", json=body, headers=api.auth("auditor"))
    assert resp.status_code == 200, resp.text
    doc = resp.json()
    assert doc["formula"]["name"] == FORMULA2_NAME and doc["held_age"]["n_max"] == 11
    answers = {a["parameter"]: a for a in doc["answers"]}
    assert set(answers) == {"tau_dm", "b", "b_o", "T_s", "n_max", "theta_m"}
    assert all(a["status"] == "bounded" for a in answers.values())
    for name in ("tau_dm", "b", "b_o", "T_s"):  # flying with the tolerable bound at n_max = 11 gives the budget back
        again = {k: dict(v) for k, v in CASE_B.items()} | {"n_max": 11}
        section = "ownship" if name == "b" else "obstacle" if name == "b_o" else "link"
        again[section][name] = answers[name]["max_value"]
        assert _radius(api, again).json()["r_s"] == pytest.approx(20.0, rel=1e-9), name
    n = int(answers["n_max"]["max_value"])
    assert (
        _radius(api, CASE_B | {"n_max": n}).json()["r_s"]
        <= 20.0
        < _radius(api, CASE_B | {"n_max": n + 1}).json()["r_s"]
    )
    theta = answers["theta_m"]["max_value"]
    assert run_probability_bound(theta, packets_per_hour(0.01), n) <= 1e-6  # the largest loss the budget tolerates


def test_inverse_refuses_a_parameter_the_formula_does_not_have(api: Api) -> None:
    body = CASE_B | {"budget": 20.0, "formula": FORMULA_1.name, "parameters": ["n_max"]}
    resp = api.client.post("/v1/radius/inverse", json=body, headers=api.auth("auditor"))
    assert resp.status_code == 422 and resp.json()["field"] == "parameters"
    given = CASE_B | {"budget": 20.0, "n_max": 5}  # no risk: theta_m cannot be answered, so it is not by default
    doc = api.client.post("/v1/radius/inverse", json=given, headers=api.auth("auditor")).json()
    assert "theta_m" not in {a["parameter"] for a in doc["answers"]} and doc["held_age"]["n_max"] == 5


def test_formulas_are_listed_with_the_default(api: Api) -> None:
    doc = api.client.get("/v1/formulas", headers=api.auth("operator")).json()
    assert doc["default"] == FORMULA2_NAME and doc["default_risk_per_hour"] == 1e-6
    assert [f["name"] for f in doc["formulas"]] == [FORMULA_1.name, FORMULA_2.name]
    assert all(f["tau_dm_meaning"] == TAU_DM_MEANING for f in doc["formulas"])


def test_certificates_say_their_formula_and_formula_1_is_there_by_name(world: World) -> None:
    api = world.api
    c, h = api.client, api.auth("authority")
    r = c.post(
        "/v1/certifications",
        json={"ownship_id": "a1", "obstacle_id": "a2", "both_directions": True, "formula": FORMULA_1.name},
        headers=h,
    )
    assert r.status_code == 201, r.text
    for cert in r.json()["certificates"]:
        assert cert["formula"]["name"] == FORMULA_1.name and cert["formula"]["loss_model"] == FORMULA_1.loss_model
        assert cert["formula"]["tau_dm_meaning"] == TAU_DM_MEANING and cert["held_age"] is None
    r = c.post("/v1/certifications/fleet", json={"vehicle_ids": ["a1", "a2"], "risk_per_hour": 1e-9}, headers=h)
    assert r.status_code == 201, r.text
    assert r.json()["formula"]["name"] == FORMULA2_NAME
    listed = c.get("/v1/certifications?vehicle_id=a1&as_role=ownship&status=valid", headers=h).json()["items"]
    inputs = RadiusInputs(**UAV_A, r_o=UAV_A["r_m"], v_o=UAV_A["v_m"], **LINK_B)
    n, p = n_max_for_risk(LINK_B["theta_m"], LINK_B["T_s"], 1e-9)
    (mine,) = [x for x in listed if x["obstacle_id"] == "a2"]
    assert mine["held_age"] == {
        "n_max": n,
        "age_bound": float(certify_held_age(inputs, n).age_bound),
        "risk_per_hour": 1e-9,
        "run_probability": p,
    }
    assert mine["r_s"] == float(certify_held_age(inputs, n).r_s)
    with api.session() as s:
        assert verify_certificate(s.get(Certificate, mine["id"]))
    bad = c.post(
        "/v1/certifications",
        json={"ownship_id": "a1", "obstacle_id": "a2", "n_max": 2, "risk_per_hour": 0.1},
        headers=h,
    )
    assert bad.status_code == 422 and bad.json()["field"] == "n_max"
