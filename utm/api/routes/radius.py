"""``POST /v1/radius`` and ``POST /v1/radius/inverse``: the stateless calculator.

Any valid key may call them (every role can read the formula); they touch no
stored data.  The handlers are ``async``: the work is tens of microseconds of
numpy, cheaper than a hop to the thread pool.
"""

from __future__ import annotations

import math

import numpy as np
from fastapi import APIRouter, Request

from utm.api.deps import PrincipalDep
from utm.api.models import (
    ConditionIII,
    Formula,
    InverseAnswer,
    InverseRequest,
    InverseResponse,
    RadiusRequest,
    RadiusResponse,
)
from utm.api.problems import problem_responses
from utm.api.state import Services
from utm.core import RadiusInputs, filtered_rate_bound, max_tolerable
from utm.errors import DomainError

__all__ = ["router", "to_inputs"]

router = APIRouter(prefix="/v1/radius", tags=["radius"], responses=problem_responses(401, 422))


def to_inputs(body: RadiusRequest) -> tuple[RadiusInputs, bool]:
    """The core's inputs for ``body``; the flag says whether ``v_o`` came from the filtered-rate bound."""
    own, obs, link = body.ownship, body.obstacle, body.link
    if obs.v_o is not None:
        v_o, derived = obs.v_o, False
    else:
        assert obs.v_m_o is not None and obs.l_o is not None  # the model's validator guarantees it
        v_o, derived = float(filtered_rate_bound(obs.v_m_o, obs.l_o, own.l)), True
    inputs = RadiusInputs(
        r_m=own.r_m,
        l=own.l,
        v_m=own.v_m,
        b=own.b,
        v_b=own.v_b,
        r_o=obs.r_o,
        v_o=v_o,
        b_o=obs.b_o,
        v_bo=obs.v_bo,
        T_s=link.T_s,
        tau_dm=link.tau_dm,
        theta_m=link.theta_m,
    )
    return inputs, derived


def _finite(field: str, *values: float) -> None:
    # Finite inputs can still overflow (1e308 m/s); refuse rather than answer infinity.
    if not all(math.isfinite(v) for v in values):
        raise DomainError(field, "inputs so large that the radius is not a finite number")


@router.post("", summary="Safety radius of one directed pair (Theorem 2)")
async def compute_radius(body: RadiusRequest, principal: PrincipalDep, request: Request) -> RadiusResponse:
    """``r_v``, ``r_e``, ``r_s`` and condition (iii) for the pair in ``body``.

    Concurrent requests share one vectorised core call (:mod:`utm.api.calculator`).
    """
    inputs, derived = to_inputs(body)
    services: Services = request.app.state.services  # not ServicesDep: one dependency less on the hot path
    result = await services.calculator.certify(inputs)
    _finite("ownship", result.r_v, result.r_e, result.r_s, result.r_s_plus_r_o, result.speed_margin)
    return RadiusResponse(
        r_v=result.r_v,
        r_e=result.r_e,
        r_s=result.r_s,
        r_s_plus_r_o=result.r_s_plus_r_o,
        v_o=float(inputs.v_o),  # type: ignore[arg-type]
        v_o_source="filtered_rate_bound" if derived else "given",
        condition_iii=ConditionIII(holds=result.condition_iii, speed_margin=result.speed_margin),
        formula=Formula(),
    )


@router.post("/inverse", summary="Largest tolerable tau_dm, theta_m, b, b_o, T_s for a radius budget")
async def inverse_design(body: InverseRequest, principal: PrincipalDep) -> InverseResponse:
    """Answer "how much delay (loss, noise, interval) can my link have if I want ``r_s <= budget``?"."""
    inputs, _ = to_inputs(body)
    answers = []
    for parameter in body.parameters:
        with np.errstate(over="ignore", invalid="ignore"):
            answer = max_tolerable(inputs, parameter, body.budget)
        _finite(parameter, answer.r_s_at_zero, *(() if answer.max_value is None else (answer.max_value,)))
        answers.append(
            InverseAnswer(
                parameter=answer.parameter,
                status=answer.status,
                max_value=answer.max_value,
                r_s_at_zero=answer.r_s_at_zero,
            )
        )
    return InverseResponse(budget=body.budget, answers=answers, formula=Formula())
