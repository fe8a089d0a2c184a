"""Formula 2: safety radii that bound the age of held information (``docs/formula2.md``).

Formula 1 (:mod:`utm.core.radius`, the paper's Theorem 2) budgets packet
loss with ``theta_m T_s / (1 - theta_m) v_o``, the *mean* extra age of an
averaged receiver (Remark 2).  A real hold-last-value receiver holds data of
age ``a(t)``; with ``S = sqrt((r_m + r_o)^2 + r_v^2)`` and the same
``r_v = (v_m + v_o) / l`` the results proved in ``docs/formula2.md`` are:

- **Theorem A** (pointwise, no assumption on loss): the true filtered
  distance satisfies ``||xi - xi_o|| >= ||e_o|| - b - b_o - v_o a``, so
  ``||e_o(t)|| >= S + b + b_o + v_o a(t)`` at every t means no collision
  (:func:`safety_threshold`).
- **Theorem A'** (a third-party monitor holding *both* tracks, ages
  ``a_own`` and ``a_o``): ``S + b + b_o + v_m a_own + v_o a_o``
  (:func:`monitor_threshold`).
- **Theorem B** (design phase, fixed radius): with at most ``n_max`` losses
  in a row the age stays below ``a_max = tau_dm + (n_max + 1) T_s``
  (:func:`utm.core.heldage.age_bound`).  A controller that satisfies Lemma 1
  on the sphere ``||e_o|| = r_s + r_o`` and escapes at full speed inside it,
  under condition (iii) ``v_m >= v_o + v_b + v_bo``, keeps the vehicles
  apart if

      r_e = (v_o + v_bo) a_max + b + b_o,     r_s = S + r_e - r_o      (:func:`certify_held_age`).

  The ``v_bo`` term pays for the jump of the held estimate at each arrival
  (its noise moves by at most ``v_bo`` per second of measurement time).

``tau_dm`` means the same in both formulas: a bound on the transport delay
(receive minus send time) of a packet that counts as received.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.core.domain import FloatArray, check_nonnegative
from utm.core.heldage import age_bound
from utm.core.radius import RadiusInputs, RadiusResult, certify, r_s, r_v, separation_core

__all__ = [
    "FORMULA2_NAME",
    "FORMULA2_VERSION",
    "HeldAgeResult",
    "certify_held_age",
    "monitor_threshold",
    "r_e_held_age",
    "safety_threshold",
    "separation_core",
]

FORMULA2_NAME = "utm/held-age-bound"
"""Name recorded in every formula 2 certificate (``docs/formula2.md``, Theorem B)."""

FORMULA2_VERSION = "2.0.0"
"""Bumped whenever the computed number could change for the same inputs."""


def r_e_held_age(
    a_max: npt.ArrayLike, v_o: npt.ArrayLike, v_bo: npt.ArrayLike, b: npt.ArrayLike, b_o: npt.ArrayLike
) -> FloatArray:
    """Estimation part of formula 2 (Theorem B): ``r_e = (v_o + v_bo) a_max + b + b_o`` (m).

    Parameters
    ----------
    a_max : bound on the age of held obstacle data (s), from :func:`utm.core.heldage.age_bound`.
    v_o : bound on ``||xi_o'||`` (m/s).
    v_bo : bound on the rate of the obstacle's estimate noise (m/s).
    b, b_o : ownship and obstacle estimate-noise bounds (m).
    """
    a = check_nonnegative("a_max", a_max)
    vo = check_nonnegative("v_o", v_o)
    vbo = check_nonnegative("v_bo", v_bo)
    return (vo + vbo) * a + check_nonnegative("b", b) + check_nonnegative("b_o", b_o)


@dataclass(frozen=True)
class HeldAgeResult:
    """Formula 2 radius of one or many directed pairs (arrays share the inputs' broadcast shape).

    ``age_bound`` is ``a_max = tau_dm + (n_max + 1) T_s`` (s): the
    certificate holds only while the held obstacle data is younger.
    ``n_max`` is the loss run it was built for.  The other fields are as in
    :class:`utm.core.radius.RadiusResult`.
    """

    r_v: FloatArray
    r_e: FloatArray
    r_s: FloatArray
    r_s_plus_r_o: FloatArray
    condition_iii: npt.NDArray[np.bool_]
    speed_margin: FloatArray
    age_bound: FloatArray
    n_max: FloatArray


def certify_held_age(inputs: RadiusInputs, n_max: npt.ArrayLike) -> HeldAgeResult:
    """Theorem B radius for broadcastable ``inputs`` and loss-run bound ``n_max``.

    ``theta_m`` does not enter the radius: it enters only the probability
    that a run longer than ``n_max`` occurs
    (:func:`utm.core.heldage.run_probability_bound`), which the certificate
    states beside the radius.
    """
    base: RadiusResult = certify(inputs)  # domain checks of every field, r_v, condition (iii)
    a_max = age_bound(inputs.tau_dm, inputs.T_s, n_max)
    re = r_e_held_age(a_max, inputs.v_o, inputs.v_bo, inputs.b, inputs.b_o)
    rs = r_s(inputs.r_m, inputs.r_o, base.r_v, re)
    ro = check_nonnegative("r_o", inputs.r_o)
    return HeldAgeResult(
        r_v=base.r_v,
        r_e=re,
        r_s=rs,
        r_s_plus_r_o=rs + ro,
        condition_iii=base.condition_iii,
        speed_margin=base.speed_margin,
        age_bound=a_max,
        n_max=check_nonnegative("n_max", n_max),
    )


def safety_threshold(
    r_m: npt.ArrayLike,
    r_o: npt.ArrayLike,
    l: npt.ArrayLike,
    v_m: npt.ArrayLike,
    v_o: npt.ArrayLike,
    b: npt.ArrayLike,
    b_o: npt.ArrayLike,
    age: npt.ArrayLike,
) -> FloatArray:
    """Theorem A: ``R(a) = S + b + b_o + v_o a`` (m), the ownship's own age-aware threshold.

    ``||e_o|| >= R(a)`` at a time ``t`` with held obstacle age ``a`` implies
    ``||xi - xi_o|| >= S`` at ``t``; holding at every ``t`` it implies no
    collision (Proposition 2).  No assumption on loss runs.
    """
    S = separation_core(r_m, r_o, r_v(v_m, v_o, l))
    return (
        S
        + check_nonnegative("b", b)
        + check_nonnegative("b_o", b_o)
        + check_nonnegative("v_o", v_o) * (check_nonnegative("age", age))
    )


def monitor_threshold(
    S: npt.ArrayLike,
    b: npt.ArrayLike,
    b_o: npt.ArrayLike,
    v_m: npt.ArrayLike,
    age_own: npt.ArrayLike,
    v_o: npt.ArrayLike,
    age_obs: npt.ArrayLike,
) -> FloatArray:
    """Theorem A': ``S + b + b_o + v_m a_own + v_o a_o`` (m), for a monitor holding both tracks.

    The monitor holds the ownship's broadcast of age ``a_own`` and the
    obstacle's of age ``a_o`` (its clock minus each packet's send time).
    The ownship's filtered position moves at most ``v_m`` per second
    (``xi' = v_c``), the obstacle's at most ``v_o``, so the distance between
    the held estimates is at most ``b + b_o + v_m a_own + v_o a_o`` more than
    the true filtered distance.  Hot path of the monitor: ``S`` is passed in
    precomputed and no domain checks are made (the caller's inputs come from
    certificates that were checked when issued; ages are clamped at 0).

    Parameters
    ----------
    S : :func:`separation_core` of each pair (m).
    b, b_o : noise bounds of the ownship's and the obstacle's broadcasts (m).
    v_m : ownship speed bound (m/s); v_o : bound on ``||xi_o'||`` (m/s).
    age_own, age_obs : ages of the held estimates (s); negative ages (clock skew) count as 0.
    """
    a1 = np.maximum(np.asarray(age_own, dtype=np.float64), 0.0)
    a2 = np.maximum(np.asarray(age_obs, dtype=np.float64), 0.0)
    out = np.asarray(S, dtype=np.float64) + np.asarray(b, dtype=np.float64) + np.asarray(b_o, dtype=np.float64)
    out = out + np.asarray(v_m, dtype=np.float64) * a1 + np.asarray(v_o, dtype=np.float64) * a2
    return np.asarray(out, dtype=np.float64)
