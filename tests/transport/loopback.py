"""Loopback helpers for transport tests: :func:`utm.loopback.free_port`, which many tests import from here."""

from __future__ import annotations

from utm.loopback import free_port

__all__ = ["free_port"]
