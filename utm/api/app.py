"""The app factory: :func:`create_app` builds the FastAPI application; nothing runs at import.

The lifespan opens the registry (engine, session factory), migrates the
embedded SQLite default to head, then enters every :class:`Component` in
order (the monitor, the recorder, ...) and leaves them in reverse order
before disposing of the engine.  Components can add routers and health
checks, so the whole embedded service shares one lifespan and one port.

On start-up, ``UTM_BOOTSTRAP_ADMIN_KEY`` (when set) becomes the first admin
key of a registry that has none.  Every request body is limited to
``UTM_MAX_BODY_BYTES`` and every authenticated request counts against its
identity's ``UTM_RATE_LIMIT`` (:mod:`utm.api.limits`).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable, Sequence
from contextlib import AbstractAsyncContextManager, AsyncExitStack, asynccontextmanager
from dataclasses import dataclass, field
from typing import Any

from fastapi import APIRouter, FastAPI
from sqlalchemy.orm import Session, sessionmaker
from starlette.types import ASGIApp

import utm
from utm.api.auth import PRINCIPAL_CACHE_TTL_S, PrincipalCache
from utm.api.certifier import GroupCommitCertifier
from utm.api.fastpath import RadiusFastPath
from utm.api.limits import BodyLimitMiddleware, RateLimiter
from utm.api.problems import install_problem_handlers
from utm.api.routes import PUBLIC_ROUTERS, ROUTERS
from utm.api.state import Services
from utm.api.tokens import verifier_from_settings
from utm.registry import keys
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.job_runner import FleetJobRunner
from utm.settings import Settings
from utm.signing.deployment import open_signer
from utm.signing.settings import SigningSettings

__all__ = ["Component", "bootstrap_admin", "create_app"]

logger = logging.getLogger(__name__)

ComponentLifespan = Callable[[FastAPI], AbstractAsyncContextManager[None]]


@dataclass(frozen=True)
class Component:
    """A part of the service that joins the API's lifespan.

    ``lifespan(app)`` is entered after the registry is open (``app.state.services``
    is set, so the component can read the registry and register a health check in
    ``app.state.services.health_checks``) and left before it closes.  ``routers``
    are included when the app is built, so they appear in the OpenAPI document.
    """

    name: str
    lifespan: ComponentLifespan | None = None
    routers: Sequence[APIRouter] = field(default_factory=tuple)


def bootstrap_admin(sessions: sessionmaker[Session], secret: str) -> None:
    """Install ``UTM_BOOTSTRAP_ADMIN_KEY`` as the first admin key; nothing if an admin key exists."""
    with unit_of_work(sessions) as session:
        row = keys.ensure_bootstrap_admin_key(session, secret=secret)
    if row is not None:
        logger.info("installed UTM_BOOTSTRAP_ADMIN_KEY as admin key %s", row.id)


class _WithRadiusFastPath(FastAPI):
    """The application with :class:`RadiusFastPath` outside its whole middleware stack (FastAPI's and ours)."""

    def __init__(self, *, max_body_bytes: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.max_body_bytes = max_body_bytes

    def build_middleware_stack(self) -> ASGIApp:
        return RadiusFastPath(super().build_middleware_stack(), max_body_bytes=self.max_body_bytes)


def create_app(
    settings: Settings,
    *,
    components: Sequence[Component] = (),
    principal_cache_ttl: float = PRINCIPAL_CACHE_TTL_S,
) -> FastAPI:
    """Build the API for ``settings``.  The registry opens when the app starts, not here.

    Parameters
    ----------
    settings : the one settings object (``UTM_*`` environment variables).
    components : more parts of the service that share the lifespan, in start order.
    principal_cache_ttl : how long an authenticated key is remembered (s); 0 disables the cache.
    """

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        url = settings.resolved_database_url()
        engine = create_engine_for(url)
        try:
            if settings.database_url is None:
                # The embedded default owns its SQLite file: bring it to the newest schema.
                upgrade_to_head(engine)
            sessions = session_factory(engine)
            if settings.bootstrap_admin_key is not None:
                bootstrap_admin(sessions, settings.bootstrap_admin_key.get_secret_value())
            app.state.rate_limiter = (
                None
                if settings.rate_limit == "off"
                else RateLimiter(settings.rate_limit, settings.rate_limit_storage, settings.rate_limit_strategy)
            )
            if app.state.rate_limiter is not None:
                await app.state.rate_limiter.require_store()
            # SQLite upgrades a reader to a writer only if no one else writes, else "busy" at
            # once (no waiting); queueing writers here, in the event loop, avoids that.
            write_lock = asyncio.Lock() if engine.dialect.name == "sqlite" else None
            signing = SigningSettings()
            signer = open_signer(settings, signing)  # every certificate is issued signed (utm.signing)
            # Fleet certification jobs (/v1/certifications/jobs) run in this process's background thread.
            job_runner = FleetJobRunner(sessions, signer=lambda: None if signer is None else signer.signer())
            app.state.services = Services(
                engine=engine,
                sessions=sessions,
                principals=PrincipalCache(ttl=principal_cache_ttl),
                write_lock=write_lock,
                certifier=GroupCommitCertifier(sessions, write_lock, signer=signer),
                tokens=verifier_from_settings(settings),
                signer=signer,
                revocations_ttl=signing.revocations_ttl,
                jobs=job_runner,
            )
            async with AsyncExitStack() as stack:
                stack.callback(job_runner.stop)
                job_runner.start()
                for component in components:
                    if component.lifespan is not None:
                        logger.info("starting %s", component.name)
                        await stack.enter_async_context(component.lifespan(app))
                yield
        finally:
            engine.dispose()

    described: dict[str, Any] = {
        "title": "utm safety-radius service",
        "version": utm.__version__,
        "summary": "Certified safety radii for UAV pairs under delayed, lossy, noisy links (Quan, Fu, Cai 2022).",
        "lifespan": lifespan,
        # FastAPI's native OpenTelemetry hooks, off: the service's metrics are Prometheus (utm.metrics), and
        # looking for a configured OTel provider on every request was 8 % of a /v1/radius request (profiled).
        "telemetry": {"tracing": False, "metrics": False, "logs": False},
    }
    app = (
        _WithRadiusFastPath(max_body_bytes=settings.max_body_bytes, **described)
        if settings.api_fast_path
        else FastAPI(**described)
    )
    install_problem_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    for router in PUBLIC_ROUTERS:
        app.include_router(router)
    for router in ROUTERS:
        app.include_router(router)
    for component in components:
        for router in component.routers:
            app.include_router(router)
    return app
