"""A throw-away PostgreSQL server for a local cluster: ``initdb`` into a temporary directory, ``postgres`` on a
free loopback port as a child process, one database, and everything removed when it stops.

It is PostgreSQL's own tools (as ``.ci/run`` uses them), not a home-made server: ``initdb`` (trust
authentication, loopback only, no fsync: nothing here is meant to survive the cluster), then the postmaster
itself in the foreground, so the cluster holds its pid and stops it with SIGINT (PostgreSQL's "fast"
shutdown).  Run as root, the server runs as the ``postgres`` user, which PostgreSQL requires.
"""

from __future__ import annotations

import contextlib
import os
import pwd
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from utm.cluster.processes import Child, free_port
from utm.errors import DomainError

__all__ = ["ThrowAwayPostgres", "find_postgres_bin"]

DATABASE = "utm"


def find_postgres_bin() -> Path:
    """The directory of ``initdb`` and ``postgres``: on ``PATH``, else the newest ``/usr/lib/postgresql/*/bin``."""
    on_path = shutil.which("initdb")
    if on_path and shutil.which("postgres"):
        return Path(on_path).parent
    found = sorted(
        Path("/usr/lib/postgresql").glob("*/bin/postgres"),
        key=lambda p: [int(x) for x in re.findall(r"\d+", p.parent.parent.name)] or [0],
    )
    if not found:
        raise DomainError(
            "database",
            "no PostgreSQL server found (initdb/postgres on PATH or in /usr/lib/postgresql/*/bin): install the "
            "Debian package postgresql, or give an existing server with --database postgresql+psycopg://...",
        )
    return found[-1].parent


@dataclass
class ThrowAwayPostgres:
    """A PostgreSQL server started by :meth:`start` and removed, data and all, by :meth:`stop`."""

    log_dir: Path
    port: int = 0
    directory: Path | None = None
    child: Child | None = None

    @property
    def url(self) -> str:
        """The SQLAlchemy URL of its database."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{DATABASE}"

    def _as_postgres(self) -> dict[str, Any]:
        """Popen arguments that run a command as the ``postgres`` user when we are root (initdb refuses root)."""
        if os.geteuid() != 0:
            return {}
        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            raise DomainError(
                "database", "running as root, but there is no 'postgres' user to run the server as"
            ) from None
        assert self.directory is not None
        for path in (self.directory, *self.directory.rglob("*")):
            os.chown(path, user.pw_uid, user.pw_gid)
        return {"user": user.pw_uid, "group": user.pw_gid, "extra_groups": []}

    def start(self, timeout: float = 60.0) -> None:
        """``initdb``, start ``postgres`` on a free port, wait until it accepts connections, create the database."""
        bin_dir = find_postgres_bin()
        self.directory = Path(tempfile.mkdtemp(prefix="utm-cluster-pg-"))
        self.directory.chmod(0o700)
        data = self.directory / "data"
        as_pg = self._as_postgres()
        init_log = self.log_dir / "postgres-initdb.log"
        with init_log.open("wb") as out:
            made = subprocess.run(
                [str(bin_dir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres", "--no-sync", "-E", "UTF8"],
                stdout=out,
                stderr=subprocess.STDOUT,
                timeout=timeout,
                **as_pg,
            )
        if made.returncode != 0:
            raise DomainError("database", f"initdb failed ({made.returncode}): {init_log.read_text()[-2000:]}")
        self.port = free_port()
        cmd = [str(bin_dir / "postgres"), "-D", str(data), "-p", str(self.port), "-k", str(self.directory)]
        cmd += ["-c", "listen_addresses=127.0.0.1", "-c", "fsync=off", "-c", "synchronous_commit=off"]
        cmd += ["-c", "full_page_writes=off", "-c", "max_connections=200"]
        self.child = Child.start("postgres", cmd, self.log_dir / "postgres.log", env=dict(os.environ), **as_pg)
        self.child.wait_ready(self._accepts, timeout, what="accept connections")
        self._create_database()

    def _connect(self, dbname: str) -> Any:
        import psycopg

        return psycopg.connect(host="127.0.0.1", port=self.port, user="postgres", dbname=dbname, autocommit=True)

    def _accepts(self) -> bool:
        import psycopg

        try:
            with self._connect("postgres"):
                return True
        except psycopg.OperationalError:
            return False

    def _create_database(self) -> None:
        with self._connect("postgres") as conn:
            conn.execute(f'CREATE DATABASE "{DATABASE}"')

    def stop(self, timeout: float = 30.0) -> None:
        """Fast shutdown (SIGINT: open transactions rolled back, clients disconnected), then remove everything."""
        import signal

        if self.child is not None:
            self.child.stop(timeout, sig=signal.SIGINT)
        if self.directory is not None:
            deadline = time.monotonic() + 5.0
            while True:
                with contextlib.suppress(FileNotFoundError):
                    shutil.rmtree(self.directory)
                if not self.directory.exists() or time.monotonic() > deadline:
                    break
                time.sleep(0.1)
