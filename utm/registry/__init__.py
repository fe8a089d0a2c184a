"""Vehicle registry: SQLAlchemy models, Alembic migrations, repositories.

- :mod:`utm.registry.db`: engines (SQLite file or PostgreSQL URL), sessions,
  ``upgrade_to_head`` (the packaged Alembic migrations), ``unit_of_work``.
- :mod:`utm.registry.models`: the tables.
- Repositories, keyword-only functions taking the session first, that never
  commit: :mod:`~utm.registry.operators`, :mod:`~utm.registry.vehicles`,
  :mod:`~utm.registry.links`, :mod:`~utm.registry.certificates`,
  :mod:`~utm.registry.keys`.
- :mod:`utm.registry.certification`: issue certificates and recompute radii
  from registry data through :mod:`utm.core`.

Importing this package opens nothing; entry points create the engine.
"""
