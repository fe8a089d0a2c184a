"""Collision-avoidance controller that satisfies Lemma 1, blended with goal seeking.

The paper leaves the controller open: any ``c`` with ``||c|| <= v_m`` that
satisfies Lemma 1 (eq. suffnece),

    min_{||x|| = R} x . c(t, x) >= R v_m,       R = r_s + r_o,

works with the safety radius.  With ``||c|| <= v_m`` Cauchy-Schwarz makes
that an equality: on the sphere the command must be exactly ``v_m x / ||x||``
(full-speed radial escape).  This module builds such a controller in the
style of Quan and Cai's distributed swarm controllers: a smooth switching
function of the estimated distance hands the command over from goal seeking
to escape across a band ``R <= d <= R + delta``.

For one obstacle, with ``x = e_o = xi_hat - xi_hat_o`` (eq. eo1),
``d = ||x||``, ``u = x / d``::

    w = s(d; R, R + delta)          (1 at d <= R, 0 at d >= R + delta, C^1 cubic)
    g = sat_{v_m}(k_p (goal - xi_hat))
    c = sat_{v_m}((1 - w) (g + 4 k_t v_m w t) + w v_m u)

with ``t = normalize(z x u)`` a horizontal tangent: the ``k_t`` term turns
the escape to the ownship's right (the rules of the air) so a head-on
encounter does not end in the deadlock of Section IV.C; it vanishes on the
sphere (``w = 1``) and outside the band (``w = 0``).  On the sphere ``c =
v_m u``, so Lemma 1 holds with equality; inside it (only after the
uncertainty bounds are exceeded) the command is the same escape.

Several obstacles k with weights ``w_k``::

    W = 1 - prod_k (1 - w_k)                 (overall avoidance weight)
    n = normalize(sum_k w_k u_k)             (combined escape direction)
    c = sat_{v_m}((1 - W) (g + 4 k_t v_m sum_k w_k t_k) + W v_m n)

which reduces to the one-obstacle law when only one obstacle is in its
band.  What is guaranteed (tests/sim_agents/test_controller.py checks each):

- ``||c|| <= v_m`` everywhere;
- Lemma 1 for obstacle k, exactly (``c = v_m u_k``), at every point of its
  sphere where every other obstacle j is outside its band
  (``d_j >= R_j + delta_j``);
- on k's sphere with others inside their bands, ``c = v_m n`` and
  ``u_k . c = v_m (1 + sum_j w_j u_k . u_j) / ||sum w u||``: the estimated
  distance to k still grows when ``1 + sum_j w_j u_k . u_j > 0`` — always with
  one other obstacle unless it sits exactly opposite on its own sphere.  No
  controller with ``||c|| <= v_m`` can do better where two spheres meet from
  opposite sides (the "surrounded" case of Fig. surround, the set F of
  Assumption 3').

The controller sees only what a vehicle has: its own estimate ``xi_hat``
and the obstacles' received estimates (the engine forms ``e_o``), never
ground truth.  Units: m, s, m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray, norm, saturate
from utm.errors import DomainError

__all__ = ["ControllerGains", "avoidance_weight", "command"]

_FALLBACK = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class ControllerGains:
    """Gains the paper does not give (every scenario file states its choice).

    Attributes
    ----------
    k_p : goal-seeking gain (1/s): the command is ``k_p (goal - xi_hat)``
        before saturation.
    band : width ``delta`` (m) of the switching band outside ``R = r_s + r_o``.
    k_t : strength of the keep-right tangential term, ``0 <= k_t``; 0 turns it off.
    """

    k_p: float = 1.0
    band: float = 10.0
    k_t: float = 0.25

    def __post_init__(self) -> None:
        for name in ("k_p", "band", "k_t"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise DomainError(name, f"must be finite and >= 0, got {value!r}")
        if self.band <= 0:
            raise DomainError("band", f"must be > 0, got {self.band!r}")


def avoidance_weight(d: FloatArray, R: FloatArray, band: FloatArray | float) -> FloatArray:
    """Switching function ``s(d; R, R + band)``: 1 for ``d <= R``, 0 for ``d >= R + band``.

    Between, the C^1 cubic ``1 - 3 tau^2 + 2 tau^3`` with ``tau = (d - R) / band``
    (the smooth saturation used in Quan and Cai's swarm controllers).
    """
    tau = np.clip((d - R) / band, 0.0, 1.0)
    return np.asarray(1.0 - tau * tau * (3.0 - 2.0 * tau), dtype=np.float64)


def _unit(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    length = norm(x)
    safe = length > 0
    u = np.empty_like(x)
    np.divide(x, length[:, None], out=u, where=safe[:, None])
    u[~safe] = _FALLBACK  # coincident estimates: any fixed direction is a valid escape
    return u, length


def command(
    xi_hat: FloatArray,
    goal: FloatArray,
    v_m: FloatArray,
    own: npt.NDArray[np.intp],
    e_o: FloatArray,
    R: FloatArray,
    gains: ControllerGains,
) -> FloatArray:
    """Velocity commands of ``n`` vehicles from their estimates (see the module docstring).

    Parameters
    ----------
    xi_hat : (n, 3) each vehicle's estimate of its own filtered position (m).
    goal : (n, 3) goal positions (m).
    v_m : (n,) speed bounds (m/s).
    own : (m,) for each considered directed pair, the index of its ownship.
    e_o : (m, 3) ``xi_hat[own] - xi_hat_o`` with the obstacle's *received*
        estimate (eq. eo1), m.
    R : (m,) ``r_s + r_o`` of each pair (m).
    gains : :class:`ControllerGains`.

    Returns
    -------
    (n, 3) commands with ``||v_c|| <= v_m``.
    """
    n = xi_hat.shape[0]
    g = saturate(gains.k_p * (goal - xi_hat), v_m)
    if own.size == 0:
        return g
    u, d = _unit(e_o)
    w = avoidance_weight(d, R, gains.band)
    keep = np.ones(n)
    np.multiply.at(keep, own, 1.0 - w)  # prod_k (1 - w_k) = 1 - W
    E = np.zeros((n, 3))
    np.add.at(E, own, w[:, None] * u)
    # t = normalize(z x u) = (-u_n, u_e, 0) / ||.||: the ownship's right when it faces the obstacle.
    t = np.zeros_like(u)
    t[:, 0], t[:, 1] = -u[:, 1], u[:, 0]
    t_norm = norm(t)
    flat = t_norm > 1e-12
    np.divide(t, t_norm[:, None], out=t, where=flat[:, None])
    t[~flat] = 0.0  # vertical encounter: no horizontal tangent
    T = np.zeros((n, 3))
    np.add.at(T, own, w[:, None] * t)
    n_dir, e_norm = _unit(E)
    n_dir[e_norm == 0] = 0.0  # no obstacle in band, or exactly balanced escapes
    W = 1.0 - keep
    v_m_col = np.asarray(v_m, dtype=np.float64)[:, None]
    c = keep[:, None] * (g + 4.0 * gains.k_t * v_m_col * T) + W[:, None] * v_m_col * n_dir
    return saturate(c, v_m)
