"""The one place that turns errors into RFC 9457 problem responses (``application/problem+json``).

===========================  ======  ==========================================
error                        status  body
===========================  ======  ==========================================
``DomainError``              422     ``field`` names the offending input
``RequestValidationError``   422     ``field`` (dotted ``loc``) and ``errors``;
                                     a body that is not JSON (malformed, not
                                     UTF-8, nested too deep) is ``field: body``
``NotFoundError``            404     ``kind`` and ``id`` of what is missing
``ConflictError``            409
``AuthenticationError``      401     plus ``WWW-Authenticate: Bearer``
``PermissionDeniedError``    403
a body over the limit        413     ``Connection: close`` (the rest is unread)
``RateLimitedError``         429     plus ``Retry-After`` (s)
Starlette ``HTTPException``  as is   (unknown path 404, wrong method 405 with
                                     every method of the path in ``Allow``)
anything else                500     a generic body and ``Connection: close``;
                                     the traceback goes to the log
===========================  ======  ==========================================

The OpenAPI document states these per operation (:func:`document_problems`):
every operation may answer 500, every authenticated one 401, 403 and 429,
every one with parameters or a body 422, every one with a body 413.

Routes and repositories raise domain errors from :mod:`utm.errors`;
nothing below the API raises HTTP errors.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping, Sequence
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.types import Scope

from utm.errors import (
    AuthenticationError,
    ConflictError,
    DomainError,
    NotFoundError,
    PermissionDeniedError,
)

__all__ = [
    "PROBLEM_JSON",
    "PROBLEM_RESPONSES",
    "FieldError",
    "Problem",
    "body_too_large_response",
    "document_problems",
    "install_problem_handlers",
    "problem_response",
    "problem_responses",
    "problems_only_in_openapi",
    "rate_limited_response",
]

logger = logging.getLogger(__name__)

PROBLEM_JSON = "application/problem+json"
_TYPE_PREFIX = "urn:utm:problem:"


class FieldError(BaseModel):
    """One invalid input: where it is (``loc``, dotted in ``field``) and what is wrong with it."""

    field: str = Field(description="Dotted path of the offending input, e.g. `link.theta_m`.")
    loc: list[str | int] = Field(description="The same path as a list, as FastAPI reports it.")
    message: str
    type: str = Field(description="Machine-readable error kind.")


class Problem(BaseModel):
    """An RFC 9457 problem detail.  Extension members appear only where they apply."""

    type: str = Field(description="A URN naming the kind of problem, e.g. `urn:utm:problem:not-found`.")
    title: str
    status: int
    detail: str
    instance: str | None = Field(None, description="The request path.")
    field: str | None = Field(None, description="The input at fault (422).")
    errors: list[FieldError] | None = Field(None, description="Every invalid input (422).")
    kind: str | None = Field(None, description="Kind of object that was not found (404).")
    id: str | None = Field(None, description="Id that was not found (404).")
    limit: str | None = Field(None, description="The rate limit that was exceeded (429), e.g. `1000 per 1 second`.")
    retry_after: int | None = Field(None, description="Seconds until the identity may call again (429).")
    max_bytes: int | None = Field(None, description="The largest accepted request body (413).")


def _problem_content() -> dict[str, Any]:
    return {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}}


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` for a router or route, so the OpenAPI document states its problem bodies."""
    return {
        status: {"model": Problem, "description": HTTPStatus(status).phrase, "content": _problem_content()}
        for status in statuses
    }


PROBLEM_RESPONSES = problem_responses(401, 403, 404, 409, 422)
"""The problems a registry route can answer with (the general ones are added by :func:`document_problems`)."""

_PROBLEM_DESCRIPTIONS = {
    401: "Unauthorized: no bearer credential, or an unknown, expired or revoked one.",
    403: "Forbidden: the credential's role or operator may not do this.",
    413: "Content Too Large: the body is over the service's limit (`UTM_MAX_BODY_BYTES`, default 1 MiB).",
    422: (
        "Unprocessable Content: an input breaks a rule; `field` names it, `errors` lists every one. "
        "A body that is not a JSON document (malformed, not UTF-8, nested too deep) is `field: body`."
    ),
    429: "Too Many Requests: this identity is over its rate limit (`UTM_RATE_LIMIT`); see `Retry-After`.",
    500: "Internal Server Error: a bug; nothing was applied, the connection is closed (`Connection: close`).",
}
_RETRY_AFTER_HEADER = {
    "Retry-After": {"description": "Seconds to wait before calling again.", "schema": {"type": "integer"}}
}


def problem_response(
    request: Request,
    status: int,
    slug: str,
    detail: str,
    *,
    headers: Mapping[str, str] | None = None,
    **extensions: Any,
) -> JSONResponse:
    """One problem+json response of type ``urn:utm:problem:<slug>``; ``extensions`` set to ``None`` are left out."""
    body: dict[str, Any] = {
        "type": _TYPE_PREFIX + slug,
        "title": HTTPStatus(status).phrase,
        "status": status,
        "detail": detail,
        "instance": request.url.path,
    }
    body.update({k: v for k, v in extensions.items() if v is not None})
    return JSONResponse(body, status_code=status, headers=dict(headers or {}), media_type=PROBLEM_JSON)


def _dotted(loc: Sequence[str | int]) -> str:
    # FastAPI prefixes the source ("body", "query", "path"); the field path is what a client wrote.
    parts = list(loc[1:]) if len(loc) > 1 and loc[0] in ("body", "query", "path", "header") else list(loc)
    return ".".join(str(p) for p in parts) or str(loc[0] if loc else "body")


def _field_errors(exc: RequestValidationError) -> list[dict[str, Any]]:
    out = []
    for err in exc.errors():
        loc = [p if isinstance(p, int) else str(p) for p in err.get("loc", ())]
        kind = str(err.get("type", ""))
        # Unparsable JSON is located by character offset ("body", 12): the field at fault is the body.
        field = "body" if kind == "json_invalid" else _dotted(loc)
        out.append({"field": field, "loc": loc, "message": str(err.get("msg", "")), "type": kind})
    return out


_MALFORMED = "the body is not a JSON document (malformed, not UTF-8, or nested too deep)"


async def _on_validation_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = _field_errors(exc)
    first = errors[0] if errors else {"field": "body", "message": "invalid request"}
    return problem_response(
        request,
        422,
        "validation-error",
        f"{first['field']}: {first['message']}",
        field=first["field"],
        errors=errors,
    )


async def _on_domain_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, DomainError)
    loc: list[str | int] = list(exc.field.split("."))
    error = {"field": exc.field, "loc": loc, "message": exc.message, "type": "domain_error"}
    return problem_response(request, 422, "domain-error", str(exc), field=exc.field, errors=[error])


async def _on_not_found(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, NotFoundError)
    return problem_response(request, 404, "not-found", str(exc), kind=exc.kind, id=str(exc.ident))


async def _on_conflict(request: Request, exc: Exception) -> JSONResponse:
    return problem_response(request, 409, "conflict", str(exc))


async def _on_authentication(request: Request, exc: Exception) -> JSONResponse:
    detail = str(exc) or "a bearer API key is required"
    return problem_response(request, 401, "unauthenticated", detail, headers={"WWW-Authenticate": "Bearer"})


async def _on_permission_denied(request: Request, exc: Exception) -> JSONResponse:
    return problem_response(request, 403, "forbidden", str(exc) or "not allowed for this key")


def _routes(routes: Sequence[Any]) -> Iterator[Any]:
    # FastAPI keeps an included router as one entry (its ``original_router`` holds the routes).
    for route in routes:
        inner = getattr(route, "original_router", None)
        if inner is not None:
            yield from _routes(inner.routes)
        else:
            yield route


def allowed_methods(request: Request) -> list[str]:
    """Every method of the path: the routes of the most specific template that matches it.

    ``/v1/certifications/fleet`` is POST only, though ``/v1/certifications/{certificate_id}`` (GET) also
    matches it: a template with fewer parameters is the path's own, as the OpenAPI document has it.
    """
    scope = {**request.scope, "method": "GET", "type": "http"}
    by_template: dict[str, set[str]] = {}
    for route in _routes(request.app.router.routes):
        route_methods = getattr(route, "methods", None)
        if route_methods and route.matches(scope)[0] != Match.NONE:
            by_template.setdefault(route.path, set()).update(route_methods)
    if not by_template:
        return []
    own = min(by_template, key=lambda template: template.count("{"))
    return sorted(by_template[own])


async def _on_http_exception(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    headers = dict(exc.headers or {})
    if exc.status_code == 400:
        # FastAPI raises 400 only for a body it could not parse (not UTF-8, nested too deep); a body
        # that is not JSON is a 422 of the field "body" here, whatever the reason (like malformed JSON).
        error = {"field": "body", "loc": ["body"], "message": _MALFORMED, "type": "json_invalid"}
        return problem_response(
            request, 422, "validation-error", f"body: {_MALFORMED}", field="body", errors=[error], headers=headers
        )
    if exc.status_code == 405:
        headers["Allow"] = ", ".join(allowed_methods(request))
    if exc.status_code == 413:
        return _too_large(request.scope, exc.detail, headers)
    slug = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code, "http-error")
    detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(exc.status_code).phrase
    return problem_response(request, exc.status_code, slug, detail, headers=headers)


def _too_large(scope: Scope, detail: str, headers: Mapping[str, str], max_bytes: int | None = None) -> JSONResponse:
    body = {
        "type": _TYPE_PREFIX + "body-too-large",
        "title": HTTPStatus(413).phrase,
        "status": 413,
        "detail": detail,
        "instance": scope.get("path", ""),
    }
    if max_bytes is not None:
        body["max_bytes"] = max_bytes
    # The rest of the body is not read: the connection cannot carry another request.
    return JSONResponse(body, status_code=413, headers={**headers, "Connection": "close"}, media_type=PROBLEM_JSON)


def body_too_large_response(scope: Scope, max_bytes: int) -> JSONResponse:
    """The 413 problem for a request whose declared length is over ``max_bytes`` (sent before reading it)."""
    return _too_large(scope, f"the request body is larger than {max_bytes} bytes", {}, max_bytes)


async def _on_rate_limited(request: Request, exc: Exception) -> JSONResponse:
    retry_after = int(getattr(exc, "retry_after", 1))
    return problem_response(
        request,
        429,
        "rate-limited",
        str(exc),
        headers={"Retry-After": str(retry_after)},
        limit=getattr(exc, "limit", None),
        retry_after=retry_after,
    )


async def rate_limited_response(request: Request, exc: Exception) -> JSONResponse:
    """The 429 problem for ``exc`` (a :class:`utm.api.limits.RateLimitedError`), as the handler answers it."""
    return await _on_rate_limited(request, exc)


async def _on_unexpected(request: Request, exc: Exception) -> JSONResponse:
    # Last resort: the client gets a problem body, the log gets the traceback.  Tests
    # assert that no request reaches this handler (see tests/api/test_problems.py).
    # Starlette re-raises the error after this response and the server then drops the
    # connection: say so, so that a client does not send its next request on it.
    logger.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
    return problem_response(
        request,
        500,
        "internal-error",
        "internal error; the request was not applied",
        headers={"Connection": "close"},
    )


def problems_only_in_openapi(doc: dict[str, Any]) -> dict[str, Any]:
    """Drop the twins FastAPI adds beside each documented problem body (the route's own media type).

    Error responses are ``application/problem+json`` only; the document should not say otherwise.
    """
    for ops in doc.get("paths", {}).values():
        for op in ops.values():
            for response in op.get("responses", {}).values():
                content = response.get("content", {})
                if PROBLEM_JSON in content:
                    response["content"] = {PROBLEM_JSON: content[PROBLEM_JSON]}
    return doc


def _problem_doc(status: int) -> dict[str, Any]:
    doc: dict[str, Any] = {"description": _PROBLEM_DESCRIPTIONS[status], "content": _problem_content()}
    if status == 429:
        doc["headers"] = _RETRY_AFTER_HEADER
    return doc


def document_problems(doc: dict[str, Any]) -> dict[str, Any]:
    """State in every operation of ``doc`` the problems any route can answer (the table above).

    A route's own ``responses=`` (404, 409, ...) stay; the general ones are added where they apply, so that
    the document lists every status the service sends, with its problem+json body.
    """
    for ops in doc.get("paths", {}).values():
        for op in ops.values():
            responses = op.setdefault("responses", {})
            statuses = [500]
            if op.get("security"):
                statuses += [401, 403, 429]
            if op.get("parameters") or "requestBody" in op:
                statuses.append(422)
            if "requestBody" in op:
                statuses.append(413)
            for status in statuses:
                entry = responses.get(str(status))
                if entry is None or PROBLEM_JSON not in entry.get("content", {}):
                    responses[str(status)] = _problem_doc(status)
                else:
                    entry["description"] = _PROBLEM_DESCRIPTIONS[status]
                    if status == 429:
                        entry["headers"] = _RETRY_AFTER_HEADER
    return doc


def install_problem_handlers(app: FastAPI) -> None:
    """Register every mapping above on ``app``, and document problem bodies as problem+json only."""
    from utm.api.limits import RateLimitedError  # limits imports this module

    build_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = document_problems(problems_only_in_openapi(build_openapi()))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    app.add_exception_handler(RequestValidationError, _on_validation_error)
    app.add_exception_handler(DomainError, _on_domain_error)
    app.add_exception_handler(NotFoundError, _on_not_found)
    app.add_exception_handler(ConflictError, _on_conflict)
    app.add_exception_handler(AuthenticationError, _on_authentication)
    app.add_exception_handler(PermissionDeniedError, _on_permission_denied)
    app.add_exception_handler(RateLimitedError, _on_rate_limited)
    app.add_exception_handler(StarletteHTTPException, _on_http_exception)
    app.add_exception_handler(Exception, _on_unexpected)
