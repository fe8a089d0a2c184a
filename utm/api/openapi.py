"""The OpenAPI document of the service, for ``utm schemas export`` (``schemas/openapi.json``).

Built from the app factory without starting it (no database is opened), so
the document depends only on the code: the same code gives the same file.
"""

from __future__ import annotations

from typing import Any

from utm.api.service import build_service_app
from utm.settings import Settings

__all__ = ["export_openapi"]


def export_openapi() -> dict[str, Any]:
    """``{"openapi.json": document}``; ``utm schemas export`` renders it with sorted keys."""
    app = build_service_app(Settings())
    return {"openapi.json": app.openapi()}
