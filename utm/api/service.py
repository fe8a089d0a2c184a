"""The embedded service's composition: the API plus the parts that share its lifespan.

``utm serve`` runs :func:`build_service_app`, and the OpenAPI export documents
the same app, so routers a component adds (the monitor's alert endpoints) are
in ``schemas/openapi.json`` too.  The conflict monitor and the audit recorder
join by returning a :class:`utm.api.app.Component` from :func:`service_components`.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Sequence

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from utm.api.app import Component, create_app
from utm.settings import Settings
from utm.transport import open_session

__all__ = ["build_service_app", "service_components", "zenoh_component"]


def zenoh_component(settings: Settings) -> Component:
    """The service's one Zenoh peer session, on ``app.state.zenoh_session`` for the parts that follow.

    One session per process: several would each try to listen on ``UTM_ZENOH_LISTEN``.
    """

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        stack = contextlib.ExitStack()
        app.state.zenoh_session = await run_in_threadpool(stack.enter_context, open_session(settings))
        try:
            yield
        finally:
            app.state.zenoh_session = None
            await run_in_threadpool(stack.close)

    return Component(name="zenoh", lifespan=lifespan)


def service_components(settings: Settings) -> list[Component]:
    """The parts that run beside the API, in start order: recorder, monitor, live page."""
    from utm.audit.component import audit_component  # before the monitor: it taps the monitor's feeds
    from utm.audit.settings import AuditSettings
    from utm.monitor.api import monitor_component  # the monitor joins unless UTM_MONITOR_ENABLED=false
    from utm.monitor.settings import MonitorSettings
    from utm.web import web_component  # the live page (/, /v1/live); it finds the monitor on app.state

    msettings = MonitorSettings()
    parts = [zenoh_component(settings)]
    if AuditSettings().enabled:
        parts.append(audit_component(settings))
    if msettings.enabled:
        parts.append(monitor_component(settings, msettings))
    return [*parts, web_component(settings)]


def build_service_app(settings: Settings, extra: Sequence[Component] = ()) -> FastAPI:
    """The app of the embedded service: the API, every :func:`service_components` part, then ``extra``."""
    return create_app(settings, components=[*service_components(settings), *extra])
