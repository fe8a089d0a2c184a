"""Signed certificates: ``/.well-known/jwks.json``, the signed revocation list, each certificate's JWS.

- ``GET /.well-known/jwks.json`` (public, cacheable for 5 min): every public
  key not retired (current first); a verifier that meets an unknown ``kid``
  fetches it again.
- ``GET /v1/certifications/revoked`` (public): a JWS (``application/jwt``,
  ``typ`` ``utm-revocations+jwt``) listing the revoked certificates not yet
  expired, with their revocation times, and the retired ``kid``\\ s; signed on
  each request, ``exp`` = ``iat`` + ``UTM_SIGNING_REVOCATIONS_TTL_S``.
  Public because it names only random certificate ids and times, and an
  aircraft or another USS must be able to fetch it without a key.
- ``GET /v1/certifications/{id}/jws``: the certificate as issued
  (``application/jwt``), byte for byte what was stored; same access rule as
  ``GET /v1/certifications/{id}``.

docs/certificates.md describes the format and how to verify offline.
"""

from __future__ import annotations

import datetime as dt
import json
from typing import Any

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from utm.api.access import readable_certificate
from utm.api.deps import IdPath, PrincipalDep, ServicesDep, SessionDep
from utm.api.problems import PROBLEM_RESPONSES
from utm.api.state import Services
from utm.errors import NotFoundError
from utm.registry import certificates
from utm.registry.batches import certificate_document
from utm.registry.db import unit_of_work
from utm.registry.signatures import revoked_unexpired
from utm.signing.claims import revocation_claims
from utm.signing.jws import TYP_REVOCATIONS, KeyringSigner

__all__ = ["JWKS_CACHE_CONTROL", "Jwk", "Jwks", "public_router", "router"]

public_router = APIRouter(tags=["signing"])
"""The JWK Set and the revocation list: no credential (and no rate limit by identity)."""
router = APIRouter(tags=["signing"])
""":func:`certificate_jws`: the certificate's access rule."""

JWT_MEDIA_TYPE = "application/jwt"
BATCH_MEDIA_TYPE = "application/json"
"""A format 2 certificate document (a certificate of a batch)."""
JWKS_CACHE_CONTROL = "public, max-age=300"


class Jwk(BaseModel):
    """A public ES256 key (RFC 7517/7518): P-256 point ``x``, ``y``; ``kid`` is its RFC 7638 thumbprint."""

    model_config = ConfigDict(extra="allow")

    kty: str = Field(examples=["EC"])
    crv: str = Field(examples=["P-256"])
    x: str
    y: str
    kid: str
    alg: str = Field(examples=["ES256"])
    use: str = Field(examples=["sig"])


class Jwks(BaseModel):
    """The deployment's JWK Set: the current key first, then previous keys still published."""

    keys: list[Jwk]


def _jwt_response(description: str) -> dict[int | str, dict[str, Any]]:
    return {200: {"description": description, "content": {JWT_MEDIA_TYPE: {"schema": {"type": "string"}}}}}


def _signer(request: Request) -> KeyringSigner:
    services: Services = request.app.state.services
    assert services.signer is not None, "the app's lifespan opens the signer"
    return services.signer


@public_router.get(
    "/.well-known/jwks.json",
    summary="The public keys certificates are signed with (no key needed)",
    response_model=Jwks,
)
async def jwks(request: Request, response: Response) -> dict[str, Any]:
    """Every key not retired; cache for up to 5 minutes, and fetch again on an unknown ``kid``."""
    ring = await run_in_threadpool(_signer(request).keyring)
    response.headers["Cache-Control"] = JWKS_CACHE_CONTROL
    return ring.jwks()


def _revocation_list(services: Services, signer: KeyringSigner, ttl: dt.timedelta) -> str:
    now = dt.datetime.now(dt.UTC)
    with unit_of_work(services.sessions) as session:
        revoked = revoked_unexpired(session, now=now)
    ring = signer.keyring()
    s = signer.signer()
    claims = revocation_claims(issuer=s.issuer, now=now, ttl=ttl, revoked=revoked, retired_kids=ring.retired_kids())
    return s.sign(claims, typ=TYP_REVOCATIONS)


@public_router.get(
    "/v1/certifications/revoked",
    summary="The signed revocation list (no key needed)",
    response_class=Response,
    responses=_jwt_response("A compact JWS, typ utm-revocations+jwt."),
)
async def revocation_list(request: Request, services: ServicesDep) -> Response:
    """Revoked certificates not yet expired, with their revocation times, and the retired ``kid``\\ s."""
    token = await run_in_threadpool(_revocation_list, services, _signer(request), services.revocations_ttl)
    return Response(token, media_type=JWT_MEDIA_TYPE, headers={"Cache-Control": "no-cache"})


@router.get(
    "/v1/certifications/{certificate_id}/jws",
    summary="One certificate as the JWS it was issued as",
    response_class=Response,
    responses={
        **PROBLEM_RESPONSES,
        **_jwt_response(
            "A compact JWS, typ utm-certificate+jwt; a format 2 document (JSON) for a batch's certificate."
        ),
    },
)
def certificate_jws(certificate_id: IdPath, principal: PrincipalDep, session: SessionDep) -> Response:
    """Byte for byte what was stored at issue; 404 for a certificate issued unsigned (before signing).

    A certificate of a signed batch (format 2) answers its document: the batch JWS, its numbers, its two
    vehicle documents and its inclusion paths, as JSON (docs/certificates.md, "Format 2").
    """
    row = readable_certificate(session, principal, certificates.get_certificate(session, certificate_id=certificate_id))
    if row.batch is not None and row.batch.jws is not None:
        return Response(json.dumps(certificate_document(session, row)), media_type=BATCH_MEDIA_TYPE)
    if row.jws is None:
        raise NotFoundError("signed certificate (it was issued before signing)", certificate_id)
    return Response(row.jws, media_type=JWT_MEDIA_TYPE)
