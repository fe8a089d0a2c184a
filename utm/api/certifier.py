"""Group commit for ``POST /v1/certifications``: concurrent requests share one transaction.

A certification is a registry read, one core call, a supersede and an insert,
then a commit; the fixed cost of that round dominates, so requests that arrive
while a round is running are issued together in the next one (one
:func:`utm.registry.certification.certify_many` per issuing key, one commit).
Each request is answered only after the commit, so a 201 still means stored.

If a round fails on a domain error (one request names an unknown vehicle, a
vehicle without a link, ...), it is rolled back and its requests are retried
one by one, so only the offending request gets the error and the others are
still issued.  Requests that name the same directed pair never share a round
(the registry refuses a pair twice in one call, and the later one must
supersede the earlier).  On SQLite each round holds the app's write lock.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from sqlalchemy.orm import Session, sessionmaker

from utm.api.convert import certificate_out
from utm.api.models import CertificateOut
from utm.errors import UtmError
from utm.registry import certification
from utm.registry.db import unit_of_work
from utm.registry.radius_policy import DEFAULT_CHOICE, FormulaChoice
from utm.signing.jws import KeyringSigner, Signer

__all__ = ["CertificationOrder", "GroupCommitCertifier"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CertificationOrder:
    """What one request asks for: directed pairs issued by one key."""

    pairs: tuple[tuple[str, str], ...]
    issued_by: str
    validity: dt.timedelta
    phase: str
    formula: FormulaChoice = DEFAULT_CHOICE


@dataclass
class _Waiting:
    order: CertificationOrder
    future: asyncio.Future[list[CertificateOut]] = field(repr=False)


def _rounds(waiting: list[_Waiting]) -> list[list[_Waiting]]:
    """Split ``waiting`` (in arrival order) into rounds in which no directed pair repeats.

    A request goes to the round right after the last one holding any of its pairs,
    so orders for the same pair are issued in arrival order (the later supersedes).
    """
    rounds: list[list[_Waiting]] = []
    last: dict[tuple[str, str], int] = {}
    for w in waiting:
        k = max((last[p] + 1 for p in w.order.pairs if p in last), default=0)
        if k == len(rounds):
            rounds.append([])
        rounds[k].append(w)
        for p in w.order.pairs:
            last[p] = k
    return rounds


def _issue(
    session: Session, members: Sequence[_Waiting], now: dt.datetime, signer: Signer | None
) -> list[list[CertificateOut]]:
    """Issue every member's pairs in ``session`` (signed by ``signer``); returns each member's certificates in order."""
    groups: dict[tuple[str, dt.timedelta, str, FormulaChoice], list[_Waiting]] = {}
    for w in members:
        groups.setdefault((w.order.issued_by, w.order.validity, w.order.phase, w.order.formula), []).append(w)
    issued: dict[int, list[CertificateOut]] = {}
    for (issued_by, validity, phase, formula), group in groups.items():
        pairs = [p for w in group for p in w.order.pairs]
        rows = certification.certify_many(
            session,
            pairs=pairs,
            issued_by=issued_by,
            validity=validity,
            now=now,
            phase=phase,
            formula=formula,
            signer=signer,
        )
        k = 0
        for w in group:
            n = len(w.order.pairs)
            issued[id(w)] = [certificate_out(r, now=now) for r in rows[k : k + n]]
            k += n
    return [issued[id(w)] for w in members]


class GroupCommitCertifier:
    """``await certifier.issue(order)`` from many requests; one transaction per round."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        write_lock: asyncio.Lock | None,
        *,
        max_round: int = 256,
        clock: Callable[[], dt.datetime] = lambda: dt.datetime.now(dt.UTC),
        signer: KeyringSigner | None = None,
    ) -> None:
        self.sessions = sessions
        self.signer = signer
        """Signs every certificate of a round with the current key (``None``: unsigned, for tests)."""
        self.write_lock = write_lock
        self.max_round = max_round
        self.clock = clock
        self.rounds = 0
        """Transactions committed or attempted so far (for tests and metrics)."""
        self._pending: list[_Waiting] = []
        self._drainer: asyncio.Task[None] | None = None

    async def issue(self, order: CertificationOrder) -> list[CertificateOut]:
        """The certificates of ``order.pairs``, stored and committed; raises the registry's errors."""
        future: asyncio.Future[list[CertificateOut]] = asyncio.get_running_loop().create_future()
        self._pending.append(_Waiting(order, future))
        if self._drainer is None or self._drainer.done():
            # A task of its own: a request that goes away must not stop the others' round.
            self._drainer = asyncio.create_task(self._drain(), name="certification group commit")
        return await future

    async def _drain(self) -> None:
        while self._pending:
            waiting, self._pending = self._pending, []
            rounds = _rounds([w for w in waiting if not w.future.done()])
            for members in rounds:
                for start in range(0, len(members), self.max_round):
                    await self._run(members[start : start + self.max_round])

    async def _run(self, members: list[_Waiting]) -> None:
        self.rounds += 1
        try:
            results = await self._in_transaction(members)
        except UtmError:
            if len(members) == 1:
                await self._settle_one(members[0])
                return
            for w in members:  # find the offender: each alone, in its own transaction
                await self._settle_one(w)
            return
        except Exception as exc:  # a bug: nobody may be left waiting
            logger.exception("certification round of %d failed", len(members))
            for w in members:
                if not w.future.done():
                    w.future.set_exception(exc)
            return
        for w, certs in zip(members, results, strict=True):
            if not w.future.done():
                w.future.set_result(certs)

    async def _settle_one(self, w: _Waiting) -> None:
        try:
            (certs,) = await self._in_transaction([w])
        except Exception as exc:
            if not w.future.done():
                w.future.set_exception(exc)
        else:
            if not w.future.done():
                w.future.set_result(certs)

    async def _in_transaction(self, members: list[_Waiting]) -> list[list[CertificateOut]]:
        def work() -> list[list[CertificateOut]]:
            signer = None if self.signer is None else self.signer.signer()
            with unit_of_work(self.sessions) as session:
                return _issue(session, members, self.clock(), signer)

        if self.write_lock is None:
            return await asyncio.to_thread(work)
        async with self.write_lock:
            return await asyncio.to_thread(work)
