"""Certified radii of a scenario's directed pairs, from :mod:`utm.core`, never hard-coded.

The formula is the scenario's ``radius_formula``: formula 1 (the paper's
Theorem 2, :func:`utm.core.certify`) or formula 2 (:func:`utm.core.certify_held_age`
with ``n_max`` from :func:`utm.core.n_max_for_risk` on the obstacle's declared
``theta_m``, ``T_s`` and the scenario's ``risk_per_hour``), as the registry
certifies them.

For ownship ``i`` against obstacle ``j`` the inputs are ``i``'s own
``r_m, l, v_m, b, v_b`` and ``j``'s ``r_o``, broadcast noise
``b_o = b_j, v_bo = v_b,j`` and declared link ``T_s, tau_dm, theta_m``.
``v_o`` is ``j``'s declared bound if it has one; else ``||v0||`` for a
constant-velocity obstacle (its ``||xi_o'||`` exactly) and, for a controlled
vehicle, :func:`utm.core.filtered_rate_bound` with ``l_j`` and ``l_i`` (the
ownship builds ``xi_o`` with its own ``l``).

Small scenarios get the full ``n x n`` table once; large swarms look radii
up per candidate pair (the same vectorised core call).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray
from sim_agents.spec import ScenarioSpec
from utm.core import FORMULA2_NAME, RadiusInputs, certify, certify_held_age, filtered_rate_bound, n_max_for_risk
from utm.errors import DomainError

__all__ = ["DENSE_MAX", "FleetArrays", "RadiusTable"]

DENSE_MAX = 2000
"""Largest fleet for which the whole ``n x n`` radius table is precomputed."""

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class FleetArrays:
    """Per-vehicle parameters of a scenario as ``(n,)`` arrays (SI units)."""

    is_uav: BoolArray
    controlled: BoolArray
    radius: FloatArray
    l: FloatArray
    v_m: FloatArray
    v_o_declared: FloatArray  # NaN where not declared
    speed0: FloatArray
    b: FloatArray
    v_b: FloatArray
    T_s: FloatArray
    tau_dm: FloatArray
    theta_m: FloatArray
    avoid_uav: BoolArray
    avoid_obstacle: BoolArray

    @staticmethod
    def from_spec(spec: ScenarioSpec) -> FleetArrays:
        vs = spec.vehicles

        def col(values: list[float]) -> FloatArray:
            return np.asarray(values, dtype=np.float64)

        return FleetArrays(
            is_uav=np.array([v.kind == "uav" for v in vs]),
            controlled=np.array([v.motion == "controlled" for v in vs]),
            radius=col([v.radius for v in vs]),
            l=col([v.l for v in vs]),
            v_m=col([v.v_m for v in vs]),
            v_o_declared=col([np.nan if v.v_o is None else v.v_o for v in vs]),
            speed0=col([float(np.linalg.norm(v.v0)) for v in vs]),
            b=col([v.noise.b for v in vs]),
            v_b=col([v.noise.v_b for v in vs]),
            T_s=col([v.link.T_s for v in vs]),
            tau_dm=col([v.link.declared_tau_dm for v in vs]),
            theta_m=col([v.link.declared_theta_m for v in vs]),
            avoid_uav=np.array([v.motion == "controlled" and v.avoids in ("all", "uav") for v in vs]),
            avoid_obstacle=np.array([v.motion == "controlled" and v.avoids in ("all", "obstacle") for v in vs]),
        )

    def avoids(self, own: npt.NDArray[np.intp], obs: npt.NDArray[np.intp]) -> BoolArray:
        """Does ownship ``own[k]``'s controller avoid ``obs[k]``?"""
        return np.asarray((own != obs) & np.where(self.is_uav[obs], self.avoid_uav[own], self.avoid_obstacle[own]))

    def v_o(self, own: npt.NDArray[np.intp], obs: npt.NDArray[np.intp]) -> FloatArray:
        """Bound on ``||xi_o'||`` of ``obs[k]`` as ownship ``own[k]`` builds it (m/s)."""
        ctrl = self.controlled[obs]
        rate = filtered_rate_bound(np.where(ctrl, self.v_m[obs], 0.0), self.l[obs], self.l[own])
        derived = np.where(ctrl, rate, self.speed0[obs])
        declared = self.v_o_declared[obs]
        return np.asarray(np.where(np.isnan(declared), derived, declared), dtype=np.float64)

    def inputs(self, own: npt.NDArray[np.intp], obs: npt.NDArray[np.intp]) -> RadiusInputs:
        """Theorem 2 inputs of the directed pairs ``own[k] <- obs[k]``."""
        return RadiusInputs(
            r_m=self.radius[own],
            l=self.l[own],
            v_m=self.v_m[own],
            b=self.b[own],
            v_b=self.v_b[own],
            r_o=self.radius[obs],
            v_o=self.v_o(own, obs),
            b_o=self.b[obs],
            v_bo=self.v_b[obs],
            T_s=self.T_s[obs],
            tau_dm=self.tau_dm[obs],
            theta_m=self.theta_m[obs],
        )


def n_max_of(theta_m: FloatArray, T_s: FloatArray, risk_per_hour: float) -> FloatArray:
    """Formula 2's ``n_max`` per link, one :func:`utm.core.n_max_for_risk` call per distinct ``(theta_m, T_s)``."""
    theta = np.asarray(theta_m, dtype=np.float64)
    period = np.asarray(T_s, dtype=np.float64)
    links = np.stack([theta.ravel(), period.ravel()], axis=1)
    distinct, back = np.unique(links, axis=0, return_inverse=True)
    n = np.array([n_max_for_risk(float(t), float(T), risk_per_hour)[0] for t, T in distinct], dtype=np.float64)
    return np.asarray(n[back.ravel()].reshape(theta.shape), dtype=np.float64)


class RadiusTable:
    """``r_s`` of directed pairs under the scenario's radius policy and formula (see ``ScenarioSpec``)."""

    def __init__(self, spec: ScenarioSpec, fleet: FleetArrays | None = None) -> None:
        self.fleet = FleetArrays.from_spec(spec) if fleet is None else fleet
        self.policy = spec.radius_policy
        self.formula = spec.radius_formula
        self.risk_per_hour = spec.risk_per_hour
        n = self.fleet.l.shape[0]
        self.n = n
        self._dense: FloatArray | None = None
        if n <= DENSE_MAX:
            own_grid, obs_grid = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            own, obs = own_grid.ravel(), obs_grid.ravel()
            off = own != obs
            r_s = np.full(n * n, np.nan)
            r_s[off] = self._certify(self.fleet.inputs(own[off], obs[off]))
            table = r_s.reshape(n, n)
            if self.policy == "uniform":
                mask = self.fleet.avoids(own, obs).reshape(n, n)
                per_own = np.where(mask, table, -np.inf).max(axis=1)
                has = np.isfinite(per_own)
                table = np.where(
                    has[:, None] & (np.arange(n)[None, :] != np.arange(n)[:, None]), per_own[:, None], table
                )
            self._dense = table
        elif self.policy == "uniform":
            raise DomainError(
                "radius_policy", f"'uniform' needs the dense table; use 'pair' above {DENSE_MAX} vehicles"
            )

    def r_s(self, own: npt.NDArray[np.intp], obs: npt.NDArray[np.intp]) -> FloatArray:
        """Safety radius ``r_s(own[k] <- obs[k])`` (m)."""
        if self._dense is not None:
            return np.asarray(self._dense[own, obs], dtype=np.float64)
        return self._certify(self.fleet.inputs(own, obs))

    def _certify(self, inputs: RadiusInputs) -> FloatArray:
        if self.formula == FORMULA2_NAME:
            n = n_max_of(np.asarray(inputs.theta_m), np.asarray(inputs.T_s), self.risk_per_hour)
            return np.asarray(certify_held_age(inputs, n).r_s, dtype=np.float64)
        return np.asarray(certify(inputs).r_s, dtype=np.float64)

    def r_s_plus_r_o(self, own: npt.NDArray[np.intp], obs: npt.NDArray[np.intp]) -> FloatArray:
        """``r_s + r_o``: what ``||e_o||`` must stay above (m)."""
        return self.r_s(own, obs) + self.fleet.radius[obs]

    def r_m_plus_r_o(self, own: npt.NDArray[np.intp], obs: npt.NDArray[np.intp]) -> FloatArray:
        """``r_m + r_o``: what the true distance must stay above (m)."""
        return np.asarray(self.fleet.radius[own] + self.fleet.radius[obs], dtype=np.float64)

    def max_r_s_plus_r_o(self) -> float:
        """Largest ``r_s + r_o`` over all pairs (m), for candidate search radii."""
        if self._dense is not None:
            finite = self._dense[np.isfinite(self._dense)]
            return float(finite.max(initial=0.0) + self.fleet.radius.max(initial=0.0))
        # Large fleet: the bound with every vehicle's worst parameters, per field.
        f = self.fleet
        worst = RadiusInputs(
            r_m=f.radius.max(),
            l=f.l.min(),
            v_m=f.v_m.max(),
            b=f.b.max(),
            v_b=f.v_b.max(),
            r_o=f.radius.max(),
            v_o=float(
                np.nanmax(
                    np.concatenate([f.v_o_declared, f.speed0, f.v_m * np.maximum(1, 2 * f.l.max() / f.l.min() - 1)])
                )
            ),
            b_o=f.b.max(),
            v_bo=f.v_b.max(),
            T_s=f.T_s.max(),
            tau_dm=f.tau_dm.max(),
            theta_m=f.theta_m.max(),
        )
        if self.formula == FORMULA2_NAME:
            # the longest age bound of any link, then the worst of every other input
            n = n_max_of(f.theta_m, f.T_s, self.risk_per_hour)
            a_max = f.tau_dm + (n + 1.0) * f.T_s
            longest = int(np.argmax(a_max))
            worst_link = RadiusInputs(**{**vars(worst), "T_s": f.T_s[longest], "tau_dm": f.tau_dm[longest]})
            return float(certify_held_age(worst_link, n[longest]).r_s) + float(f.radius.max())
        return float(certify(worst).r_s) + float(f.radius.max())
