"""Evaluation of directed pairs: ``||e_o||`` against the violation threshold, vectorised over candidates.

For ownship ``i`` (a registered UAV with maneuver constant ``l_i``) and
obstacle ``j``, both filtered positions are built with ``l_i`` (paper,
Section II-B; DESIGN.md "different maneuver constants"):

    e_o = xi_hat_i - xi_hat_j = (p_i - p_j) + (v_i - v_j) / l_i.

A pair is **judged** when a radius applies to it: under policy
``certificate``, a certificate of ``i <- j`` in force (and ``l_i`` known);
under ``recompute``, both vehicles registered with complete parameters,
the radius then coming from :func:`utm.core.certify_pairs` on the current
registry inputs.  Every other pair with a possible ownship (a registered
UAV or an unregistered vehicle) is **unjudged** and may raise
``uncertified``; for an ownship without ``l`` its ``||e_o||`` is the plain
position distance.

The violation threshold ``R`` of a judged pair (``threshold`` mode):

- ``held_age``: Theorem A' of ``docs/formula2.md``
  (:func:`utm.core.monitor_threshold`),
  ``R = S + b + b_o + v_m (a_own + margin) + v_o (a_o + margin)``, with the
  pair's ``S``, ``b``, ``b_o``, ``v_m``, ``v_o`` from the certificate in force
  (or, under ``recompute``, from the current registry inputs) and the held
  ages ``a = now - send time`` of the two broadcasts.  ``||e_o|| >= R`` proves
  the true filtered distance ``>= S`` at ``now`` without any assumption on
  loss; the margin (the evaluation period) extends that to the next
  evaluation.  A pair whose inputs are unknown is not judged.
- ``fixed``: ``R = r_s + r_o`` of the radius in force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.core import certify_pairs, filtered_rate_bound, monitor_threshold, separation_core
from utm.monitor.config import RadiusPolicy, ThresholdMode
from utm.monitor.snapshot import CertIndex, ParamTable, pair_key

__all__ = [
    "PairEvaluation",
    "directed_pairs",
    "evaluate_pairs",
    "max_recomputed_core",
    "max_recomputed_radius",
    "recomputed_row_speed",
]

FloatArray = npt.NDArray[np.float64]
IntpArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class PairEvaluation:
    """Directed pairs ``own[k] <- obs[k]`` (track rows), arrays of shape ``(m,)``.

    ``radius`` is the violation threshold ``R`` judged against (m, NaN when
    unjudged): Theorem A' under ``held_age``, ``r_s + r_o`` under ``fixed``;
    ``r_s`` is the radius of the certificate (or recomputation) in force;
    ``cert`` the index into :attr:`CertIndex.records` of the certificate in
    force (``-1`` if none).
    """

    own: IntpArray
    obs: IntpArray
    key: npt.NDArray[np.int64]
    e_norm: FloatArray
    radius: FloatArray
    r_s: FloatArray
    r_o: FloatArray
    cert: IntpArray
    judged: npt.NDArray[np.bool_]
    obs_send_ns: npt.NDArray[np.int64]
    """Send time of the obstacle estimate used (an older one under ownship-time alignment)."""

    def __len__(self) -> int:
        return int(self.own.size)

    @classmethod
    def empty(cls) -> PairEvaluation:
        i = np.zeros(0, dtype=np.intp)
        f = np.zeros(0)
        return cls(i, i, np.zeros(0, np.int64), f, f, f, f, i, np.zeros(0, dtype=bool), np.zeros(0, np.int64))


def possible_ownship(params: ParamTable, rows: IntpArray) -> npt.NDArray[np.bool_]:
    """A registered UAV, or an unregistered vehicle (it may be one)."""
    return np.asarray(params.is_uav[rows] | ~params.registered[rows])


def directed_pairs(pairs: IntpArray, params: ParamTable) -> tuple[IntpArray, IntpArray]:
    """Both directions of unordered pairs ``(m, 2)`` whose first member can be an ownship."""
    a, b = pairs[:, 0], pairs[:, 1]
    fwd = possible_ownship(params, a)
    rev = possible_ownship(params, b)
    own = np.r_[a[fwd], b[rev]].astype(np.intp)
    obs = np.r_[b[fwd], a[rev]].astype(np.intp)
    return own, obs


def evaluate_pairs(
    own: IntpArray,
    obs: IntpArray,
    *,
    pos: FloatArray,
    vel: FloatArray,
    params: ParamTable,
    certs: CertIndex,
    policy: RadiusPolicy,
    now_ns: int,
    n_rows: int,
    obs_pos: FloatArray | None = None,
    obs_vel: FloatArray | None = None,
    obs_send_ns: npt.NDArray[np.int64] | None = None,
    threshold: ThresholdMode = "fixed",
    send_ns: npt.NDArray[np.int64] | None = None,
    age_margin_s: float = 0.0,
) -> PairEvaluation:
    """``||e_o||`` and the violation threshold of each directed pair (``pos``/``vel`` indexed by track row).

    ``obs_pos``/``obs_vel`` (one row per pair) replace the obstacles' current
    estimates, e.g. by those held at the ownship estimate's send time.
    Under ``threshold="held_age"`` ``send_ns`` (per track row, ns) gives the
    ownship's send time, ``obs_send_ns`` (per pair) the obstacle's, and the
    ages are ``now_ns`` minus them plus ``age_margin_s``.
    """
    if own.size == 0:
        return PairEvaluation.empty()
    key = pair_key(own, obs)
    has_l = params.is_uav[own] & params.complete[own]
    inv_l = np.where(has_l, 1.0 / np.where(has_l, params.values["l"][own], 1.0), 0.0)
    p_j = pos[obs] if obs_pos is None else obs_pos
    v_j = vel[obs] if obs_vel is None else obs_vel
    e = (pos[own] - p_j) + (vel[own] - v_j) * inv_l[:, None]
    e_norm = np.sqrt(np.einsum("ij,ij->i", e, e))
    cert = certs.lookup(key, now_ns)
    nan = np.full(own.size, np.nan)
    held = threshold == "held_age"
    if policy == "certificate":
        judged = (cert >= 0) & has_l
        safe = np.where(judged, cert, 0)
        r_s = np.where(judged, certs.r_s[safe], np.nan) if certs.r_s.size else nan
        r_o = np.where(judged, certs.r_o[safe], np.nan) if certs.r_o.size else nan
        if held:
            if certs.S.size:
                S, b, b_o = certs.S[safe], certs.b[safe], certs.b_o[safe]
                v_m, v_o = certs.v_m[safe], certs.v_o[safe]
            else:
                S = b = b_o = v_m = v_o = nan
            known = np.isfinite(S) & np.isfinite(b) & np.isfinite(b_o) & np.isfinite(v_m) & np.isfinite(v_o)
            judged &= known
    else:
        judged = has_l & params.registered[obs] & params.complete[obs]
        r_s, r_o = nan.copy(), nan.copy()
        S, b, b_o, v_m, v_o = nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy()
        if judged.any():
            i, j = own[judged], obs[judged]
            radii = certify_pairs(params.fleet(n_rows), i, j)
            r_s[judged] = radii.result.r_s
            r_o[judged] = radii.r_o
            if held:
                S[judged] = separation_core(params.values["radius"][i], radii.r_o, radii.result.r_v)
                b[judged] = params.values["b"][i]
                b_o[judged] = params.values["b_o"][j]
                v_m[judged] = params.values["v_m"][i]
                v_o[judged] = radii.v_o
    o_send = tracks_send(send_ns, obs) if obs_send_ns is None else obs_send_ns
    if held:
        if send_ns is None:
            raise ValueError("threshold='held_age' needs the tracks' send times")
        a_own = (now_ns - send_ns[own]) * 1e-9 + age_margin_s
        a_obs = (now_ns - o_send) * 1e-9 + age_margin_s
        radius = np.where(judged, monitor_threshold(S, b, b_o, v_m, a_own, v_o, a_obs), np.nan)
    else:
        radius = r_s + r_o
    return PairEvaluation(
        own=own,
        obs=obs,
        key=key,
        e_norm=e_norm,
        radius=radius,
        r_s=r_s,
        r_o=r_o,
        cert=cert,
        judged=judged,
        obs_send_ns=o_send,
    )


def tracks_send(send_ns: npt.NDArray[np.int64] | None, obs: IntpArray) -> npt.NDArray[np.int64]:
    """Send time of each pair's obstacle estimate (0 where the caller gave none)."""
    return np.zeros(obs.size, np.int64) if send_ns is None else send_ns[obs]


def max_recomputed_core(params: ParamTable, rows: IntpArray) -> float:
    """An upper bound (m) on ``S + b + b_o`` of Theorem A' over every pair among ``rows`` under ``recompute``.

    ``S = sqrt((r_m + r_o)^2 + r_v^2)`` with ``r_v = (v_m + v_o) / l``: each
    input at its extreme over the complete registered vehicles, as
    :func:`max_recomputed_radius` does.
    """
    ok = rows[params.complete[rows]]
    uav = params.is_uav[ok]
    if not uav.any():
        return 0.0
    v = {name: params.values[name][ok] for name in ("radius", "v_m", "v_o", "l", "b", "b_o")}
    l_u, vm = v["l"][uav], float(v["v_m"][uav].max())
    vo = float(filtered_rate_bound(vm, l_u.max(), l_u.min()))
    vo = max(vo, float(v["v_o"][~uav].max())) if (~uav).any() else vo
    s = float(np.hypot(2 * float(v["radius"].max()), (vm + vo) / float(l_u.min())))
    return s + float(v["b"][uav].max()) + float(v["b_o"].max())


def recomputed_row_speed(params: ParamTable, rows: IntpArray) -> FloatArray:
    """Per row of ``rows``, a bound (m/s) on its ``v_m`` as ownship and on its ``v_o`` as obstacle under ``recompute``.

    A UAV obstacle's filtered rate seen with an ownship's ``l_own`` is at most
    ``v_m max(1, 2 l / l_min - 1)`` (:func:`utm.core.filtered_rate_bound`)
    with ``l_min`` the smallest ``l`` among the complete UAVs of ``rows``; a
    non-cooperative obstacle's is its declared ``v_o``.  Rows that cannot be
    judged get 0.
    """
    ok = params.complete[rows]
    uav = params.is_uav[rows] & ok
    out = np.zeros(rows.size)
    if uav.any():
        l = params.values["l"][rows]
        l_min = float(l[uav].min())
        vm = params.values["v_m"][rows]
        out[uav] = vm[uav] * np.maximum(1.0, 2.0 * l[uav] / l_min - 1.0)
    other = ok & ~params.is_uav[rows]
    out[other] = params.values["v_o"][rows][other]
    return out


def max_recomputed_radius(params: ParamTable, rows: IntpArray) -> float:
    """An upper bound (m) on ``r_s + r_o`` over every pair among ``rows`` under policy ``recompute``.

    ``r_s + r_o = sqrt((r_m + r_o)^2 + r_v^2) + r_e`` grows with every input
    but ``l``, so the bound takes each input's extreme over the complete
    registered vehicles (and the largest filtered rate bound of a UAV obstacle).
    """
    ok = rows[params.complete[rows]]
    if ok.size == 0:
        return 0.0
    v = {name: params.values[name][ok] for name in params.values}
    uav = params.is_uav[ok]
    radius = float(v["radius"].max())
    vo = float(v["v_o"][~uav].max()) if (~uav).any() else 0.0
    if uav.any():
        l_u = v["l"][uav]
        vo = max(vo, float(filtered_rate_bound(v["v_m"][uav].max(), l_u.max(), l_u.min())))
        vm = float(v["v_m"][uav].max())
        b = float(v["b"][uav].max())
        l_min = float(l_u.min())
    else:
        return 0.0
    theta = float(v["theta_m"].max())
    r_v = (vm + vo) / l_min
    r_e = theta * float(v["T_s"].max()) / (1 - theta) * vo + vo * float(v["tau_dm"].max()) + b + float(v["b_o"].max())
    return float(np.sqrt((2 * radius) ** 2 + r_v**2) + r_e)
