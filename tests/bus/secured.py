"""A secured deployment for tests: a registry, a bus directory, credentials, and ``utm router --bus`` running.

Everything real: the router is a separate ``utm router`` process (TLS,
mutual TLS, ACL from the registry), clients are Zenoh sessions in this
process or in :mod:`tests.bus.bus_client` processes.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from tests.transport.loopback import free_port
from utm.bus.deployment import BusDir, Credential, issue_credential
from utm.registry.db import unit_of_work
from utm.settings import Settings
from utm.transport import Received, Subscription, build_config, tls_from_settings

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Router:
    """A running ``utm router --bus`` process and where it says what it loaded."""

    proc: subprocess.Popen[bytes]
    endpoint: str
    status_file: Path
    log: Path

    def status(self) -> dict[str, object] | None:
        try:
            return dict(json.loads(self.status_file.read_text()))
        except (OSError, ValueError):
            return None

    def wait_generation(self, generation: int, timeout: float = 30.0) -> dict[str, object]:
        """Wait until the router has (re)opened with ACL generation ``generation``; its status."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"router exited {self.proc.returncode}: {self.log.read_text()[-3000:]}")
            status = self.status()
            if status is not None and int(status["generation"]) >= generation:  # type: ignore[call-overload]
                return status
            time.sleep(0.05)
        raise AssertionError(f"router did not reach ACL generation {generation}: {self.log.read_text()[-3000:]}")


@contextlib.contextmanager
def running_router(bus: BusDir, registry_url: str, tmp: Path, *, reload_s: float = 0.2) -> Iterator[Router]:
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    status = tmp / f"router-{port}.json"
    log = tmp / f"router-{port}.log"
    cmd = [sys.executable, "-m", "utm", "router", "--bus", str(bus.path), "--registry", registry_url]
    cmd += ["--listen", endpoint, "--reload-s", str(reload_s), "--status-file", str(status), "--for", "600"]
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
    router = Router(proc, endpoint, status, log)
    try:
        router.wait_generation(1)
        yield router
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def issue(
    bus: BusDir, factory: sessionmaker[Session], role: str, operator: str | None = None, **kw: object
) -> Credential:
    with unit_of_work(factory) as s:
        return issue_credential(bus, s, role=role, operator_id=operator, **kw)  # type: ignore[arg-type]


def client_config(endpoint: str, credential: Credential) -> object:
    return build_config(
        mode="client", connect=[endpoint], tls=tls_from_settings(Settings(bus_credential=credential.path))
    )


def bus_client(
    endpoint: str, *args: str, credential: Credential | None = None, ca: Path | None = None, timeout: float = 60.0
) -> subprocess.CompletedProcess[str]:
    """Run :mod:`tests.bus.bus_client` to completion in its own process."""
    cmd = [sys.executable, "-m", "tests.bus.bus_client", "--connect", endpoint, *args]
    if credential is not None:
        cmd += ["--credential", str(credential.path)]
    if ca is not None:
        cmd += ["--ca", str(ca)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def start_bus_client(endpoint: str, *args: str, credential: Credential) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "tests.bus.bus_client", "--connect", endpoint, "--credential", str(credential.path)]
    return subprocess.Popen([*cmd, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@dataclass
class Collector:
    """Everything a subscription received, by key."""

    sub: Subscription
    by_key: dict[str, list[Received]] = field(default_factory=dict)

    def pump(self, until: Callable[[], bool], timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while not until():
            if time.monotonic() >= deadline:
                return False
            got = self.sub.get(0.05)
            if got is not None:
                self.by_key.setdefault(got.key, []).append(got)
        return True

    def count(self, key: str) -> int:
        return len(self.by_key.get(key, []))
