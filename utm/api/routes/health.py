"""``GET /healthz``: liveness of the service and its parts, without authentication."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Response
from pydantic import BaseModel, Field
from sqlalchemy import text
from starlette.concurrency import run_in_threadpool

import utm
from utm.api.deps import ServicesDep
from utm.api.state import Services

__all__ = ["Health", "router"]

router = APIRouter(tags=["health"])


class Health(BaseModel):
    """``ok`` when the registry answers and every component's check passes."""

    status: Literal["ok", "degraded"]
    version: str
    checks: dict[str, bool] = Field(description="Per part: registry, and each component that registered a check.")


def _checks(services: Services) -> dict[str, bool]:
    checks: dict[str, bool] = {}
    try:
        with services.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        checks["registry"] = True
    except Exception:  # any failure is the answer here, not an error of this request
        checks["registry"] = False
    for name, check in sorted(services.health_checks.items()):
        try:
            checks[name] = bool(check())
        except Exception:
            checks[name] = False
    return checks


@router.get("/healthz", summary="Liveness (no key needed)", responses={503: {"model": Health}})
async def healthz(services: ServicesDep, response: Response) -> Health:
    """200 when healthy, 503 with the same body when a part is down."""
    checks = await run_in_threadpool(_checks, services)
    healthy = all(checks.values())
    if not healthy:
        response.status_code = 503
    return Health(status="ok" if healthy else "degraded", version=utm.__version__, checks=checks)
