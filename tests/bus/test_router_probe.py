"""A ``utm router`` whose own session no longer routes exits with status 3 at once, saying why, so that its
supervisor starts it again (``Restart=always``, :mod:`utm.cluster`): plain and secured (``--bus``).

Its probe's failure is injected after three real passes (``tests/bus/broken_router.py``); the rest is the real
process.  ``tests/transport/test_probe.py`` checks the probe itself on real and failing sessions.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.bus.secured import ROOT
from tests.transport.loopback import free_port
from utm.bus.deployment import BusDir

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("secured", [False, True], ids=["plain", "secured"])
def test_a_router_that_no_longer_routes_exits_with_status_3(
    tmp_path: Path, bus: BusDir, sqlite_registry_url: str, secured: bool
) -> None:
    port = free_port()
    if secured:
        args = ["--bus", str(bus.path), "--registry", sqlite_registry_url, "--listen", f"tls/127.0.0.1:{port}"]
    else:
        args = ["--listen", f"tcp/127.0.0.1:{port}"]
    cmd = [sys.executable, str(ROOT / "tests" / "bus" / "broken_router.py"), "4", *args, "--reload-s", "0.1"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    out = done.stdout + done.stderr
    assert done.returncode == 3, out
    assert "the router no longer routes, exiting to be restarted" in out, out
    assert "injected failure at check 4" in out, out  # checks 1-3 passed for real, through its own session
    assert "real check failed" not in out and "Traceback" not in out and "zenoh router stopped" not in out, out
