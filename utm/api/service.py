"""The embedded service's composition: the API plus the parts that share its lifespan.

``utm serve`` runs :func:`build_service_app`, and the OpenAPI export documents
the same app, so routers a component adds (the monitor's alert endpoints) are
in ``schemas/openapi.json`` too.  The conflict monitor and the audit recorder
join by returning a :class:`utm.api.app.Component` from :func:`service_components`.
"""

from __future__ import annotations

from fastapi import FastAPI

from utm.api.app import Component, create_app
from utm.settings import Settings

__all__ = ["build_service_app", "service_components"]


def service_components(settings: Settings) -> list[Component]:
    """The parts that run beside the API, in start order (none yet: monitor and recorder add themselves)."""
    from utm.monitor.api import monitor_component  # the monitor joins unless UTM_MONITOR_ENABLED=false
    from utm.monitor.settings import MonitorSettings
    from utm.web import web_component  # the live page (/, /v1/live); it finds the monitor on app.state

    msettings = MonitorSettings()
    return [*([monitor_component(settings, msettings)] if msettings.enabled else []), web_component(settings)]


def build_service_app(settings: Settings) -> FastAPI:
    """The app of the embedded service: the API and every :func:`service_components` part."""
    return create_app(settings, components=service_components(settings))
