"""``utm router`` as a separate process, and two client sessions talking through it."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.transport.loopback import free_port
from utm.transport import ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import keys

ROOT = Path(__file__).resolve().parents[2]


def wait_listening(port: int, proc: subprocess.Popen[bytes], timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"router exited early: {proc.communicate()[1].decode()}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError("router did not listen in time")


@pytest.mark.integration
def test_clients_exchange_through_a_utm_router_process() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cmd = [sys.executable, "-c", "from utm.cli import main; main()", "router"]
    cmd += ["--config", "ops/zenoh/router.json5", "--listen", endpoint, "--for", "60"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        wait_listening(port, proc)
        client = build_config(mode="client", connect=[endpoint])
        with open_session(client) as a, open_session(client) as b:
            sub = ZenohBus(b).subscribe(keys.alerts_all("r"))
            pub = ZenohBus(a).publisher(keys.alert_key("r", "op", "uav-1", "uav-2"))
            assert wait_for_subscribers(pub, timeout=10)
            for i in range(50):
                pub.put(b"%d" % i)
            got = []
            deadline = time.monotonic() + 10
            while len(got) < 50 and time.monotonic() < deadline:
                r = sub.get(0.05)
                if r is not None:
                    got.append(int(r.payload))
            assert got == list(range(50))
            pub.close()
            sub.close()
        proc.terminate()  # SIGTERM: the router closes its session and exits 0
        _, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err.decode()
        assert "zenoh router stopped" in err.decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_router_refuses_a_non_router_config(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from utm.cli import app

    peer = tmp_path / "peer.json5"
    peer.write_text('{ mode: "peer" }', encoding="utf-8")
    result = CliRunner().invoke(app, ["router", "--config", str(peer), "--for", "0"])
    assert result.exit_code == 2
    assert "needs mode 'router'" in result.output
