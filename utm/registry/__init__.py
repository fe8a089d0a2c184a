"""Vehicle registry: SQLAlchemy models, Alembic migrations, repositories.

- :mod:`utm.registry.db`: engines (SQLite file or PostgreSQL URL), sessions,
  ``upgrade_to_head`` (the packaged Alembic migrations), ``unit_of_work``.
- :mod:`utm.registry.models`: the tables.
- Repositories, keyword-only functions taking the session first, that never
  commit: :mod:`~utm.registry.operators`, :mod:`~utm.registry.vehicles`,
  :mod:`~utm.registry.links`, :mod:`~utm.registry.certificates`,
  :mod:`~utm.registry.keys`.
- :mod:`utm.registry.snapshot` turns rows into a :class:`utm.core.Fleet`;
  :mod:`utm.registry.certification` issues certificates and recomputes radii
  from it through :mod:`utm.core`.

Decisions an operator or auditor can rely on:

- Nothing is overwritten.  Link statistics are append-only; certificates
  are never deleted; a changed vehicle gets a new ``version``.  Changing a
  vehicle's parameters supersedes every valid certificate that used it (as
  ownship or obstacle); declaring a link supersedes the certificates whose
  obstacle is that broadcaster; reissuing a pair supersedes its previous
  certificate at the same instant.  Measured link statistics supersede
  nothing.
- A certificate is in force at ``t`` when
  ``issued_at <= t < min(expires_at, superseded_at, revoked_at)``; the
  stored ``status`` is ``valid``/``superseded``/``revoked`` and expiry is
  derived (``certificates.effective_status``).
- Deleting a vehicle is soft: the row stays for the history, its valid
  certificates are superseded, and its id is never reused.
- Bad input raises :class:`utm.errors.DomainError` naming the field; unknown
  ids :class:`~utm.errors.NotFoundError`; duplicates, stale versions and
  lost write races :class:`~utm.errors.ConflictError`.  The unit of work
  then rolls everything back.

Importing this package opens nothing; entry points create the engine.
"""
