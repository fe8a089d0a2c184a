"""Safety radius of Quan, Fu, Cai (IEEE T-ITS 2022), vectorised.

Notation is the paper's (``../shared/seed/quan-fu-cai-safety-radius.tex``);
all quantities are SI (m, s, m/s).  Every function accepts floats or numpy
arrays that broadcast together, so one call certifies every directed pair of
a fleet.  Inputs outside the domain raise :class:`utm.errors.DomainError`
naming the field; no function returns NaN or infinity.

Ownship ``i`` (a UAV behind a velocity autopilot, ``p' = v``,
``v' = -l (v - v_c)``, ``||v_c|| <= v_m``) against obstacle ``o``:

- eq. (rv):   ``r_v = (v_m + v_o) / l``
- eq. (rji):  ``r_e = theta_m T_s / (1 - theta_m) v_o + v_o tau_dm + b + b_o``
- Theorem 2:  ``r_s >= sqrt((r_m + r_o)^2 + r_v^2) + r_e - r_o``

Theorems 3 and 5 (flight phase, one and many obstacles) give the practical
radius ``r_s'`` by the same bound, so :func:`r_s` serves both phases; the
certificate records which phase it was issued for.

Guarantee (the paper's): ``||e_o(t)|| >= r_s + r_o`` for all t implies
``||p - p_o|| >= r_m + r_o`` (no collision) -- under the averaged loss model of
Remark 2 only.  On a hold-last-value link it does not hold (runs of lost
packets; ``docs/formula2.md``, ``docs/montecarlo.md``): that is formula 2's
job (:mod:`utm.core.formula2`).  This module is formula 1 and stays as it is,
so that every number of the paper is reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.core.domain import (
    FloatArray,
    as_array,
    check_nonnegative,
    check_positive,
    check_unit_interval,
)
from utm.errors import DomainError

__all__ = [
    "FORMULA_NAME",
    "FORMULA_VERSION",
    "Fleet",
    "PairRadii",
    "RadiusInputs",
    "RadiusResult",
    "certify",
    "certify_fleet",
    "certify_pairs",
    "filtered_rate_bound",
    "noncooperative_condition",
    "r_e",
    "r_s",
    "r_v",
    "separation_core",
]

FORMULA_NAME = "quan-fu-cai-2022/theorem-2"
"""Name recorded in every certificate: the bound of Theorem 2 (= Theorems 3, 5)."""

FORMULA_VERSION = "1.0.0"
"""Bumped whenever the computed number could change for the same inputs."""


def r_v(v_m: npt.ArrayLike, v_o: npt.ArrayLike, l: npt.ArrayLike) -> FloatArray:
    """Velocity part of the radius, eq. (rv): ``r_v = (v_m + v_o) / l``.

    Bounds ``||v - v_o|| / l`` (Proposition 1), the gap between the filtered
    position error and the position error.

    Parameters
    ----------
    v_m : ownship speed bound ``||v_c|| <= v_m`` (m/s), ``>= 0``.
    v_o : bound on the obstacle's filtered-position rate ``||xi_o'||`` (m/s), ``>= 0``.
    l : ownship maneuver constant (1/s), ``> 0``.

    Returns
    -------
    r_v in metres, broadcast shape of the inputs.
    """
    v_m_ = check_nonnegative("v_m", v_m)
    v_o_ = check_nonnegative("v_o", v_o)
    l_ = check_positive("l", l)
    return (v_m_ + v_o_) / l_


def r_e(
    theta_m: npt.ArrayLike,
    T_s: npt.ArrayLike,
    tau_dm: npt.ArrayLike,
    v_o: npt.ArrayLike,
    b: npt.ArrayLike,
    b_o: npt.ArrayLike,
) -> FloatArray:
    """Estimation part of the radius, eq. (rji) of Proposition 3.

    ``r_e = theta_m T_s / (1 - theta_m) v_o + v_o tau_dm + b + b_o``:
    packet loss (hold-last-value, averaged model of Assumption 2), broadcast
    delay, ownship navigation noise and the obstacle's estimate noise.

    Parameters
    ----------
    theta_m : bound on the packet-loss probability, ``0 <= theta_m < 1``.
    T_s : interval between received packets (s), ``> 0``.
    tau_dm : bound on the transport delay (s), ``>= 0``: receive minus send time of a packet that counts
        as received (:data:`utm.core.TAU_DM_MEANING`).  Formula 1 covers neither the wait for the next
        packet nor runs of lost packets (``docs/formula2.md``); formula 2 does.
    v_o : bound on ``||xi_o'||`` (m/s), ``>= 0``.
    b : ownship estimate-noise bound ``||eps|| <= b`` (m), ``>= 0``.
    b_o : obstacle estimate-noise bound ``||eps_o|| <= b_o`` (m), ``>= 0``.

    Returns
    -------
    r_e in metres.
    """
    theta = check_unit_interval("theta_m", theta_m)
    T = check_positive("T_s", T_s)
    tau = check_nonnegative("tau_dm", tau_dm)
    vo = check_nonnegative("v_o", v_o)
    b_ = check_nonnegative("b", b)
    bo = check_nonnegative("b_o", b_o)
    return theta * T / (1.0 - theta) * vo + vo * tau + b_ + bo


def r_s(r_m: npt.ArrayLike, r_o: npt.ArrayLike, r_v: npt.ArrayLike, r_e: npt.ArrayLike) -> FloatArray:
    """Smallest safety radius of Theorem 2 (and 3, 5): ``sqrt((r_m+r_o)^2 + r_v^2) + r_e - r_o``.

    Parameters
    ----------
    r_m : ownship physical radius (m), ``>= 0``.
    r_o : obstacle radius (m), ``>= 0``.
    r_v : velocity radius from :func:`r_v` (m).
    r_e : estimation radius from :func:`r_e` (m).

    Returns
    -------
    r_s in metres; the monitor compares ``||e_o||`` with ``r_s + r_o``.
    """
    ro = check_nonnegative("r_o", r_o)
    re = check_nonnegative("r_e", r_e)
    return separation_core(r_m, ro, r_v) + re - ro


def separation_core(r_m: npt.ArrayLike, r_o: npt.ArrayLike, r_v: npt.ArrayLike) -> FloatArray:
    """``S = sqrt((r_m + r_o)^2 + r_v^2)`` (m): the filtered distance that Proposition 2 needs.

    Both formulas add their ``r_e`` to it; the monitor's held-age threshold
    (:func:`utm.core.formula2.monitor_threshold`) starts from it.
    """
    rm = check_nonnegative("r_m", r_m)
    ro = check_nonnegative("r_o", r_o)
    rv = check_nonnegative("r_v", r_v)
    d = rm + ro
    return np.asarray(np.sqrt(d * d + rv * rv), dtype=np.float64)


def noncooperative_condition(
    v_m: npt.ArrayLike, v_o: npt.ArrayLike, v_b: npt.ArrayLike, v_bo: npt.ArrayLike
) -> npt.NDArray[np.bool_]:
    """Theorem 1 condition (iii): ``v_m >= v_o + v_b + v_bo``.

    Required for the separation principle against a non-cooperative obstacle:
    the ownship must outrun the obstacle's filtered rate plus the rates of
    both estimate noises.  For a cooperative obstacle (Remark 6) it is usually
    not needed, which the paper argues but does not prove.
    """
    vm = check_nonnegative("v_m", v_m)
    vo = check_nonnegative("v_o", v_o)
    vb = check_nonnegative("v_b", v_b)
    vbo = check_nonnegative("v_bo", v_bo)
    return np.asarray(vm >= vo + vb + vbo)


def filtered_rate_bound(v_m_o: npt.ArrayLike, l_o: npt.ArrayLike, l_own: npt.ArrayLike) -> FloatArray:
    """Bound on ``||xi_o'||`` for an obstacle UAV with its own maneuver constant.

    The ownship builds the obstacle's filtered position with **its own**
    ``l_own``: ``xi_o = p_o + v_o / l_own``.  The obstacle flies the same
    model with ``l_o`` and ``||v_c,o|| <= v_m,o``, so ``||v_o|| <= v_m,o``
    (Proposition 1, from rest or any start within the bound) and

        xi_o' = v_o + v_o' / l_own = v_o - k (v_o - v_c,o) = (1 - k) v_o + k v_c,o,
        with k = l_o / l_own > 0.

    By the triangle inequality ``||xi_o'|| <= (|1 - k| + k) v_m,o``, which is
    ``v_m,o`` for ``k <= 1`` and ``(2k - 1) v_m,o`` for ``k > 1``:

        v_o = v_m,o * max(1, 2 l_o / l_own - 1).

    The bound is tight: for ``k > 1`` take ``v_o = -v_m,o u`` and
    ``v_c,o = v_m,o u`` (full reversal); for ``k <= 1`` take
    ``v_o = v_c,o = v_m,o u`` (cruise).  With ``l_o = l_own`` it is the
    paper's ``v_o = v_m,o``.

    Parameters
    ----------
    v_m_o : obstacle UAV speed bound (m/s), ``>= 0``.
    l_o : obstacle maneuver constant (1/s), ``> 0``.
    l_own : ownship maneuver constant (1/s), ``> 0``.
    """
    vmo = check_nonnegative("v_m_o", v_m_o)
    lo = check_positive("l_o", l_o)
    lown = check_positive("l_own", l_own)
    return vmo * np.maximum(1.0, 2.0 * lo / lown - 1.0)


@dataclass(frozen=True)
class RadiusInputs:
    """Every input of one (or many, as arrays) directed pair's radius.

    ``v_o`` is the bound on the obstacle's filtered-position rate as seen by
    this ownship (for an obstacle UAV use :func:`filtered_rate_bound`).
    The link fields describe the broadcaster's link to the ownship.
    """

    r_m: npt.ArrayLike
    l: npt.ArrayLike
    v_m: npt.ArrayLike
    b: npt.ArrayLike
    v_b: npt.ArrayLike
    r_o: npt.ArrayLike
    v_o: npt.ArrayLike
    b_o: npt.ArrayLike
    v_bo: npt.ArrayLike
    T_s: npt.ArrayLike
    tau_dm: npt.ArrayLike
    """Bound on the transport delay (s) of the obstacle's received packets (:data:`utm.core.TAU_DM_MEANING`)."""
    theta_m: npt.ArrayLike


@dataclass(frozen=True)
class RadiusResult:
    """Radius of one or many directed pairs; arrays share the inputs' broadcast shape.

    ``condition_iii`` is Theorem 1 (iii); ``speed_margin = v_m - (v_o + v_b + v_bo)``
    says by how much it holds (``>= 0``) or fails.
    """

    r_v: FloatArray
    r_e: FloatArray
    r_s: FloatArray
    r_s_plus_r_o: FloatArray
    condition_iii: npt.NDArray[np.bool_]
    speed_margin: FloatArray


def certify(inputs: RadiusInputs) -> RadiusResult:
    """Theorem 2 radius and condition (iii) for broadcastable ``inputs``.

    A scalar input set gives 0-d arrays; ``float(result.r_s)`` is the radius.
    The same function serves the stateless calculator, stored certificates
    and the monitor's recomputation, so all three agree bit for bit.
    """
    rv = r_v(inputs.v_m, inputs.v_o, inputs.l)
    re = r_e(inputs.theta_m, inputs.T_s, inputs.tau_dm, inputs.v_o, inputs.b, inputs.b_o)
    rs = r_s(inputs.r_m, inputs.r_o, rv, re)
    ro = check_nonnegative("r_o", inputs.r_o)
    vb = check_nonnegative("v_b", inputs.v_b)
    vbo = check_nonnegative("v_bo", inputs.v_bo)
    vm = check_nonnegative("v_m", inputs.v_m)
    vo = check_nonnegative("v_o", inputs.v_o)
    margin = vm - (vo + vb + vbo)
    return RadiusResult(
        r_v=rv,
        r_e=re,
        r_s=rs,
        r_s_plus_r_o=rs + ro,
        condition_iii=noncooperative_condition(vm, vo, vb, vbo),
        speed_margin=np.asarray(margin, dtype=np.float64),
    )


@dataclass(frozen=True)
class Fleet:
    """Per-vehicle parameters of a fleet, each an array of shape ``(n,)``.

    ``is_uav`` marks cooperative UAVs (they are ownships and obstacles);
    the others are non-cooperative obstacles (balloons, aircraft) whose
    ``radius`` is ``r_o`` and whose ``v_o`` is their declared bound on
    ``||xi_o'||``; their ``l``, ``v_m``, ``b``, ``v_b`` are ignored.
    For a UAV, ``radius`` is ``r_m``, ``v_o`` is ignored and its rate as an
    obstacle follows from :func:`filtered_rate_bound`.
    The link fields (``T_s``, ``tau_dm``, ``theta_m``, ``b_o``, ``v_bo``) are
    those of the vehicle **as a broadcaster**.
    """

    is_uav: npt.NDArray[np.bool_]
    radius: FloatArray
    l: FloatArray
    v_m: FloatArray
    b: FloatArray
    v_b: FloatArray
    v_o: FloatArray
    T_s: FloatArray
    tau_dm: FloatArray
    theta_m: FloatArray
    b_o: FloatArray
    v_bo: FloatArray

    def __len__(self) -> int:
        return int(np.asarray(self.is_uav).shape[0])


@dataclass(frozen=True)
class PairRadii:
    """Radii of directed pairs ``ownship[k] <- obstacle[k]`` (indices into a :class:`Fleet`)."""

    ownship: npt.NDArray[np.intp]
    obstacle: npt.NDArray[np.intp]
    v_o: FloatArray
    r_o: FloatArray
    cooperative: npt.NDArray[np.bool_]
    result: RadiusResult


def pair_inputs(fleet: Fleet, ownship: npt.NDArray[np.intp], obstacle: npt.NDArray[np.intp]) -> RadiusInputs:
    """Gather the inputs of pairs ``ownship[k] <- obstacle[k]`` from per-vehicle arrays."""
    is_uav = np.asarray(fleet.is_uav, dtype=bool)
    if not is_uav[ownship].all():
        raise DomainError("ownship", "a non-cooperative obstacle cannot be an ownship")
    if np.any(ownship == obstacle):
        raise DomainError("obstacle", "a vehicle is not its own obstacle")
    l = as_array("l", fleet.l)
    l_own = l[ownship]
    obstacle_is_uav = is_uav[obstacle]
    # l of a non-cooperative obstacle is meaningless; substitute l_own so the
    # unused branch of np.where cannot raise on it.
    l_obs = np.where(obstacle_is_uav, l[obstacle], l_own)
    v_m = as_array("v_m", fleet.v_m)
    v_o = np.where(
        obstacle_is_uav,
        filtered_rate_bound(np.where(obstacle_is_uav, v_m[obstacle], 0.0), l_obs, l_own),
        as_array("v_o", fleet.v_o)[obstacle],
    )
    return RadiusInputs(
        r_m=as_array("r_m", fleet.radius)[ownship],
        l=l_own,
        v_m=v_m[ownship],
        b=as_array("b", fleet.b)[ownship],
        v_b=as_array("v_b", fleet.v_b)[ownship],
        r_o=as_array("r_o", fleet.radius)[obstacle],
        v_o=v_o,
        b_o=as_array("b_o", fleet.b_o)[obstacle],
        v_bo=as_array("v_bo", fleet.v_bo)[obstacle],
        T_s=as_array("T_s", fleet.T_s)[obstacle],
        tau_dm=as_array("tau_dm", fleet.tau_dm)[obstacle],
        theta_m=as_array("theta_m", fleet.theta_m)[obstacle],
    )


def certify_pairs(fleet: Fleet, ownship: npt.ArrayLike, obstacle: npt.ArrayLike) -> PairRadii:
    """Radius of each directed pair ``ownship[k] <- obstacle[k]`` of ``fleet``.

    This is what the monitor calls for the candidate pairs it meets, so no
    N^2 table of radii need be stored.
    """
    own = np.asarray(ownship, dtype=np.intp)
    obs = np.asarray(obstacle, dtype=np.intp)
    inputs = pair_inputs(fleet, own, obs)
    return PairRadii(
        ownship=own,
        obstacle=obs,
        v_o=np.asarray(inputs.v_o, dtype=np.float64),
        r_o=np.asarray(inputs.r_o, dtype=np.float64),
        cooperative=np.asarray(fleet.is_uav, dtype=bool)[obs],
        result=certify(inputs),
    )


def certify_fleet(fleet: Fleet) -> PairRadii:
    """Every directed pair of a fleet: each UAV as ownship against every other vehicle.

    For ``n`` UAVs that is ``n (n - 1)`` pairs, ordered by ownship then obstacle.
    """
    n = len(fleet)
    is_uav = np.asarray(fleet.is_uav, dtype=bool)
    own_idx = np.flatnonzero(is_uav)
    own = np.repeat(own_idx, n - 1)
    # For each ownship, every index but its own: take 0..n-2 and shift those >= i.
    base = np.tile(np.arange(n - 1, dtype=np.intp), own_idx.size)
    obs = base + (base >= own)
    return certify_pairs(fleet, own, obs)
