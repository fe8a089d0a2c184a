"""One APIRouter per resource, in the order the app includes them.

:data:`PUBLIC_ROUTERS` need no credential (and so count against no rate limit); every route
of :data:`ROUTERS` authenticates its caller, which counts against its identity's rate limit
(:mod:`utm.api.limits`).
"""

from __future__ import annotations

from fastapi import APIRouter

from utm.api.routes import certification_jobs, certifications, health, keys, links, operators, radius, signing, vehicles

__all__ = ["PUBLIC_ROUTERS", "ROUTERS"]

# signing's public routes come before certifications: /v1/certifications/revoked is not a certificate id
PUBLIC_ROUTERS: tuple[APIRouter, ...] = (health.router, signing.public_router)

ROUTERS: tuple[APIRouter, ...] = (
    radius.router,
    radius.formulas_router,
    operators.router,
    keys.router,
    vehicles.router,
    links.router,
    signing.router,
    certification_jobs.router,  # before certifications: /v1/certifications/jobs is not a certificate id
    certifications.router,
)
