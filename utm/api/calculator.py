"""Coalescing of concurrent ``/v1/radius`` requests into one vectorised core call per formula choice.

The core is vectorised: one call on arrays costs about what one call on
scalars costs (tens of microseconds of checks), so requests that arrive in
the same event-loop turn are certified together.  A request waits at most
until the end of the current loop turn; nothing is delayed by a timer.  The
core's own tests show the vectorised call equals the scalar call pair by pair,
bit for bit, so a batched answer is the answer.

Requests are grouped by :class:`~utm.registry.radius_policy.FormulaChoice`
(formula 2 with the default risk, for most) and each group goes through
:func:`utm.registry.radius_policy.policy_radii`, the function stored
certificates use.  If a group raises a domain error (one request's inputs
outside the domain), each of its requests is recomputed alone so that only
the offending one gets the error.
"""

from __future__ import annotations

import asyncio
import logging
import operator
from dataclasses import fields
from typing import NamedTuple

import numpy as np

from utm.core import RadiusInputs
from utm.errors import UtmError
from utm.registry.radius_policy import DEFAULT_CHOICE, FormulaChoice, policy_radii

__all__ = ["BatchedCalculator", "PairResult"]

logger = logging.getLogger(__name__)

_FIELDS = tuple(f.name for f in fields(RadiusInputs))
_ROW = operator.attrgetter(*_FIELDS)  # one C call for the 12 inputs, in column order

_Pending = tuple[tuple[float, ...], FormulaChoice, "asyncio.Future[PairResult]"]


class PairResult(NamedTuple):
    """The radius of one directed pair, as Python values (m, m/s, s); the last three are formula 2's only.

    A named tuple, not a frozen dataclass: one is built per request, and a frozen dataclass sets each of its
    nine fields through ``object.__setattr__``.
    """

    r_v: float
    r_e: float
    r_s: float
    r_s_plus_r_o: float
    condition_iii: bool
    speed_margin: float
    n_max: int | None = None
    age_bound: float | None = None
    run_probability: float | None = None


def _certify_rows(rows: np.ndarray, choice: FormulaChoice) -> list[PairResult]:
    """Certify ``rows`` (shape ``(n, 12)``, columns in :class:`RadiusInputs` order) under ``choice``."""
    inputs = RadiusInputs(**{name: rows[:, k] for k, name in enumerate(_FIELDS)})
    with np.errstate(over="ignore", invalid="ignore"):  # the route refuses non-finite results itself
        res = policy_radii(inputs, choice)
    cols = [res.r_v, res.r_e, res.r_s, res.r_s_plus_r_o, np.asarray(res.condition_iii, dtype=bool), res.speed_margin]
    lists = [np.asarray(c).tolist() for c in cols]
    n = len(lists[0])
    held = [
        [None] * n if c is None else np.asarray(c).tolist() for c in (res.n_max, res.age_bound, res.run_probability)
    ]
    return list(map(PairResult._make, zip(*lists, *held, strict=True)))


class BatchedCalculator:
    """``await calculator.certify(inputs)`` from many requests; one core call per loop turn.

    Create it inside the running event loop (the app's lifespan).
    """

    def __init__(self, max_batch: int = 512) -> None:
        self.max_batch = max_batch
        self.batches = 0
        """Core calls made so far (for tests and metrics)."""
        self._pending: list[_Pending] = []
        self._scheduled = False

    async def certify(self, inputs: RadiusInputs, choice: FormulaChoice = DEFAULT_CHOICE) -> PairResult:
        """The radius of scalar ``inputs`` under ``choice``; raises what :func:`policy_radii` would raise for them."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[PairResult] = loop.create_future()
        self._pending.append((tuple(map(float, _ROW(inputs))), choice, future))
        if len(self._pending) >= self.max_batch:
            self._flush()
        elif not self._scheduled:
            self._scheduled = True
            loop.call_soon(self._flush)
        return await future

    def _flush(self) -> None:
        self._scheduled = False
        pending, self._pending = self._pending, []
        groups: dict[FormulaChoice, list[tuple[tuple[float, ...], asyncio.Future[PairResult]]]] = {}
        for row, choice, fut in pending:
            if not fut.done():  # cancelled requests drop out
                groups.setdefault(choice, []).append((row, fut))
        for choice, batch in groups.items():
            self._run(batch, choice)

    def _run(self, batch: list[tuple[tuple[float, ...], asyncio.Future[PairResult]]], choice: FormulaChoice) -> None:
        self.batches += 1
        rows = np.asarray([row for row, _ in batch], dtype=np.float64)
        try:
            results = _certify_rows(rows, choice)
        except UtmError:
            self._one_by_one(batch, choice)
            return
        except Exception as exc:  # a bug: every waiting request must hear of it, not hang
            logger.exception("radius batch of %d failed", len(batch))
            for _, fut in batch:
                fut.set_exception(exc)
            return
        for (_, fut), result in zip(batch, results, strict=True):
            fut.set_result(result)

    def _one_by_one(
        self, batch: list[tuple[tuple[float, ...], asyncio.Future[PairResult]]], choice: FormulaChoice
    ) -> None:
        for row, fut in batch:
            try:
                (result,) = _certify_rows(np.asarray([row], dtype=np.float64), choice)
            except Exception as exc:
                fut.set_exception(exc)
            else:
                fut.set_result(result)
