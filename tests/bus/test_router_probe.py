"""A ``utm router`` whose own session no longer routes, or in which Zenoh panicked, exits with status 3, saying
why, so that its supervisor starts it again (``Restart=always``, :mod:`utm.cluster`): plain and secured.

The failures are injected (``tests/bus/broken_router.py``): the probe's after three real passes, the panic as
the text Rust's panic hook writes to descriptor 2; the rest is the real process.
``tests/transport/test_probe.py`` checks the probe itself on real and failing sessions.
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


def _run(mode: str, after: str, secured: bool, bus: BusDir, registry_url: str) -> str:
    """Run ``tests/bus/broken_router.py`` to its end (status 3 expected); everything it wrote."""
    port = free_port()
    if secured:
        args = ["--bus", str(bus.path), "--registry", registry_url, "--listen", f"tls/127.0.0.1:{port}"]
    else:
        args = ["--listen", f"tcp/127.0.0.1:{port}"]
    cmd = [sys.executable, str(ROOT / "tests" / "bus" / "broken_router.py"), mode, after, *args, "--reload-s", "0.1"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    out = done.stdout + done.stderr
    assert done.returncode == 3, out
    assert "the router no longer routes, exiting to be restarted" in out, out
    assert "real check failed" not in out and "Traceback" not in out and "zenoh router stopped" not in out, out
    return out


@pytest.mark.parametrize("secured", [False, True], ids=["plain", "secured"])
def test_a_router_that_no_longer_routes_exits_with_status_3(
    tmp_path: Path, bus: BusDir, sqlite_registry_url: str, secured: bool
) -> None:
    out = _run("probe", "4", secured, bus, sqlite_registry_url)
    assert "injected failure at check 4" in out, out  # checks 1-3 passed for real, through its own session


@pytest.mark.parametrize("secured", [False, True], ids=["plain", "secured"])
def test_a_router_in_which_zenoh_panicked_exits_with_status_3(
    tmp_path: Path, bus: BusDir, sqlite_registry_url: str, secured: bool
) -> None:
    out = _run("panic", "3", secured, bus, sqlite_registry_url)
    assert "Zenoh panicked: thread 'rx-1' (8739) panicked at /root/" in out, out
    assert "resource.rs:486:27:\ncalled `Option::unwrap()`" in out, out  # the message passed on, whole
    assert out.index("stack backtrace:") < out.index("exiting to be restarted"), out  # and before the exit
