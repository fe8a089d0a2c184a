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
from utm.core.radius import RadiusInputs, r_e, r_s, r_v

__all__ = ["INVERSE_PARAMETERS", "InverseResult", "max_tolerable"]

InverseParameter = Literal["tau_dm", "theta_m", "b", "b_o", "T_s"]
INVERSE_PARAMETERS: tuple[InverseParameter, ...] = ("tau_dm", "theta_m", "b", "b_o", "T_s")

Status = Literal["bounded", "unbounded", "infeasible"]


@dataclass(frozen=True)
class InverseResult:
    """Answer to "how large may ``parameter`` be for ``r_s <= budget``?".

    ``max_value`` is set only when ``status == "bounded"``.  ``r_s_at_zero``
    is the radius with the parameter at its most favourable value (zero;
    for ``T_s``, which must stay positive, the limit ``T_s -> 0``).
    """

    parameter: InverseParameter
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
