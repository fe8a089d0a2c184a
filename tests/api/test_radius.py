"""``POST /v1/radius`` and ``/v1/radius/inverse`` against the paper's published numbers."""

from __future__ import annotations

from typing import Any

import pytest

from tests.api.conftest import Api
from utm.core import (
    FORMULA2_NAME,
    FORMULA_NAME,
    FORMULA_VERSION,
    TAU_DM_MEANING,
    RadiusInputs,
    certify,
    certify_held_age,
    filtered_rate_bound,
    n_max_for_risk,
)


def table_i_body(b: float, b_o: float, v_b: float, v_bo: float, tau: float, theta: float) -> dict[str, Any]:
    # Section IV.A.1: r_m = 5, l = 5, v_m = 10, r_o = 10, ||v_o|| = 5, T_s = 0.01.  Formula 1 by name:
    # these tests check the paper's numbers (formula 2, the default: tests/api/test_formula2.py).
    return {
        "formula": FORMULA_NAME,
        "ownship": {"r_m": 5, "l": 5, "v_m": 10, "b": b, "v_b": v_b},
        "obstacle": {"r_o": 10, "v_o": 5, "b_o": b_o, "v_bo": v_bo},
        "link": {"T_s": 0.01, "tau_dm": tau, "theta_m": theta},
    }


@pytest.mark.parametrize(
    ("case", "body", "paper", "condition_iii"),
    [
        ("A", table_i_body(0, 0, 0, 0, 0, 0.0), 5.30, True),
        ("B", table_i_body(3, 1, 3, 1, 1, 0.10), 14.30, True),
        ("C", table_i_body(5, 2, 6, 5, 2, 0.20), 22.31, False),
    ],
)
def test_table_i_radii_through_the_api(
    api: Api, case: str, body: dict[str, Any], paper: float, condition_iii: bool
) -> None:
    resp = api.client.post("/v1/radius", json=body, headers=api.auth("auditor"))
    assert resp.status_code == 200, resp.text
    out = resp.json()
    assert round(out["r_s"], 2) == paper, case
    assert out["r_s_plus_r_o"] == pytest.approx(out["r_s"] + 10)
    assert out["condition_iii"]["holds"] is condition_iii
    assert (out["formula"]["name"], out["formula"]["version"]) == (FORMULA_NAME, FORMULA_VERSION)
    assert out["formula"]["tau_dm_meaning"] == TAU_DM_MEANING and out["held_age"] is None
    assert out["v_o_source"] == "given"


def test_response_equals_core_bit_for_bit(api: Api) -> None:
    body = table_i_body(3, 1, 3, 1, 1, 0.10)
    out1 = api.client.post("/v1/radius", json=body, headers=api.auth("operator")).json()
    body.pop("formula")
    out = api.client.post("/v1/radius", json=body, headers=api.auth("operator")).json()
    core = certify(RadiusInputs(**body["ownship"], **body["obstacle"], **body["link"]))
    assert (out1["r_v"], out1["r_e"], out1["r_s"]) == (float(core.r_v), float(core.r_e), float(core.r_s))
    assert out1["condition_iii"]["speed_margin"] == float(core.speed_margin) == 1.0
    # the same body without a formula is formula 2 at the default risk, bit for bit the core's
    inputs = RadiusInputs(**body["ownship"], **body["obstacle"], **body["link"])
    held = certify_held_age(inputs, n_max_for_risk(0.1, 0.01, 1e-6)[0])
    assert (out["r_v"], out["r_e"], out["r_s"]) == (float(held.r_v), float(held.r_e), float(held.r_s))
    assert out["formula"]["name"] == FORMULA2_NAME and out["held_age"]["age_bound"] == float(held.age_bound)


def test_obstacle_given_as_uav_uses_filtered_rate_bound(api: Api) -> None:
    body = table_i_body(3, 1, 3, 1, 1, 0.10)
    body["obstacle"] = {"r_o": 5, "v_m_o": 8, "l_o": 10, "b_o": 1, "v_bo": 1}  # k = 10/5 = 2 -> v_o = 3 v_m_o
    out = api.client.post("/v1/radius", json=body, headers=api.auth("auditor")).json()
    assert out["v_o_source"] == "filtered_rate_bound"
    assert out["v_o"] == float(filtered_rate_bound(8, 10, 5)) == 24.0
    assert out["r_v"] == pytest.approx((10 + 24) / 5)


@pytest.mark.parametrize(
    "obstacle",
    [
        {"r_o": 5, "v_o": 5, "v_m_o": 8, "l_o": 10, "b_o": 1, "v_bo": 1},  # both ways
        {"r_o": 5, "v_m_o": 8, "b_o": 1, "v_bo": 1},  # l_o missing
        {"r_o": 5, "b_o": 1, "v_bo": 1},  # nothing
    ],
)
def test_obstacle_v_o_given_exactly_one_way(api: Api, obstacle: dict[str, Any]) -> None:
    body = table_i_body(3, 1, 3, 1, 1, 0.10) | {"obstacle": obstacle}
    resp = api.client.post("/v1/radius", json=body, headers=api.auth("auditor"))
    assert resp.status_code == 422
    assert resp.json()["field"] == "obstacle"


def test_inverse_answers_every_parameter_and_round_trips(api: Api) -> None:
    body = table_i_body(3, 1, 3, 1, 1, 0.10) | {"budget": 20.0}
    resp = api.client.post("/v1/radius/inverse", json=body, headers=api.auth("auditor"))
    assert resp.status_code == 200, resp.text
    answers = {a["parameter"]: a for a in resp.json()["answers"]}
    assert set(answers) == {"tau_dm", "theta_m", "b", "b_o", "T_s"}
    for name, answer in answers.items():
        assert answer["status"] == "bounded", name
        # Flying with exactly the tolerable bound gives the budget back.
        again = table_i_body(3, 1, 3, 1, 1, 0.10)  # formula 1, as the inverse body
        section = "ownship" if name == "b" else "obstacle" if name == "b_o" else "link"
        again[section][name] = answer["max_value"]
        r_s = api.client.post("/v1/radius", json=again, headers=api.auth("auditor")).json()["r_s"]
        assert r_s == pytest.approx(20.0, rel=1e-9), name


def test_inverse_reports_infeasible_and_unbounded(api: Api) -> None:
    small = table_i_body(3, 1, 3, 1, 1, 0.10) | {"budget": 1.0, "parameters": ["tau_dm"]}
    out = api.client.post("/v1/radius/inverse", json=small, headers=api.auth("auditor")).json()
    assert out["answers"] == [
        {"parameter": "tau_dm", "status": "infeasible", "max_value": None, "r_s_at_zero": pytest.approx(9.30, abs=0.01)}
    ]
    still = table_i_body(3, 1, 3, 1, 1, 0.0) | {"budget": 50.0, "parameters": ["T_s"]}
    still["obstacle"]["v_o"] = 0.0
    out = api.client.post("/v1/radius/inverse", json=still, headers=api.auth("auditor")).json()
    assert out["answers"][0]["status"] == "unbounded"
    assert out["answers"][0]["max_value"] is None
