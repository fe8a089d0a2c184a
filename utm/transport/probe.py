"""Is a Zenoh router still routing, for itself and across its mesh?  Every router answers a query on
``@utm/probe/<its zid>``; a router asks ``@utm/probe/*`` and must hear itself and every router it is linked to.

Why a router needs it (``docs/deployment.md``, "When a router stops routing"):

- a panic inside Zenoh's routing (seen after ACL reloads under load, like eclipse-zenoh/zenoh#2624) kills one
  of its threads and poisons its routing tables' lock, while the process stays up, listening, and routes
  nothing.  Every later call into those tables panics too, which PyO3 raises in Python as ``PanicException``
  (a :class:`BaseException`, not an :class:`Exception`);
- after both routers of a mesh reopened at once, the link between them came back while the declarations of
  one side never reached the other (``bench/bench_router_reload.py``): states from one router stopped reaching
  subscribers at the other, for good, with no error anywhere.

So :meth:`RoutingProbe.check` queries ``@utm/probe/*`` (every queryable, no consolidation).  A ``ZError``, a
``PanicException`` or no answer from the router itself is a failure at once.  A router Zenoh says it is
linked to (``session.info.routers_zid()``) that has answered before and does not answer now is a failure
after ``misses`` checks in a row (one that has just linked may not have declared its queryable yet).  A
linked router that never answered is not counted: a ``zenohd`` or an older ``utm router`` in the mesh runs no
probe.  That is why a ``utm router --bus`` keeps one Zenoh id across its reloads (:func:`stable_zid`): its
peers remember it answered.  ``utm router`` then exits, so that its supervisor (``Restart=always``,
:mod:`utm.cluster`) starts it again and it links afresh.

What it has not been shown to catch: the lost declarations of the second case.  In the benchmark's rounds
that lost them with this probe running, no router restarted itself; the probe's own queryable declarations
may survive where subscriptions and tokens do not, and a probe made at a router's reload starts with an empty
history of who answered.  Staggered reloads are what avoided that case there (``docs/deployment.md``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from typing import Any

import zenoh

__all__ = ["PROBE_KEYS", "RoutingProbe", "stable_zid"]

PROBE_PREFIX = "@utm/probe"
PROBE_KEYS = f"{PROBE_PREFIX}/**"
"""What routers exchange for the probe (the ACL lets routers of the mesh forward it, and no one else)."""


def stable_zid(*parts: Iterable[str] | str) -> str:
    """A Zenoh id (16 bytes, hex) derived from ``parts``: the same router gets the same id at every reopen."""
    text = "|".join(p if isinstance(p, str) else ",".join(sorted(p)) for p in parts)
    digest = hashlib.sha256(text.encode()).hexdigest()[:32]
    return "a" + digest[1:]  # a leading non-zero digit: Zenoh prints an id without leading zeros


class RoutingProbe:
    """The router's queryable on ``@utm/probe/<zid>`` and its check of who answers ``@utm/probe/*``."""

    def __init__(self, session: zenoh.Session, *, timeout_s: float = 5.0, misses: int = 3) -> None:
        if not timeout_s > 0 or misses < 1:
            raise ValueError(f"timeout_s must be > 0 and misses >= 1, got {timeout_s}, {misses}")
        self.timeout_s = timeout_s
        self.misses = misses
        self._session = session
        self.zid = str(session.zid())
        self._key = f"{PROBE_PREFIX}/{self.zid}"
        self.answered: set[str] = set()  # the Zenoh ids of every router that ever answered, itself included
        self._missed: dict[str, int] = {}  # linked router's zid -> checks in a row it did not answer
        self._queryable = session.declare_queryable(self._key, self._answer)

    def _answer(self, query: Any) -> None:
        query.reply(self._key, b"")

    def close(self) -> None:
        """Stop answering (the others' checks miss this router from now on)."""
        self._queryable.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh stubs

    def check(self) -> str | None:
        """``None`` while the router routes; otherwise why it does not (one line, for the log)."""
        try:
            linked = {str(z) for z in self._session.info.routers_zid()}
            replies = self._session.get(
                f"{PROBE_PREFIX}/*",
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=self.timeout_s,
            )
            answered = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}
        except zenoh.ZError as exc:
            return f"its query failed: {exc}"
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # PyO3's PanicException: Zenoh panicked under the call
            return f"Zenoh panicked under its query: {type(exc).__name__}: {exc}"
        if self.zid not in answered:
            return f"its own queryable {self._key} did not answer within {self.timeout_s:g} s"
        self.answered |= answered
        self._missed = {z: self._missed.get(z, 0) + 1 for z in (linked & self.answered) - answered}
        stuck = sorted(z for z, n in self._missed.items() if n >= self.misses)
        if stuck:
            return (
                f"router(s) {', '.join(stuck)} linked, answering before, but not through the mesh now "
                f"({self.misses} checks in a row of {self.timeout_s:g} s)"
            )
        return None
