"""Domain checks shared by the radius formulas.

Every check accepts a float or an array and raises
:class:`utm.errors.DomainError` naming the field (and, for arrays, the
first offending index) instead of letting NaN or infinity through.

A check answers a value inside its interval with two reductions (the smallest
and the largest element, each compared once: NaN fails both comparisons), and
only a value that fails them takes the element-wise path that names the first
offender.  A ``/v1/radius`` batch runs about forty checks on tiny arrays, where
numpy's per-call cost is all there is: the element-wise path was most of it
(``bench/bench_api.py``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from utm.errors import DomainError

__all__ = ["FloatArray", "as_array", "check_finite", "check_nonnegative", "check_positive", "check_unit_interval"]

FloatArray = npt.NDArray[np.float64]

_INF = float("inf")
_smallest = np.minimum.reduce
_largest = np.maximum.reduce


def _float64(field: str, value: npt.ArrayLike) -> FloatArray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DomainError(field, f"not a number ({exc})") from None


def _within(arr: FloatArray, low: float, high: float, *, low_open: bool, high_open: bool) -> bool:
    """Whether every element is in the interval (an empty array is); ``False`` for NaN."""
    lo = _smallest(arr, axis=None, initial=_INF)
    hi = _largest(arr, axis=None, initial=-_INF)
    return bool((lo > low if low_open else lo >= low) and (hi < high if high_open else hi <= high))


def as_array(field: str, value: npt.ArrayLike) -> FloatArray:
    """Convert ``value`` to a float64 array, refusing what is not a finite number."""
    arr = _float64(field, value)
    if _within(arr, -_INF, _INF, low_open=True, high_open=True):
        return arr
    return check_finite(field, arr)


def _where(arr: FloatArray, bad: npt.NDArray[np.bool_]) -> str:
    if arr.ndim == 0:
        return f"got {float(arr)!r}"
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    return f"got {float(arr[idx])!r} at index {idx[0] if len(idx) == 1 else idx}"


def check_finite(field: str, arr: FloatArray) -> FloatArray:
    """Refuse NaN and +/-inf."""
    bad = ~np.isfinite(arr)
    if bad.any():
        raise DomainError(field, f"must be finite, {_where(arr, bad)}")
    return arr


def check_nonnegative(field: str, value: npt.ArrayLike) -> FloatArray:
    """A bound: finite and ``>= 0``."""
    arr = _float64(field, value)
    if _within(arr, 0.0, _INF, low_open=False, high_open=True):
        return arr
    check_finite(field, arr)
    bad = arr < 0
    if bad.any():
        raise DomainError(field, f"must be >= 0, {_where(arr, bad)}")
    return arr


def check_positive(field: str, value: npt.ArrayLike) -> FloatArray:
    """A strictly positive quantity (``l``, ``T_s``): finite and ``> 0``."""
    arr = _float64(field, value)
    if _within(arr, 0.0, _INF, low_open=True, high_open=True):
        return arr
    check_finite(field, arr)
    bad = arr <= 0
    if bad.any():
        raise DomainError(field, f"must be > 0, {_where(arr, bad)}")
    return arr


def check_unit_interval(field: str, value: npt.ArrayLike) -> FloatArray:
    """A loss probability bound: ``0 <= theta_m < 1`` (``theta_m -> 1`` makes ``r_e`` unbounded)."""
    arr = _float64(field, value)
    if _within(arr, 0.0, 1.0, low_open=False, high_open=True):
        return arr
    check_finite(field, arr)
    bad = (arr < 0) | (arr >= 1)
    if bad.any():
        raise DomainError(field, f"must be in [0, 1), {_where(arr, bad)}")
    return arr
