"""REST API (FastAPI): app factory, routes, authentication."""
