"""Inverse design: how much uncertainty does a radius budget tolerate?

Given a budget ``R`` for the safety radius ``r_s`` and every other input
fixed, find the largest value of one uncertainty bound for which
Theorem 2's radius still fits: ``r_s(inputs) <= R``.  ``r_s`` is affine
in each of ``tau_dm``, ``b``, ``b_o`` and ``T_s`` and monotone in
``theta_m``, so each answer is closed form.  Write ``A = sqrt((r_m+r_o)^2 + r_v^2)``
and the *slack* ``s = R - (A - r_o) - (r_e without the parameter's term)``:

- ``tau_dm_max = s / v_o``
- ``b_max = s``, ``b_o_max = s``
- ``theta_m_max = q / (1 + q)`` with ``q = s / (T_s v_o)`` (from ``theta/(1-theta) = q``)
- ``T_s_max = s (1 - theta_m) / (theta_m v_o)``

``s < 0`` means the budget is too small even with that bound at zero
(``infeasible``); a zero coefficient (``v_o = 0``, or ``theta_m = 0`` for
``T_s``) means the parameter does not enter the radius (``unbounded``).
No answer is ever an infinity or a NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

from utm.core.domain import check_nonnegative, check_positive, check_unit_interval
from utm.core.formula2 import r_e_held_age
from utm.core.heldage import packets_per_hour, run_probability_bound
from utm.core.radius import RadiusInputs, r_e, r_s, r_v
from utm.errors import DomainError

__all__ = [
    "HELD_AGE_INVERSE_PARAMETERS",
    "INVERSE_PARAMETERS",
    "InverseResult",
    "max_tolerable",
    "max_tolerable_held_age",
]

InverseParameter = Literal["tau_dm", "theta_m", "b", "b_o", "T_s"]
INVERSE_PARAMETERS: tuple[InverseParameter, ...] = ("tau_dm", "theta_m", "b", "b_o", "T_s")

HeldAgeParameter = Literal["tau_dm", "b", "b_o", "T_s", "n_max", "theta_m"]
HELD_AGE_INVERSE_PARAMETERS: tuple[HeldAgeParameter, ...] = ("tau_dm", "b", "b_o", "T_s", "n_max", "theta_m")

Status = Literal["bounded", "unbounded", "infeasible"]


@dataclass(frozen=True)
class InverseResult:
    """Answer to "how large may ``parameter`` be for ``r_s <= budget``?".

    ``max_value`` is set only when ``status == "bounded"``.  ``r_s_at_zero``
    is the radius with the parameter at its most favourable value (zero;
    for ``T_s``, which must stay positive, the limit ``T_s -> 0``).
    """

    parameter: InverseParameter | HeldAgeParameter
    budget: float
    status: Status
    max_value: float | None
    r_s_at_zero: float


def _zeroed(inputs: RadiusInputs, parameter: InverseParameter) -> RadiusInputs:
    if parameter == "T_s":
        # T_s must stay > 0; theta_m = 0 removes the loss term just as T_s -> 0 does.
        return replace(inputs, theta_m=0.0)
    return replace(inputs, **{parameter: 0.0})


def max_tolerable(inputs: RadiusInputs, parameter: InverseParameter, budget: float) -> InverseResult:
    """Largest ``parameter`` such that Theorem 2's ``r_s`` does not exceed ``budget``.

    Parameters
    ----------
    inputs : scalar inputs of one directed pair; the value of ``parameter`` in it is ignored.
    parameter : one of ``tau_dm``, ``theta_m``, ``b``, ``b_o``, ``T_s``.
    budget : the radius ``r_s`` the operator is prepared to fly with (m), ``>= 0``.
    """
    R = float(check_nonnegative("budget", budget))
    base = _zeroed(inputs, parameter)
    rv = r_v(base.v_m, base.v_o, base.l)
    re0 = r_e(base.theta_m, base.T_s, base.tau_dm, base.v_o, base.b, base.b_o)
    rs0 = float(r_s(base.r_m, base.r_o, rv, re0))
    slack = R - rs0
    v_o = float(check_nonnegative("v_o", inputs.v_o))

    if slack < 0:
        return InverseResult(parameter, R, "infeasible", None, rs0)

    coefficient: float
    if parameter in ("b", "b_o"):
        coefficient = 1.0
    elif parameter == "tau_dm":
        coefficient = v_o
    elif parameter == "theta_m":
        coefficient = float(check_positive("T_s", base.T_s)) * v_o  # multiplies q = theta / (1 - theta)
    else:  # T_s
        theta = float(check_unit_interval("theta_m", inputs.theta_m))
        coefficient = theta / (1.0 - theta) * v_o

    if coefficient == 0.0:
        return InverseResult(parameter, R, "unbounded", None, rs0)
    x = slack / coefficient
    if parameter == "theta_m":
        x = x / (1.0 + x)
        if not x < 1.0:  # q so large that theta rounds to 1: refuse rather than return 1
            x = math.nextafter(1.0, 0.0)
    return InverseResult(parameter, R, "bounded", x, rs0)


# -- formula 2 (docs/formula2.md, Theorem B) ------------------------------------------------------


def max_tolerable_held_age(
    inputs: RadiusInputs,
    n_max: int,
    parameter: HeldAgeParameter,
    budget: float,
    risk_per_hour: float | None = None,
) -> InverseResult:
    """Largest ``parameter`` such that formula 2's ``r_s`` does not exceed ``budget``.

    ``r_s = S + (v_o + v_bo)(tau_dm + (n_max + 1) T_s) + b + b_o - r_o`` is
    affine in ``tau_dm``, ``b``, ``b_o``, ``T_s`` and ``n_max``; ``n_max``'s
    answer is rounded down to a whole packet.  ``theta_m`` does not enter
    the radius, only the probability of a run longer than ``n_max``: its
    answer needs ``risk_per_hour`` and is the largest ``theta_m`` whose
    per-hour union bound (:func:`utm.core.heldage.run_probability_bound`) at the
    largest ``n_max`` that fits the budget stays within the risk.

    Parameters
    ----------
    inputs : scalar inputs of one directed pair; the value of ``parameter`` in it is ignored.
    n_max : the loss-run bound (ignored when ``parameter`` is ``n_max`` or ``theta_m``).
    parameter : one of :data:`HELD_AGE_INVERSE_PARAMETERS`.
    budget : the radius ``r_s`` (m), ``>= 0``.
    risk_per_hour : accepted probability per flight hour of a longer run (needed for ``theta_m``).
    """
    R = float(check_nonnegative("budget", budget))
    v_o = float(check_nonnegative("v_o", inputs.v_o))
    rate = v_o + float(check_nonnegative("v_bo", inputs.v_bo))
    T_s = float(check_positive("T_s", inputs.T_s))
    if parameter == "theta_m":
        if risk_per_hour is None:
            raise DomainError("risk_per_hour", "is needed to answer for theta_m (it does not enter the radius)")
        runs = max_tolerable_held_age(inputs, 0, "n_max", R)
        if runs.status != "bounded" or runs.max_value is None:
            return InverseResult("theta_m", R, runs.status, None, runs.r_s_at_zero)
        return _max_theta(int(runs.max_value), T_s, float(risk_per_hour), R, runs.r_s_at_zero)
    runs_n = 0 if parameter == "n_max" else int(check_nonnegative("n_max", n_max))
    T_eff = 0.0 if parameter == "T_s" else T_s  # T_s -> 0 is its most favourable value
    tau = 0.0 if parameter == "tau_dm" else float(check_nonnegative("tau_dm", inputs.tau_dm))
    b = 0.0 if parameter == "b" else float(check_nonnegative("b", inputs.b))
    b_o = 0.0 if parameter == "b_o" else float(check_nonnegative("b_o", inputs.b_o))
    rv = r_v(inputs.v_m, inputs.v_o, inputs.l)
    a_max = tau + (runs_n + 1) * T_eff  # the age bound with the parameter at its most favourable value
    rs0 = float(r_s(inputs.r_m, inputs.r_o, rv, r_e_held_age(a_max, inputs.v_o, inputs.v_bo, b, b_o)))
    slack = R - rs0
    if slack < 0:
        return InverseResult(parameter, R, "infeasible", None, rs0)
    coefficient = {
        "tau_dm": rate,
        "b": 1.0,
        "b_o": 1.0,
        "T_s": rate * (runs_n + 1),
        "n_max": rate * T_s,
    }[parameter]
    if coefficient == 0.0:
        return InverseResult(parameter, R, "unbounded", None, rs0)
    x = slack / coefficient
    if parameter == "n_max":
        x = float(math.floor(x))
    return InverseResult(parameter, R, "bounded", x, rs0)


def _max_theta(n: int, T_s: float, risk: float, budget: float, rs0: float) -> InverseResult:
    if not 0.0 < risk < 1.0:
        raise DomainError("risk_per_hour", f"must be in (0, 1), got {risk!r}")
    N = packets_per_hour(T_s)
    if n >= N:
        return InverseResult("theta_m", budget, "unbounded", None, rs0)
    # the bound increases with theta up to (n+1)/(n+2) (above it the bound exceeds 1): bisect below
    lo, hi = 0.0, (n + 1.0) / (n + 2.0)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if run_probability_bound(mid, N, n) <= risk:
            lo = mid
        else:
            hi = mid
    return InverseResult("theta_m", budget, "bounded", lo, rs0)
