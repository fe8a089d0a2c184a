"""REST API (FastAPI): app factory, routes, authentication.

Build the app with :func:`utm.api.app.create_app` (the embedded service:
:func:`utm.api.service.build_service_app`); importing this package starts nothing.

======================================================  =========================================
endpoint                                                who (bearer API key; ``/healthz``,
                                                        ``/.well-known/jwks.json`` and
                                                        ``/v1/certifications/revoked`` need none)
======================================================  =========================================
``POST /v1/radius``, ``POST /v1/radius/inverse``        any key (formula 2 unless formula 1 is
``GET /v1/formulas``                                    named)
``POST/GET /v1/operators``, ``GET /v1/operators/{id}``  admin creates; read-all roles list; an
                                                        operator reads its own
``/v1/keys`` (create, list, get, revoke)                admin
``/v1/vehicles`` (create, list, get, patch, delete)     operator (own vehicles), admin; authority
                                                        and auditor read
``/v1/vehicles/{id}/links`` (declare, history, current)  as vehicles
``POST /v1/vehicles/{id}/transfer``                     admin
``POST /v1/certifications``, ``.../fleet``, revoke      authority, admin
``GET /v1/certifications`` (by vehicle), ``/{id}``,     read-all roles; an operator when one
``/{id}/jws``, ``/in-force?ownship=&obstacle=&at=``     vehicle of the pair is its own
======================================================  =========================================

Errors are RFC 9457 ``application/problem+json`` (:mod:`utm.api.problems`).
Authenticated keys are cached for :data:`utm.api.auth.PRINCIPAL_CACHE_TTL_S`
seconds: a key revoked through this process stops at once, one revoked
elsewhere within the TTL.
"""

from utm.api.app import Component, create_app

__all__ = ["Component", "create_app"]
