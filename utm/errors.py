"""Domain errors of the utm service, under one root.

::

    UtmError
    ├── DomainError          an input outside the method's valid domain (names the field)
    ├── NotFoundError        an id that does not exist
    ├── ConflictError        a write that contradicts the stored state
    ├── AuthenticationError  no credentials, or unknown credentials
    └── PermissionDeniedError  credentials valid, action not allowed for them

The API maps each kind to one HTTP problem response in one place
(``utm.api.problems``); nothing below the API raises HTTP errors.
This module imports nothing from the rest of the package, so ``utm.core``
may use it and stay pure.
"""

from __future__ import annotations

__all__ = [
    "AuthenticationError",
    "ConflictError",
    "DomainError",
    "NotFoundError",
    "PermissionDeniedError",
    "UtmError",
]


class UtmError(Exception):
    """Root of every error the service raises on purpose."""


class DomainError(UtmError, ValueError):
    """An input outside the domain where the paper's bounds hold.

    ``field`` is the name of the offending input (the paper's symbol in
    snake_case, e.g. ``theta_m``), so that an API can point at it.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class NotFoundError(UtmError):
    """A referenced object does not exist."""

    def __init__(self, kind: str, ident: object) -> None:
        super().__init__(f"{kind} {ident!r} not found")
        self.kind = kind
        self.ident = ident


class ConflictError(UtmError):
    """A write that contradicts what is stored (duplicate id, stale state)."""


class AuthenticationError(UtmError):
    """Missing or unknown credentials."""


class PermissionDeniedError(UtmError):
    """Valid credentials that do not allow this action."""
