"""``POST /v1/radius``, ``POST /v1/radius/inverse`` and ``GET /v1/formulas``: the stateless calculator.

Any valid key may call them (every role can read the formula); they touch no
stored data.  Formula 2 (``utm/held-age-bound``) unless the body names
formula 1.  ``/v1/radius`` runs on the event loop: the work is tens of
microseconds of numpy, cheaper than a hop to the thread pool (formula 2's
``n_max`` search is remembered per link and risk,
:mod:`utm.registry.radius_policy`).  An inverse design answers up to six
parameters by bisection and formula 2's ``theta_m`` answer searches loss
runs (tens of milliseconds): it runs in the thread pool, so that it does not
hold up other callers.

A domain error of the core names a symbol (``T_s``); the routes name the
request's field (``link.T_s``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from utm.api.calculator import PairResult
from utm.api.deps import PrincipalDep
from utm.api.models import (
    ConditionIII,
    Formula,
    FormulaList,
    HeldAge,
    InverseAnswer,
    InverseRequest,
    InverseResponse,
    RadiusRequest,
    RadiusResponse,
)
from utm.api.problems import problem_responses
from utm.api.state import Services
from utm.core import (
    FORMULA_2,
    FORMULAS,
    HELD_AGE_INVERSE_PARAMETERS,
    INVERSE_PARAMETERS,
    FormulaInfo,
    InverseResult,
    RadiusInputs,
    filtered_rate_bound,
    max_tolerable,
    max_tolerable_held_age,
)
from utm.errors import DomainError
from utm.registry.radius_policy import DEFAULT_CHOICE, DEFAULT_RISK_PER_HOUR, FormulaChoice, policy_radii

__all__ = ["formulas_router", "radius_of", "router", "to_inputs"]

router = APIRouter(prefix="/v1/radius", tags=["radius"], responses=problem_responses(401, 422))

_T = TypeVar("_T")

# Where each symbol of the core is in a request body.
_FIELD_OF_SYMBOL = {
    **{name: f"ownship.{name}" for name in ("r_m", "l", "v_m", "b", "v_b")},
    **{name: f"obstacle.{name}" for name in ("r_o", "v_o", "v_m_o", "l_o", "b_o", "v_bo")},
    **{name: f"link.{name}" for name in ("T_s", "tau_dm", "theta_m")},
}


def _renamed(exc: DomainError) -> DomainError:
    """``exc`` with a core symbol (``T_s``) turned into the request's dotted field (``link.T_s``)."""
    field = _FIELD_OF_SYMBOL.get(exc.field)
    return exc if field is None else DomainError(field, exc.message)


def _named(compute: Callable[[], _T]) -> _T:
    """``compute()``, its domain errors naming the request's fields."""
    try:
        return compute()
    except DomainError as exc:
        raise _renamed(exc) from exc


formulas_router = APIRouter(prefix="/v1/formulas", tags=["radius"], responses=problem_responses(401, 422))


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


def _held_age(result: PairResult, choice: FormulaChoice) -> HeldAge | None:
    if result.n_max is None or result.age_bound is None or result.run_probability is None:
        return None
    _finite("link", result.age_bound)
    return HeldAge(
        n_max=result.n_max,
        age_bound=result.age_bound,
        risk_per_hour=choice.risk_per_hour,
        run_probability=result.run_probability,
    )


@router.post("", summary="Safety radius of one directed pair (formula 2 unless formula 1 is named)")
async def compute_radius(body: RadiusRequest, principal: PrincipalDep, request: Request) -> RadiusResponse:
    """``r_v``, ``r_e``, ``r_s``, condition (iii) and, for formula 2, ``n_max`` and the age bound.

    Concurrent requests share one vectorised core call per formula choice (:mod:`utm.api.calculator`).
    """
    services: Services = request.app.state.services  # not ServicesDep: one dependency less on the hot path
    return await radius_of(body, services)


async def radius_of(body: RadiusRequest, services: Services) -> RadiusResponse:
    """The answer of ``POST /v1/radius`` to a validated ``body``; :class:`DomainError` names the request's field.

    The route and its fast path (:mod:`utm.api.fastpath`) both answer through this function.
    """
    inputs, derived = to_inputs(body)
    choice = _choice(body)
    try:
        result = await services.calculator.certify(inputs, choice)
    except DomainError as exc:
        raise _renamed(exc) from exc
    _finite("ownship", result.r_v, result.r_e, result.r_s, result.r_s_plus_r_o, result.speed_margin)
    return RadiusResponse(
        r_v=result.r_v,
        r_e=result.r_e,
        r_s=result.r_s,
        r_s_plus_r_o=result.r_s_plus_r_o,
        v_o=float(inputs.v_o),  # type: ignore[arg-type]
        v_o_source="filtered_rate_bound" if derived else "given",
        condition_iii=ConditionIII(holds=result.condition_iii, speed_margin=result.speed_margin),
        formula=_formula(choice.info),
        held_age=_held_age(result, choice),
    )


@functools.cache
def _formula(info: FormulaInfo) -> Formula:
    # one model per formula, built once: answers only read it (each response serialises it)
    return Formula.of(info)


def _choice(body: RadiusRequest) -> FormulaChoice:
    # the common request (no formula fields) skips FormulaChoice.of's checks: it is the default
    if body.formula == FORMULA_2.name and body.n_max is None and body.risk_per_hour is None:
        return DEFAULT_CHOICE
    return body.formula_choice()


@router.post("/inverse", summary="Largest tolerable tau_dm, theta_m, b, b_o, T_s (and n_max) for a radius budget")
async def inverse_design(body: InverseRequest, principal: PrincipalDep) -> InverseResponse:
    """Answer "how much delay (loss, noise, interval, loss run) can my link have if I want ``r_s <= budget``?".

    Formula 2 holds ``n_max`` (given, or derived from the risk at the given
    ``theta_m`` and ``T_s``) fixed for the other answers; its ``theta_m``
    answer is the largest loss probability whose per-hour run bound at the
    largest ``n_max`` that fits the budget meets the risk.
    """
    return await run_in_threadpool(_named, lambda: _inverse(body))


def _inverse(body: InverseRequest) -> InverseResponse:
    inputs, _ = to_inputs(body)
    choice = _choice(body)
    held = choice.held_age
    allowed = HELD_AGE_INVERSE_PARAMETERS if held else INVERSE_PARAMETERS
    if body.parameters is not None:
        asked = body.parameters
    else:  # theta_m enters formula 2 only through the risk: no risk given (n_max was), no theta_m answer
        asked = [p for p in allowed if not (held and p == "theta_m" and choice.risk_per_hour is None)]
    for parameter in asked:
        if parameter not in allowed:
            raise DomainError("parameters", f"{parameter!r} is not a parameter of formula {choice.name!r}")
    held_age: HeldAge | None = None
    n_max = 0
    if held:
        radii = policy_radii(inputs, choice)
        assert radii.n_max is not None and radii.age_bound is not None and radii.run_probability is not None
        n_max = int(radii.n_max)
        held_age = HeldAge(
            n_max=n_max,
            age_bound=float(radii.age_bound),
            risk_per_hour=choice.risk_per_hour,
            run_probability=float(radii.run_probability),
        )
    answers = []
    for parameter in asked:
        answer: InverseResult
        with np.errstate(over="ignore", invalid="ignore"):
            if held:
                answer = max_tolerable_held_age(
                    inputs, n_max, parameter, body.budget, risk_per_hour=choice.risk_per_hour
                )
            else:
                answer = max_tolerable(inputs, parameter, body.budget)  # type: ignore[arg-type]
        _finite(parameter, answer.r_s_at_zero, *(() if answer.max_value is None else (answer.max_value,)))
        answers.append(
            InverseAnswer(
                parameter=answer.parameter,
                status=answer.status,
                max_value=answer.max_value,
                r_s_at_zero=answer.r_s_at_zero,
            )
        )
    return InverseResponse(budget=body.budget, answers=answers, formula=Formula.of(choice.info), held_age=held_age)


@formulas_router.get("", summary="The formulas the service knows, and its default")
async def list_formulas(principal: PrincipalDep) -> FormulaList:
    """Name, version, loss model, guarantee and the meaning of ``tau_dm`` of every formula."""
    return FormulaList(
        default=DEFAULT_CHOICE.name,
        default_risk_per_hour=DEFAULT_RISK_PER_HOUR,
        formulas=[Formula.of(info) for info in FORMULAS.values()],
    )
