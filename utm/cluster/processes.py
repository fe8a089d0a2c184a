"""The cluster's child processes: started with a log file each, waited for until ready, stopped by their pid.

A :class:`Child` is one process the cluster started (``subprocess.Popen``); it is only ever signalled by its
own pid, never by name.  Stopping is SIGTERM (or the signal the program wants, SIGINT for PostgreSQL's fast
shutdown), a bounded wait, then SIGKILL.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from utm.errors import UtmError
from utm.loopback import free_port

__all__ = ["Child", "NotReadyError", "free_port"]


class NotReadyError(UtmError):
    """A child process exited or did not become ready in time; the message ends with the tail of its log."""


@dataclass
class Child:
    """A started process, its name in the cluster and its log (stdout and stderr)."""

    name: str
    proc: subprocess.Popen[bytes]
    log: Path

    @classmethod
    def start(cls, name: str, cmd: Sequence[str], log: Path, *, env: dict[str, str], **popen: Any) -> Child:
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open("ab") as out:
            # Its own process group: a Ctrl-C at the terminal reaches the cluster alone, which then stops its
            # children in order (a child that got the SIGINT too would stop whenever it liked).
            proc = subprocess.Popen(
                list(cmd),
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                process_group=0,
                **popen,
            )
        return cls(name, proc, log)

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def tail(self, chars: int = 3000) -> str:
        try:
            return self.log.read_text(errors="replace")[-chars:]
        except OSError:
            return ""

    def wait_ready(self, ready: Callable[[], bool], timeout: float, *, what: str, poll_s: float = 0.05) -> float:
        """Poll ``ready()`` until true; the seconds it took.  :class:`NotReadyError` if it exits or time runs out."""
        t0 = time.monotonic()
        while True:
            if not self.running:
                raise NotReadyError(
                    f"{self.name} exited ({self.proc.returncode}) before it could {what}:\n{self.tail()}"
                )
            if ready():
                return time.monotonic() - t0
            if time.monotonic() - t0 > timeout:
                raise NotReadyError(f"{self.name} did not {what} within {timeout:.0f} s:\n{self.tail()}")
            time.sleep(poll_s)

    def kill(self) -> None:
        """SIGKILL (a crash: no goodbye to anyone), and reap it."""
        if self.running:
            self.proc.kill()
        self.proc.wait()

    def stop(self, timeout: float = 20.0, *, sig: int = signal.SIGTERM) -> int | None:
        """Ask it to stop with ``sig``, wait up to ``timeout`` s, then SIGKILL; its exit code."""
        if self.running:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.kill()
        return self.proc.returncode
