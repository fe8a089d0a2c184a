"""Free ports on 127.0.0.1, for the processes a test, a benchmark or a local cluster starts on loopback.

This module imports nothing from the rest of the package, so any part of it (and ``tests/``, ``bench/``) may use it.
"""

from __future__ import annotations

import socket

__all__ = ["free_port"]


def free_port(kind: socket.SocketKind = socket.SOCK_STREAM) -> int:
    """A port free on 127.0.0.1 now (the kernel's choice): TCP by default, UDP with ``socket.SOCK_DGRAM``.

    Nothing holds it afterwards, so the caller binds it soon after.
    """
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
