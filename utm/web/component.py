"""The page as a part of the embedded service (:class:`utm.api.app.Component`): routers only, no lifespan.

The live stream finds the monitor on ``app.state.monitor`` when a page
connects (set by :func:`utm.monitor.api.monitor_component`), so the order of
the components does not matter and the page still loads without a monitor.
"""

from __future__ import annotations

from utm.api.app import Component
from utm.settings import Settings
from utm.web.routes import build_page_router, build_stream_router

__all__ = ["web_component"]


def web_component(settings: Settings) -> Component:
    """The page's routes; recordings are looked for under ``settings.data_dir``."""
    return Component(name="web", routers=(build_page_router(), build_stream_router(settings.data_dir)))
