"""Errors of :mod:`utm.signing`, under :class:`utm.errors.UtmError`."""

from __future__ import annotations

from utm.errors import UtmError

__all__ = ["KeyringError"]


class KeyringError(UtmError):
    """The signing keyring is missing, malformed, or cannot do what was asked."""
