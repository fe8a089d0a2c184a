"""A real shared rate-limit store (Redis or memcached, Debian's servers) on a free loopback port, for a test.

Without the server binary the test skips with the reason, unless ``UTM_REQUIRE_RATE_LIMIT_STORES=1``
(``.ci/run`` installs both and sets it), where it fails. The server keeps nothing on disk and is stopped by
its pid on the way out.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from tests.api.served import free_port

REQUIRED_ENV = "UTM_REQUIRE_RATE_LIMIT_STORES"

SERVERS = {
    "redis": (
        "redis-server",
        lambda port: ["--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"],
    ),
    "memcached": ("memcached", lambda port: ["-l", "127.0.0.1", "-p", str(port), "-U", "0", "-u", "nobody"]),
}
"""Each store: its Debian server binary, and its arguments for a loopback-only, memory-only server on a port."""


@contextmanager
def rate_limit_store(kind: str, timeout: float = 10.0) -> Iterator[str]:
    """A running ``kind`` server (a key of :data:`SERVERS`): its ``limits`` storage URI, ``<kind>://127.0.0.1:<port>``."""
    binary, arguments = SERVERS[kind]
    path = shutil.which(binary)
    if path is None:
        reason = f"{binary} is not installed (Debian: apt-get install {'redis-server' if kind == 'redis' else kind})"
        if os.environ.get(REQUIRED_ENV) == "1":
            pytest.fail(f"{REQUIRED_ENV}=1 but {reason}")
        pytest.skip(reason)
    port = free_port()
    proc = subprocess.Popen([path, *arguments(port)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + timeout
        while True:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else b""
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, f"{binary} did not listen on {port}"
                time.sleep(0.05)
        yield f"{kind}://127.0.0.1:{port}"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()
