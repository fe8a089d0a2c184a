"""One APIRouter per resource; :data:`ROUTERS` is the order the app includes them in."""

from __future__ import annotations

from fastapi import APIRouter

from utm.api.routes import certifications, health, keys, links, operators, radius, vehicles

__all__ = ["ROUTERS"]

ROUTERS: tuple[APIRouter, ...] = (
    health.router,
    radius.router,
    radius.formulas_router,
    operators.router,
    keys.router,
    vehicles.router,
    links.router,
    certifications.router,
)
