"""Test helper: CLI processes of a deployment on loopback, each with its log file, stopped by pid."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path
from typing import IO

from utm.registry.db import create_engine_for, upgrade_to_head
from utm.wire.geodesy import EnuFrame


def sqlite_registry(folder: Path) -> str:
    """URL of a fresh, migrated SQLite registry in ``folder``."""
    url = f"sqlite:///{folder / 'registry.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    engine.dispose()
    return url


def dev_env(data_dir: Path, frame: EnuFrame, **extra: str) -> dict[str, str]:
    """The environment of an unauthenticated local deployment (``UTM_BUS_DEV``) around ``frame``'s origin."""
    return {
        **os.environ,
        "UTM_DATA_DIR": str(data_dir),
        "UTM_AIRSPACE_LAT0": str(frame.lat0),
        "UTM_AIRSPACE_LON0": str(frame.lon0),
        "UTM_AIRSPACE_ALT0": str(frame.alt0),
        "UTM_BUS_DEV": "1",
        **extra,
    }


class Processes:
    """Started processes by name, output in ``<folder>/<name>.log``; on exit SIGINT to each still running, then kill."""

    def __init__(self, folder: Path, env: dict[str, str]) -> None:
        self.folder, self.env = folder, env
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[IO[bytes]] = []

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        log = (self.folder / f"{name}.log").open("wb")
        self._logs.append(log)
        self.procs[name] = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        return self.procs[name]

    def log(self, name: str) -> str:
        return (self.folder / f"{name}.log").read_text(errors="replace")

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        while self._logs:
            self._logs.pop().close()
