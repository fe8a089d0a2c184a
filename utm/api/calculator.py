"""Coalescing of concurrent ``/v1/radius`` requests into one vectorised :func:`utm.core.certify` call.

The core is vectorised: one call on arrays costs about what one call on
scalars costs (tens of microseconds of checks), so requests that arrive in
the same event-loop turn are certified together.  A request waits at most
until the end of the current loop turn; nothing is delayed by a timer.  The
core's own tests show the vectorised call equals the scalar call pair by pair,
bit for bit, so a batched answer is the answer.

If the batch raises a domain error (one request's inputs outside the domain),
each request is recomputed alone so that only the offending one gets the error.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, fields

import numpy as np

from utm.core import RadiusInputs, certify
from utm.errors import UtmError

__all__ = ["BatchedCalculator", "PairResult"]

logger = logging.getLogger(__name__)

_FIELDS = tuple(f.name for f in fields(RadiusInputs))


@dataclass(frozen=True, slots=True)
class PairResult:
    """Theorem 2 for one directed pair, as Python floats (m, m/s)."""

    r_v: float
    r_e: float
    r_s: float
    r_s_plus_r_o: float
    condition_iii: bool
    speed_margin: float


def _certify_rows(rows: np.ndarray) -> list[PairResult]:
    """Certify ``rows`` (shape ``(n, 12)``, columns in :class:`RadiusInputs` order)."""
    inputs = RadiusInputs(**{name: rows[:, k] for k, name in enumerate(_FIELDS)})
    with np.errstate(over="ignore", invalid="ignore"):  # the route refuses non-finite results itself
        res = certify(inputs)
    cols = (res.r_v, res.r_e, res.r_s, res.r_s_plus_r_o, res.condition_iii, res.speed_margin)
    return [
        PairResult(r_v=a, r_e=b, r_s=c, r_s_plus_r_o=d, condition_iii=bool(e), speed_margin=f)
        for a, b, c, d, e, f in zip(*(np.asarray(c).tolist() for c in cols), strict=True)
    ]


class BatchedCalculator:
    """``await calculator.certify(inputs)`` from many requests; one core call per loop turn.

    Create it inside the running event loop (the app's lifespan).
    """

    def __init__(self, max_batch: int = 512) -> None:
        self.max_batch = max_batch
        self.batches = 0
        """Core calls made so far (for tests and metrics)."""
        self._pending: list[tuple[tuple[float, ...], asyncio.Future[PairResult]]] = []
        self._scheduled = False

    async def certify(self, inputs: RadiusInputs) -> PairResult:
        """Theorem 2 for scalar ``inputs``; raises what :func:`utm.core.certify` would raise for them."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[PairResult] = loop.create_future()
        self._pending.append((tuple(float(getattr(inputs, name)) for name in _FIELDS), future))
        if len(self._pending) >= self.max_batch:
            self._flush()
        elif not self._scheduled:
            self._scheduled = True
            loop.call_soon(self._flush)
        return await future

    def _flush(self) -> None:
        self._scheduled = False
        batch, self._pending = self._pending, []
        batch = [(row, fut) for row, fut in batch if not fut.done()]  # cancelled requests drop out
        if not batch:
            return
        self.batches += 1
        rows = np.asarray([row for row, _ in batch], dtype=np.float64)
        try:
            results = _certify_rows(rows)
        except UtmError:
            self._one_by_one(batch)
            return
        except Exception as exc:  # a bug: every waiting request must hear of it, not hang
            logger.exception("radius batch of %d failed", len(batch))
            for _, fut in batch:
                fut.set_exception(exc)
            return
        for (_, fut), result in zip(batch, results, strict=True):
            fut.set_result(result)

    def _one_by_one(self, batch: list[tuple[tuple[float, ...], asyncio.Future[PairResult]]]) -> None:
        for row, fut in batch:
            try:
                (result,) = _certify_rows(np.asarray([row], dtype=np.float64))
            except Exception as exc:
                fut.set_exception(exc)
            else:
                fut.set_result(result)
