"""Evaluation of directed pairs: ``||e_o||`` against ``r_s + r_o``, vectorised over candidates.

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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.core import certify_pairs, filtered_rate_bound
from utm.monitor.config import RadiusPolicy
from utm.monitor.snapshot import CertIndex, ParamTable, pair_key

__all__ = ["PairEvaluation", "directed_pairs", "evaluate_pairs", "max_recomputed_radius"]

FloatArray = npt.NDArray[np.float64]
IntpArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class PairEvaluation:
    """Directed pairs ``own[k] <- obs[k]`` (track rows), arrays of shape ``(m,)``.

    ``radius`` is ``r_s + r_o`` (m, NaN when unjudged); ``cert`` the index
    into :attr:`CertIndex.records` of the certificate in force (``-1`` if none).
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
) -> PairEvaluation:
    """``||e_o||`` and the applicable radius of each directed pair (``pos``/``vel`` indexed by track row).

    ``obs_pos``/``obs_vel`` (one row per pair) replace the obstacles' current
    estimates, e.g. by those held at the ownship estimate's send time.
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
    if policy == "certificate":
        judged = (cert >= 0) & has_l
        safe = np.where(judged, cert, 0)
        r_s = np.where(judged, certs.r_s[safe], np.nan) if certs.r_s.size else nan
        r_o = np.where(judged, certs.r_o[safe], np.nan) if certs.r_o.size else nan
    else:
        judged = has_l & params.registered[obs] & params.complete[obs]
        r_s, r_o = nan.copy(), nan.copy()
        if judged.any():
            radii = certify_pairs(params.fleet(n_rows), own[judged], obs[judged])
            r_s[judged] = radii.result.r_s
            r_o[judged] = radii.r_o
    return PairEvaluation(
        own=own,
        obs=obs,
        key=key,
        e_norm=e_norm,
        radius=r_s + r_o,
        r_s=r_s,
        r_o=r_o,
        cert=cert,
        judged=judged,
        obs_send_ns=np.zeros(own.size, np.int64) if obs_send_ns is None else obs_send_ns,
    )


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
