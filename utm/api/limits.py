"""What one caller may cost the service: a request body limit (413) and a per-identity rate limit (429).

Body limit (``UTM_MAX_BODY_BYTES``, default 1 MiB): :class:`BodyLimitMiddleware`
refuses a request whose ``Content-Length`` is over the limit before reading any
of it, and a chunked body as soon as the bytes read pass the limit, so a large
body is never read whole.  The largest legitimate request, a fleet
certification of 1,000 ids of 64 characters, is about 70 kB.

Rate limit (``UTM_RATE_LIMIT``, default ``1000/second``; ``off`` disables it):
every request that authenticates (:class:`utm.api.deps.ApiKeyBearer`, any route
that takes the caller) counts against its identity (``Principal.key_id``: the
key, or the token's ``iss`` + ``sub``), in windows of the ``limits`` library
(``UTM_RATE_LIMIT_STRATEGY``: ``fixed-window``, the default and the cheapest,
lets up to twice the limit through across a window's edge; ``moving-window``
is exact; ``sliding-window-counter`` is between).  Over the limit the answer
is 429 with ``Retry-After`` (whole seconds).  The counters live in
``UTM_RATE_LIMIT_STORAGE`` (default ``memory://``, this process only): with
several workers or processes, each counts alone, so give them one shared
store, ``redis://host:6379`` or ``memcached://host:11211`` (the ``limits``
extras ``async-redis`` and ``async-memcached`` are dependencies).  The store is
asked once at start-up (:meth:`RateLimiter.require_store`): one that does not
answer stops the start.  Later, a request whose count fails gets the 500 of an
unexpected error: the limit is never skipped.
"""

from __future__ import annotations

import math
import time
from urllib.parse import urlsplit

from limits import RateLimitItem, parse_many
from limits.aio.storage import Storage
from limits.aio.strategies import (
    FixedWindowRateLimiter,
    MovingWindowRateLimiter,
    SlidingWindowCounterRateLimiter,
)
from limits.aio.strategies import RateLimiter as Strategy
from limits.storage import storage_from_string
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from utm.api.problems import body_too_large_response
from utm.errors import DomainError

__all__ = [
    "STRATEGIES",
    "BodyLimitMiddleware",
    "BodyTooLargeError",
    "RateLimitedError",
    "RateLimiter",
]


class BodyTooLargeError(StarletteHTTPException):
    """Raised from ``receive`` when a chunked body passes the limit.

    An ``HTTPException`` on purpose: FastAPI turns any other error raised while
    it reads the body into a 400, but passes HTTP exceptions on to the handlers.
    """

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is larger than {limit} bytes", headers={"Connection": "close"})


class BodyLimitMiddleware:
    """Refuse request bodies over ``max_bytes`` with 413 problem+json, never reading more than the limit."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length: int | None = None
        for name, value in scope["headers"]:
            if name == b"content-length":
                try:
                    length = int(value)
                except ValueError:  # the server refuses a malformed length itself
                    length = None
                break
        if length is not None:
            if length > self.max_bytes:
                await body_too_large_response(scope, self.max_bytes)(scope, receive, send)
                return
            # the server delivers exactly Content-Length bytes: nothing to count
            await self.app(scope, receive, send)
            return
        read = 0
        limit = self.max_bytes

        async def counted() -> Message:
            nonlocal read
            message = await receive()
            if message["type"] == "http.request":
                read += len(message.get("body", b""))
                if read > limit:
                    raise BodyTooLargeError(limit)
            return message

        await self.app(scope, counted, send)


class RateLimitedError(Exception):
    """An identity over its rate limit; ``retry_after`` is in whole seconds (>= 1)."""

    def __init__(self, identity: str, limit: str, retry_after: int) -> None:
        super().__init__(f"rate limit {limit} of {identity} exceeded; retry after {retry_after} s")
        self.limit = limit
        self.retry_after = retry_after


STRATEGIES: dict[str, type[Strategy]] = {
    "fixed-window": FixedWindowRateLimiter,
    "moving-window": MovingWindowRateLimiter,
    "sliding-window-counter": SlidingWindowCounterRateLimiter,
}


class RateLimiter:
    """Per-identity request counters (the ``limits`` library); :meth:`check` raises :class:`RateLimitedError`.

    ``limit`` is a ``limits`` rate string: ``1000/second``, ``100/second;5000/minute``; ``storage_uri`` a
    ``limits`` storage URI (``memory://``, ``redis://host:6379``); ``strategy`` a key of :data:`STRATEGIES`.
    """

    def __init__(self, limit: str, storage_uri: str = "memory://", strategy: str = "fixed-window") -> None:
        self.items: list[RateLimitItem] = parse_many(limit)
        self.limit = limit
        self.storage_uri = storage_uri
        uri = storage_uri if storage_uri.startswith("async+") else f"async+{storage_uri}"
        storage = storage_from_string(uri)
        assert isinstance(storage, Storage)
        self.storage = storage
        self._strategy = STRATEGIES[strategy](storage)

    async def require_store(self) -> None:
        """Raise :class:`utm.errors.DomainError` naming ``UTM_RATE_LIMIT_STORAGE`` unless the store answers."""
        try:
            healthy = await self.storage.check()
        except Exception as exc:  # the client libraries raise their own connection errors
            healthy, why = False, f": {exc}"
        else:
            why = ""
        if not healthy:
            where = urlsplit(self.storage_uri)
            raise DomainError(
                "UTM_RATE_LIMIT_STORAGE",
                f"the rate-limit store {where.scheme}://{where.hostname}:{where.port} does not answer{why}",
            )

    async def check(self, identity: str) -> None:
        """Count one request of ``identity``; raise :class:`RateLimitedError` if that is over a limit."""
        for item in self.items:
            if not await self._strategy.hit(item, "utm", identity):
                stats = await self._strategy.get_window_stats(item, "utm", identity)
                retry = max(1, math.ceil(stats.reset_time - time.time()))
                raise RateLimitedError(identity, str(item), retry)
