"""What the API holds while it runs: the registry engine, its sessions, the key cache.

Built by the app's lifespan (:mod:`utm.api.app`) and stored on ``app.state.services``;
nothing here is created at import.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from utm.api.auth import Principal, PrincipalCache
from utm.api.calculator import BatchedCalculator
from utm.api.certifier import GroupCommitCertifier
from utm.errors import AuthenticationError
from utm.registry import keys
from utm.registry.db import unit_of_work

__all__ = ["HealthCheck", "Services"]

HealthCheck = Callable[[], bool]
"""A component's liveness probe for ``/healthz``: true when healthy; must not block for long."""


@dataclass
class Services:
    """Registry access and caches shared by every request of one app."""

    engine: Engine
    sessions: sessionmaker[Session]
    principals: PrincipalCache
    certifier: GroupCommitCertifier
    """Issues concurrent ``POST /v1/certifications`` in shared transactions."""
    write_lock: asyncio.Lock | None = None
    """Serialises this process's write transactions on SQLite (one writer at a time anyway)."""
    health_checks: dict[str, HealthCheck] = field(default_factory=dict)
    calculator: BatchedCalculator = field(default_factory=BatchedCalculator)
    """Coalesces concurrent ``/v1/radius`` requests into one core call."""

    def authenticate(self, secret: str) -> Principal:
        """Look ``secret`` up in the registry (blocking; call from a worker thread)."""
        with unit_of_work(self.sessions) as session:
            found = keys.authenticate(session, secret=secret)
        if found is None:
            raise AuthenticationError("unknown or revoked API key")
        return Principal(key_id=found.key_id, role=found.role, operator_id=found.operator_id)
