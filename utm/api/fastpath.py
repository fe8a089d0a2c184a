"""The fast path of ``POST /v1/radius``: the same checks as the route, without the framework's per-request machinery.

Profiled under ``bench/bench_api.py`` (cProfile, in-process), a ``/v1/radius`` request spent about a
tenth of its time in the math and most of the rest in FastAPI's routing and dependency solving (a
linear route match, the dependency graph walked for every request, the body read through two request
objects).  :class:`RadiusFastPath` answers the request that passes every check, in the order and with
the functions the route uses:

1. the body limit: a declared length over ``UTM_MAX_BODY_BYTES`` is left to the application, whose
   :class:`utm.api.limits.BodyLimitMiddleware` refuses it; a body without ``Content-Length`` is left to
   the route;
2. the caller: ``Authorization: Bearer <value>`` found in the principal cache (:mod:`utm.api.auth`),
   unexpired; a key the cache does not hold is left to the route, which authenticates it against the
   registry and caches it;
3. the body: ``RadiusRequest.model_validate_json``, the route's model parsing the JSON itself (FastAPI
   parses with ``json.loads`` first; what either refuses goes to the route);
4. the answer: :func:`utm.api.routes.radius.radius_of`, the route's own function, domain checks included;
5. the caller's rate limit (:class:`utm.api.limits.RateLimiter`), counted once; over it, the 429 problem
   the route would answer;
6. the response: ``RadiusResponse`` serialised by pydantic, as FastAPI serialises the route's return value.

Anything else (another path or method, a body that is not ``application/json``, no or an uncached
credential, a body that does not validate, a domain error, any other exception before the answer, such as
an unreachable rate-limit store) goes to the full application with the body replayed, so that every error
keeps its one answer (:mod:`utm.api.problems`, the 500 of the server-error middleware included) and
nothing is counted twice: the fast path counts the rate limit only once it is about to answer.

It is the outermost layer of the application's middleware stack (:func:`utm.api.app.create_app`), outside
Starlette's server-error middleware and FastAPI's own layers: the request it answers passes none of them;
what it defers passes all of them.

The route stays the documented operation (``schemas/openapi.json``) and the fallback; tests compare both
answers byte for byte (``tests/api/test_fastpath.py``).  ``UTM_API_FAST_PATH=false`` turns it off.
"""

from __future__ import annotations

from typing import Any

from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from utm.api.limits import RateLimitedError, RateLimiter
from utm.api.models import RadiusRequest
from utm.api.problems import rate_limited_response
from utm.api.routes.radius import radius_of
from utm.api.state import Services

__all__ = ["FAST_PATH", "RadiusFastPath"]

FAST_PATH = "/v1/radius"

_JSON_HEADERS = [(b"content-type", b"application/json")]


def _media_type(value: bytes) -> bytes:
    return value.split(b";", 1)[0].strip().lower()


class RadiusFastPath:
    """ASGI middleware that answers a valid, authenticated ``POST /v1/radius`` itself (see the module).

    ``answered`` and ``deferred`` count the requests it answered and the ones it passed on.
    """

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.answered = 0
        self.deferred = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] != FAST_PATH or scope["method"] != "POST" or scope.get("root_path"):
            await self.app(scope, receive, send)
            return
        authorization = length = content_type = None
        for name, value in scope["headers"]:
            if name == b"authorization":
                if authorization is None:  # the first one, as Starlette's headers.get
                    authorization = value
            elif name == b"content-length":
                length = value
            elif name == b"content-type":
                content_type = value
        services: Services | None = getattr(scope["app"].state, "services", None)
        if (
            length is None
            or not length.isdigit()
            or int(length) > self.max_body_bytes
            or content_type is None
            or _media_type(content_type) != b"application/json"
            or authorization is None
            or services is None
        ):
            await self._defer(scope, receive, send, [])
            return
        scheme, _, secret_bytes = authorization.partition(b" ")
        secret = secret_bytes.decode("latin-1").strip()
        principal = None
        if scheme.lower() == b"bearer" and secret:
            cache = services.principals
            principal = cache.get(cache.digest(secret))
        if principal is None or principal.expired():
            await self._defer(scope, receive, send, [])
            return

        messages: list[Message] = []
        chunks: list[bytes] = []
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":  # the client left: the route handles it
                await self._defer(scope, receive, send, messages)
                return
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        limiter: RateLimiter | None = getattr(scope["app"].state, "rate_limiter", None)
        try:
            request_body = RadiusRequest.model_validate_json(body)
            answer = await radius_of(request_body, services)
            content = answer.__pydantic_serializer__.to_json(answer, by_alias=True)
            if limiter is not None:  # last: nothing that can fail comes after the count
                await limiter.check(principal.key_id)
        except RateLimitedError as exc:
            self.answered += 1
            response = await rate_limited_response(Request(scope), exc)
            await response(scope, receive, send)
            return
        except Exception:  # refused, or unexpected (the route answers it, and logs what it must)
            await self._defer(scope, receive, send, messages)
            return
        self.answered += 1
        await send(
            {
                "type": "http.response.start",
                "status": 200,
                "headers": [(b"content-length", str(len(content)).encode("latin-1")), *_JSON_HEADERS],
            }
        )
        await send({"type": "http.response.body", "body": content})

    async def _defer(self, scope: Scope, receive: Receive, send: Send, messages: list[Message]) -> None:
        """The full application, with the messages already read from the client replayed first."""
        self.deferred += 1
        if not messages:
            await self.app(scope, receive, send)
            return
        pending = list(messages)

        async def replay() -> Any:
            if pending:
                return pending.pop(0)
            return await receive()

        await self.app(scope, replay, send)
