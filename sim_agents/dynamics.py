"""The paper's VTOL model, integrated exactly under a zero-order hold.

Eq. (positionmodel_ab_con_i): ``p' = v``, ``v' = -l (v - v_c)`` with
``||v_c|| <= v_m`` (eq. limit).  With ``v_c`` held constant over a step
``h`` the solution is closed-form (no Euler error)::

    v(t+h) = v_c + (v - v_c) e^{-l h}
    p(t+h) = p + v_c h + (v - v_c) (1 - e^{-l h}) / l

so the filtered position ``xi = p + v / l`` (eq. FilteredPosition) moves by
exactly ``v_c h``: ``xi' = v_c`` (eq. omodel) holds to rounding.

Shapes: ``p``, ``v``, ``v_c`` are ``(n, 3)`` in metres and m/s (ENU); ``l``
and ``v_m`` are ``(n,)`` in 1/s and m/s.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["FloatArray", "filtered_position", "norm", "propagate", "saturate"]

FloatArray = npt.NDArray[np.float64]


def norm(x: FloatArray) -> FloatArray:
    """Euclidean norm of each row of ``x`` (n, 3) -> (n,); cheaper than ``np.linalg.norm`` on small arrays."""
    return np.asarray(np.sqrt(np.einsum("ij,ij->i", x, x)), dtype=np.float64)


def saturate(v_c: FloatArray, v_m: FloatArray) -> FloatArray:
    """Scale each row of ``v_c`` (n, 3) down to norm ``v_m`` (n,) if it is longer (direction kept).

    This is the saturation of eq. (limit): the result satisfies ``||v_c|| <= v_m``
    row by row, and rows already inside the ball are returned unchanged.
    """
    length = norm(v_c)
    v_m = np.broadcast_to(np.asarray(v_m, dtype=np.float64), length.shape)
    over = length > v_m
    scale = np.ones_like(length)
    np.divide(v_m, length, out=scale, where=over)
    return v_c * scale[:, None]


def propagate(p: FloatArray, v: FloatArray, v_c: FloatArray, l: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """Exact ZOH step of eq. (positionmodel_ab_con_i) over ``h`` seconds.

    Parameters
    ----------
    p, v : (n, 3) position (m) and velocity (m/s) at ``t``.
    v_c : (n, 3) velocity command (m/s), held constant on ``[t, t + h)``;
        the caller saturates it (:func:`saturate`).
    l : (n,) maneuver constants (1/s), ``> 0``.
    h : step (s), ``> 0``.

    Returns
    -------
    ``(p, v)`` at ``t + h``.  ``(1 - e^{-l h}) / l`` is computed with
    ``expm1`` so small ``l h`` loses no digits.
    """
    l_ = np.asarray(l, dtype=np.float64)[:, None]
    decay = np.exp(-l_ * h)
    gain = -np.expm1(-l_ * h) / l_  # (1 - e^{-l h}) / l
    dv = v - v_c
    return p + v_c * h + dv * gain, v_c + dv * decay


def filtered_position(p: FloatArray, v: FloatArray, l: FloatArray) -> FloatArray:
    """Filtered position ``xi = p + v / l`` (eq. FilteredPosition), (n, 3) in metres.

    ``l`` is (n,) — pass the *ownship's* ``l`` when forming an obstacle's
    filtered position as that ownship sees it (DESIGN.md §1).
    """
    return p + v / np.asarray(l, dtype=np.float64)[..., None]
