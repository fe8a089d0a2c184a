"""What the API holds while it runs: the registry engine, its sessions, the key cache.

Built by the app's lifespan (:mod:`utm.api.app`) and stored on ``app.state.services``;
nothing here is created at import.
"""

from __future__ import annotations

import asyncio
import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from utm.api.auth import Principal, PrincipalCache
from utm.api.calculator import BatchedCalculator
from utm.api.certifier import GroupCommitCertifier
from utm.api.tokens import TokenVerifier, looks_like_jwt
from utm.errors import AuthenticationError, ConflictError, NotFoundError, PermissionDeniedError
from utm.registry import keys
from utm.registry.db import unit_of_work
from utm.registry.job_runner import FleetJobRunner
from utm.signing.jws import KeyringSigner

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
    tokens: TokenVerifier | None = None
    """Verifies OAuth 2 access tokens; ``None``: API keys only (``UTM_JWT_JWKS`` unset)."""
    signer: KeyringSigner | None = None
    """Signs every certificate issued and the revocation list (:mod:`utm.signing`)."""
    revocations_ttl: dt.timedelta = dt.timedelta(hours=1)
    """Lifetime of a signed revocation list (``UTM_SIGNING_REVOCATIONS_TTL_S``)."""
    jobs: FleetJobRunner | None = None
    """Runs fleet certification jobs in the background (``/v1/certifications/jobs``)."""

    def authenticate(self, secret: str) -> Principal:
        """The caller behind a bearer value, an API key or an access token (blocking; call from a worker thread).

        :class:`AuthenticationError` for an unknown, revoked or invalid one; :class:`PermissionDeniedError`
        for a valid token that grants no utm role (or names an unregistered operator).
        """
        if looks_like_jwt(secret):
            return self._authenticate_token(secret)
        with unit_of_work(self.sessions) as session:
            found = keys.authenticate(session, secret=secret)
        if found is None:
            raise AuthenticationError("unknown or revoked API key")
        return Principal(key_id=found.key_id, role=found.role, operator_id=found.operator_id)

    def _authenticate_token(self, token: str) -> Principal:
        if self.tokens is None:
            raise AuthenticationError("this service accepts API keys only, not access tokens (UTM_JWT_JWKS unset)")
        claims = self.tokens.verify(token)
        wanted = (claims.role, claims.operator_id)
        # Read in one transaction; write (first sight, or a new role) only when needed, in another.  A write
        # that loses a race (the same identity inserted concurrently, SQLite busy) is read again.
        for _ in range(3):
            with unit_of_work(self.sessions) as session:
                row = keys.find_token_identity(session, issuer=claims.issuer, subject=claims.subject)
            if row is not None and (row.revoked_at is not None or (row.role, row.operator_id) == wanted):
                break
            try:
                with unit_of_work(self.sessions) as session:
                    row = keys.record_token_identity(
                        session,
                        issuer=claims.issuer,
                        subject=claims.subject,
                        role=claims.role,
                        operator_id=claims.operator_id,
                    )
                break
            except ConflictError:
                continue
            except NotFoundError:
                raise PermissionDeniedError(f"the token's operator {claims.operator_id!r} is not registered") from None
        else:
            raise AuthenticationError("this token identity could not be recorded now; try again")
        if row.revoked_at is not None:
            raise AuthenticationError("this token's identity (iss + sub) is revoked")
        return Principal(
            key_id=row.id, role=claims.role, operator_id=claims.operator_id, valid_until=claims.valid_until
        )
