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

Under the held-age threshold a pair's ``D`` grows with the ages of its two
broadcasts: ``D_ab <= D + w_a + w_b`` with a per-vehicle reach ``w_k`` (m)
(speed bound times age), while the uncertified proximity ``P`` does not
grow.  :func:`candidate_pairs` with ``extra = w`` and ``floor_m = P`` finds
every pair with ``||q_a - q_b|| < max(P, D + w_a + w_b)``: one fixed-radius query
at ``max(P, D + 2 w_thr)`` (``w_thr`` the 99th percentile of ``w``) finds all pairs
of two vehicles at or below ``w_thr``, and a ball query per vehicle above it
(a few stale tracks) finds the rest.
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


_FEW = 0.99
"""Quantile of the per-vehicle reach that the fixed-radius query covers; the vehicles above it get ball queries."""


def candidate_pairs(
    points: FloatArray, radius_m: float, extra: FloatArray | None = None, floor_m: float = 0.0
) -> npt.NDArray[np.intp]:
    """Unordered pairs ``(a, b)``, ``a < b``, of rows of ``points`` closer than
    ``max(floor_m, radius_m + extra[a] + extra[b])``.

    Shape ``(m, 2)``; ``extra`` (m, ``>= 0``, one per point) defaults to 0.
    Pairs a little farther apart may be returned too (the caller judges
    them and finds them clear).  Uses
    :meth:`scipy.spatial.cKDTree.query_pairs` (``O(n log n + m)``).
    """
    n = points.shape[0]
    empty = np.zeros((0, 2), dtype=np.intp)
    if n < 2:
        return empty
    if extra is None or extra.size == 0 or not extra.any():
        r = max(radius_m, floor_m)
        if r <= 0:
            return empty
        tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
        return np.asarray(tree.query_pairs(r, output_type="ndarray"), dtype=np.intp).reshape(-1, 2)
    w_thr = float(np.quantile(extra, _FEW)) if n > 100 else float(extra.max())
    base = max(floor_m, radius_m + 2.0 * w_thr)
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    pairs = empty
    if base > 0:
        pairs = np.asarray(tree.query_pairs(base, output_type="ndarray"), dtype=np.intp).reshape(-1, 2)
    far = np.flatnonzero(extra > w_thr)
    if far.size == 0:
        return pairs
    w_max = float(extra.max())
    hits = tree.query_ball_point(points[far], radius_m + extra[far] + w_max, return_sorted=False)
    counts = np.fromiter((len(h) for h in hits), dtype=np.intp, count=far.size)
    if counts.sum() == 0:
        return pairs
    a = np.repeat(far, counts)
    b = np.concatenate([np.asarray(h, dtype=np.intp) for h in hits if h])
    d = np.linalg.norm(points[a] - points[b], axis=1)
    # new pairs only: not itself, within its own reach, not already found by the fixed-radius query
    keep = (a != b) & (d < np.maximum(floor_m, radius_m + extra[a] + extra[b])) & (d >= base)
    lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    more = np.unique(np.column_stack([lo, hi]), axis=0) if lo.size else empty
    return np.concatenate([pairs, more]).astype(np.intp) if more.size else pairs
