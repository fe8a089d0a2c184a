"""Secured routers of a mesh for tests: ``utm router --bus --connect ...`` processes on fixed ports, restartable.

A router is killed with SIGKILL (a crash: no goodbye to its clients) and
started again on the same port; :class:`AlertPublisher` is
:mod:`tests.bus.alert_publisher` in its own process.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tests.bus.secured import ROOT
from utm.bus.deployment import BusDir, Credential


@dataclass
class MeshRouter:
    """One ``utm router --bus`` of a mesh: its listen port, the peers it links to, its process when running."""

    bus: BusDir
    registry_url: str
    tmp: Path
    port: int
    peers: list[str] = field(default_factory=list)
    proc: subprocess.Popen[bytes] | None = None
    starts: int = 0

    @property
    def endpoint(self) -> str:
        return f"tls/127.0.0.1:{self.port}"

    @property
    def status_file(self) -> Path:
        return self.tmp / f"router-{self.port}.json"

    @property
    def log(self) -> Path:
        return self.tmp / f"router-{self.port}.log"

    def start(self, timeout: float = 30.0) -> None:
        """Start the router and wait until it has opened (its status file, written after the session opened)."""
        assert self.proc is None or self.proc.poll() is not None, "already running"
        self.status_file.unlink(missing_ok=True)
        cmd = [sys.executable, "-m", "utm", "router", "--bus", str(self.bus.path), "--registry", self.registry_url]
        cmd += ["--listen", self.endpoint, "--reload-s", "30", "--status-file", str(self.status_file)]
        cmd += ["--for", "600"]
        for peer in self.peers:
            cmd += ["--connect", peer]
        self.starts += 1
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while not self.status_file.exists():
            if self.proc.poll() is not None:
                raise AssertionError(f"router exited {self.proc.returncode}: {self.log.read_text()[-3000:]}")
            if time.monotonic() > deadline:
                raise AssertionError(f"router did not open in {timeout} s: {self.log.read_text()[-3000:]}")
            time.sleep(0.02)

    def status(self) -> dict[str, object]:
        return dict(json.loads(self.status_file.read_text()))

    def kill(self) -> None:
        """SIGKILL (a crash), and wait until the process is gone."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=20)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@contextlib.contextmanager
def mesh(routers: list[MeshRouter]) -> Iterator[list[MeshRouter]]:
    try:
        for r in routers:
            r.start()
        yield routers
    finally:
        for r in routers:
            r.stop()


class AlertPublisher:
    """:mod:`tests.bus.alert_publisher` in its own process, fed one line per alert."""

    def __init__(self, endpoints: list[str], credential: Credential) -> None:
        cmd = [sys.executable, "-m", "tests.bus.alert_publisher", "--credential", str(credential.path)]
        for e in endpoints:
            cmd += ["--connect", e]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self._expect("open")

    def _expect(self, word: str) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line.startswith(word):
            self.proc.kill()
            self.proc.wait()
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise AssertionError(f"alert publisher said {line!r}: {err}")
        return line.split(maxsplit=1)[1].strip() if " " in line else ""

    def put(self, kind: str, ownship: str, obstacle: str) -> str:
        """Put one alert; returns its alert_id once the publisher process has put it."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{kind} {ownship} {obstacle}\n")
        self.proc.stdin.flush()
        return self._expect("put")

    def routers(self) -> list[str]:
        assert self.proc.stdin is not None
        self.proc.stdin.write("routers\n")
        self.proc.stdin.flush()
        return self._expect("routers").split()

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()
