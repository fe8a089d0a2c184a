"""REST API (FastAPI): app factory, routes, authentication.

Build the app with :func:`utm.api.app.create_app`; importing this package starts nothing.
"""

from utm.api.app import Component, create_app

__all__ = ["Component", "create_app"]
