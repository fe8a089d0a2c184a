"""Test helper: CLI processes of a deployment on loopback, each with its log file, stopped by pid."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from utm.cluster import Child
from utm.registry.db import upgrade_to_head
from utm.wire.geodesy import EnuFrame


def sqlite_registry(folder: Path) -> str:
    """URL of a fresh, migrated SQLite registry in ``folder``."""
    url = f"sqlite:///{folder / 'registry.sqlite3'}"
    upgrade_to_head(url)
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
    """Started processes by name (:class:`utm.cluster.Child`), output in ``<folder>/<name>.log``; on exit each
    still running gets SIGINT, a bounded wait, then SIGKILL."""

    def __init__(self, folder: Path, env: dict[str, str]) -> None:
        self.folder, self.env = folder, env
        self.children: dict[str, Child] = {}

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        child = Child.start(name, cmd, self.folder / f"{name}.log", env=self.env)
        self.children[name] = child
        return child.proc

    def log(self, name: str) -> str:
        return self.children[name].log.read_text(errors="replace")

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        for child in self.children.values():
            child.stop(timeout=20, sig=signal.SIGINT)
