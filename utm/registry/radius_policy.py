"""Which formula a radius comes from, and with what loss-run bound: the one place a choice becomes radii.

The service certifies with formula 2 (``utm/held-age-bound``, ``docs/formula2.md``
Theorem B) unless the caller names formula 1 (the paper's Theorem 2).  Formula 2
needs ``n_max``, the most packets of the obstacle's broadcast lost in a row; the
caller gives it, or gives a risk target per flight hour (default
:data:`DEFAULT_RISK_PER_HOUR`) and ``n_max`` is the smallest run whose i.i.d.
union bound over one hour of that link's packets meets it
(:func:`utm.core.n_max_for_risk`).  Either way the certificate states the
probability per flight hour of a longer run (``run_probability``).

Both the stored certificates (:mod:`utm.registry.certification`) and the
stateless calculator (``POST /v1/radius``) call :func:`policy_radii`, so the
same inputs and choice give the same floats bit for bit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.core import (
    FORMULA_1,
    FORMULA_2,
    FormulaInfo,
    RadiusInputs,
    certify,
    certify_held_age,
    formula_info,
    n_max_for_risk,
    packets_per_hour,
    run_probability_bound,
)
from utm.core.domain import FloatArray
from utm.errors import DomainError

__all__ = [
    "DEFAULT_CHOICE",
    "DEFAULT_RISK_PER_HOUR",
    "FORMULA_1_CHOICE",
    "FormulaChoice",
    "PolicyRadii",
    "loss_run_for_risk",
    "policy_radii",
    "run_probability_per_hour",
]

DEFAULT_RISK_PER_HOUR = 1e-6
"""Accepted probability per flight hour of a loss run longer than the certificate's ``n_max``."""


@dataclass(frozen=True)
class FormulaChoice:
    """A formula by name and, for formula 2, either ``n_max`` or ``risk_per_hour`` (exactly one).

    Build it with :meth:`of`, which fills in the service's defaults and
    refuses combinations that mean nothing (a loss-run bound for formula 1).
    """

    name: str
    risk_per_hour: float | None = None
    n_max: int | None = None

    @classmethod
    def of(
        cls, name: str | None = None, *, risk_per_hour: float | None = None, n_max: int | None = None
    ) -> FormulaChoice:
        """The choice for ``name`` (default formula 2); formula 2 without either bound gets the default risk."""
        info = formula_info(FORMULA_2.name if name is None else name)
        if info.name == FORMULA_1.name:
            if risk_per_hour is not None or n_max is not None:
                field = "n_max" if n_max is not None else "risk_per_hour"
                raise DomainError(field, f"applies to formula {FORMULA_2.name!r} only, not {FORMULA_1.name!r}")
            return cls(info.name)
        if risk_per_hour is not None and n_max is not None:
            raise DomainError("n_max", "give n_max or risk_per_hour, not both (n_max follows from the risk)")
        if n_max is not None:
            if isinstance(n_max, bool) or not isinstance(n_max, int) or n_max < 0:
                raise DomainError("n_max", f"must be a whole number of packets >= 0, got {n_max!r}")
            return cls(info.name, n_max=n_max)
        risk = DEFAULT_RISK_PER_HOUR if risk_per_hour is None else float(risk_per_hour)
        if not (math.isfinite(risk) and 0.0 < risk < 1.0):
            raise DomainError("risk_per_hour", f"must be in (0, 1), got {risk_per_hour!r}")
        return cls(info.name, risk_per_hour=risk)

    @property
    def info(self) -> FormulaInfo:
        """Name, version, loss model, guarantee and the meaning of ``tau_dm``."""
        return formula_info(self.name)

    @property
    def held_age(self) -> bool:
        """Is this formula 2 (a loss-run bound and an age bound in every certificate)?"""
        return self.name == FORMULA_2.name


DEFAULT_CHOICE = FormulaChoice.of()
"""Formula 2 with ``n_max`` derived from :data:`DEFAULT_RISK_PER_HOUR`: the service's default."""

FORMULA_1_CHOICE = FormulaChoice.of(FORMULA_1.name)
"""The paper's Theorem 2 (reproduces Table I)."""


@functools.lru_cache(maxsize=65_536)
def loss_run_for_risk(theta_m: float, T_s: float, risk_per_hour: float) -> tuple[int, float]:
    """:func:`utm.core.n_max_for_risk`, remembered: it costs about 0.3 ms and fleets share few links."""
    return n_max_for_risk(theta_m, T_s, risk_per_hour)


@functools.lru_cache(maxsize=65_536)
def run_probability_per_hour(theta_m: float, T_s: float, n_max: int) -> float:
    """Union bound on P(a run of more than ``n_max`` losses in one flight hour of this link)."""
    return run_probability_bound(theta_m, packets_per_hour(T_s), n_max)


@dataclass(frozen=True)
class PolicyRadii:
    """Radii of pairs under one :class:`FormulaChoice`; arrays share the inputs' broadcast shape.

    ``r_v, r_e, r_s, r_s_plus_r_o`` (m), ``condition_iii``, ``speed_margin``
    (m/s) as in :class:`utm.core.RadiusResult`.  For formula 2 ``n_max``
    (packets), ``age_bound`` (s, ``tau_dm + (n_max + 1) T_s``) and
    ``run_probability`` (per flight hour) are set; for formula 1 they are ``None``.
    """

    choice: FormulaChoice
    r_v: FloatArray
    r_e: FloatArray
    r_s: FloatArray
    r_s_plus_r_o: FloatArray
    condition_iii: npt.NDArray[np.bool_]
    speed_margin: FloatArray
    n_max: npt.NDArray[np.int64] | None = None
    age_bound: FloatArray | None = None
    run_probability: FloatArray | None = None


_SMALL = 256
"""Up to this many pairs, distinct links are found with a dict instead of numpy sorts."""


def _loss_run(choice: FormulaChoice, theta_m: float, T_s: float) -> tuple[int, float]:
    if choice.n_max is not None:
        return choice.n_max, run_probability_per_hour(theta_m, T_s, choice.n_max)
    assert choice.risk_per_hour is not None  # FormulaChoice.of guarantees one of the two
    return loss_run_for_risk(theta_m, T_s, choice.risk_per_hour)


def _loss_runs(choice: FormulaChoice, theta_m: FloatArray, T_s: FloatArray) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """``n_max`` and the stated probability per flight hour for each pair (computed once per distinct link)."""
    if theta_m.size <= _SMALL:  # a request or a small fleet: a dict is cheaper than three sorts
        links: dict[tuple[float, float], tuple[int, float]] = {}
        flat = list(zip(theta_m.ravel().tolist(), T_s.ravel().tolist(), strict=True))
        for link in flat:
            if link not in links:
                links[link] = _loss_run(choice, *link)
        n_small = np.asarray([links[link][0] for link in flat], dtype=np.int64).reshape(theta_m.shape)
        p_small = np.asarray([links[link][1] for link in flat], dtype=np.float64).reshape(theta_m.shape)
        return n_small, p_small
    # distinct (theta_m, T_s) links by integer codes: np.unique(axis=1) on floats sorts void views, 20x slower
    thetas, i_theta = np.unique(theta_m.ravel(), return_inverse=True)
    intervals, i_T = np.unique(T_s.ravel(), return_inverse=True)
    codes, where = np.unique(i_theta.astype(np.int64) * intervals.size + i_T, return_inverse=True)
    n = np.empty(codes.size, dtype=np.int64)
    p = np.empty(codes.size)
    for k, code in enumerate(codes.tolist()):
        n[k], p[k] = _loss_run(choice, float(thetas[code // intervals.size]), float(intervals[code % intervals.size]))
    where = np.asarray(where).ravel()
    return n[where].reshape(theta_m.shape), p[where].reshape(theta_m.shape)


def policy_radii(inputs: RadiusInputs, choice: FormulaChoice = DEFAULT_CHOICE) -> PolicyRadii:
    """The radii of ``inputs`` (broadcastable arrays) under ``choice``.

    Raises :class:`utm.errors.DomainError` naming the field for inputs outside
    the domain, as :func:`utm.core.certify` does.
    """
    if not choice.held_age:
        res = certify(inputs)
        return PolicyRadii(choice, res.r_v, res.r_e, res.r_s, res.r_s_plus_r_o, res.condition_iii, res.speed_margin)
    # the loss-run search checks theta_m and T_s itself; certify_held_age checks every field
    theta, T_s = np.broadcast_arrays(
        np.asarray(inputs.theta_m, dtype=np.float64), np.asarray(inputs.T_s, dtype=np.float64)
    )
    n, p = _loss_runs(choice, theta, T_s)
    held = certify_held_age(inputs, n)
    return PolicyRadii(
        choice,
        held.r_v,
        held.r_e,
        held.r_s,
        held.r_s_plus_r_o,
        held.condition_iii,
        held.speed_margin,
        n_max=n,
        age_bound=held.age_bound,
        run_probability=p,
    )
