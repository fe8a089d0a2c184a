"""Candidate pairs from a k-d tree over filtered positions: never all N^2 pairs.

Each vehicle ``k`` gets one tree point ``q_k = p_k + v_k / l_k`` built with
its **own** maneuver constant (``l_k = inf``, i.e. ``q_k = p_k``, for
vehicles without one: non-cooperative obstacles and unregistered vehicles).
For ownship ``i`` and obstacle ``j`` the monitor needs
``e_o = xi_hat_i - xi_hat_j`` with both filtered positions built with
``l_i``; ``q_i`` is exactly ``xi_hat_i`` and
``xi_hat_j = q_j + v_j (1 / l_i - 1 / l_j)``, so

    ||e_o|| >= ||q_i - q_j|| - ||v_j|| |1 / l_i - 1 / l_j|.

Querying every pair with ``||q_i - q_j|| < D + s_max * delta``, where ``D``
is the largest threshold in force, ``s_max`` the largest speed and
``delta = max |1/l_i - 1/l_j|`` over ownships ``i`` and all ``j``, therefore
finds every pair with ``||e_o|| < D`` in either direction.  With one ``l``
for the whole fleet ``delta = 0`` and the query is exact.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

__all__ = ["candidate_pairs", "inverse_l", "query_radius", "tree_points"]

FloatArray = npt.NDArray[np.float64]


def inverse_l(l: FloatArray, has_l: npt.NDArray[np.bool_]) -> FloatArray:
    """``1 / l`` where a vehicle has a maneuver constant, 0 elsewhere (filtered position = position)."""
    return np.where(has_l, 1.0 / np.where(has_l, l, 1.0), 0.0)


def tree_points(pos: FloatArray, vel: FloatArray, inv_l: FloatArray) -> FloatArray:
    """``q = p + v / l`` per vehicle, shape ``(n, 3)`` (m)."""
    return pos + vel * inv_l[:, None]


def query_radius(max_threshold_m: float, speed: FloatArray, inv_l: FloatArray, ownship: npt.NDArray[np.bool_]) -> float:
    """Search radius (m) that cannot miss a pair closer than ``max_threshold_m`` in ``||e_o||``."""
    if speed.size == 0:
        return max_threshold_m
    s_max = float(speed.max())
    if ownship.any():
        own = inv_l[ownship]
        delta = max(float(own.max() - inv_l.min()), float(inv_l.max() - own.min()))
    else:
        delta = 0.0
    return max_threshold_m + s_max * delta


def candidate_pairs(points: FloatArray, radius_m: float) -> npt.NDArray[np.intp]:
    """Unordered pairs ``(a, b)``, ``a < b``, of rows of ``points`` closer than ``radius_m``; shape ``(m, 2)``.

    Uses :meth:`scipy.spatial.cKDTree.query_pairs` (``O(n log n + m)``).
    """
    if points.shape[0] < 2 or radius_m <= 0:
        return np.zeros((0, 2), dtype=np.intp)
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(radius_m, output_type="ndarray")
    return np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
