"""A small utm cluster on this machine, each part its own process: what ``utm cluster up`` runs, and what the
tests and benchmarks start with ``with Cluster(ClusterSpec(...), directory) as c:``.

Order of start (and, reversed, of stop):

1. **the registry**: a throw-away PostgreSQL (:mod:`utm.cluster.postgres`) or the ``database_url`` given,
   migrated to head (Alembic), and an admin API key;
2. **the secured bus** (:mod:`utm.bus`): a deployment CA, one credential per router (its own common name,
   revocable alone: :meth:`Cluster.revoke`), the service's (and the recorder's) client credentials, recorded
   in the registry;
3. **the routers**: ``utm router --bus`` each with its own credential, linked in a full mesh over mutual TLS;
   ready when each has opened its session (its status file);
4. **the monitor workers** (``utm monitor --worker wK``), **the API** (``utm serve``, on PostgreSQL, the
   monitor and recorder off in it) and optionally **the recorder** (``utm record``): clients of the routers
   over mutual TLS, worker ``k`` preferring router ``k mod n`` and failing over to the others; ready when
   every worker's liveliness token is seen through the mesh, the API answers ``/healthz`` with ``ok`` and the
   recorder says it records.

Every child runs with the same Python (``python -m utm``), logs into ``<directory>/logs/<name>.log`` and is
stopped by its own pid: SIGTERM, a bounded wait, then SIGKILL.  :meth:`Cluster.kill_worker` and
:meth:`Cluster.kill_router` are crashes (SIGKILL) for failover tests; ``start_*`` starts them again.

**Routers are supervised** as ``Restart=always`` does it (``ops/systemd``): a router that exits by itself (a
crash, or ``utm router`` leaving because its Zenoh no longer routes, ``docs/deployment.md``) is started again
on its port within half a second, at most :data:`RESTART_BURST` times in :data:`RESTART_WINDOW_S` seconds;
after that it stays down and :meth:`Cluster.exited` names it.  A router that exited with status 2 (a refusal:
a bad option, its credential not in force) is not started again (``RestartPreventExitStatus=2``).
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import shutil
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from utm.bus.deployment import BusDir, Credential
from utm.cluster.postgres import ThrowAwayPostgres
from utm.cluster.processes import Child, NotReadyError, free_port
from utm.errors import DomainError

__all__ = ["Cluster", "ClusterSpec", "RouterNode"]

logger = logging.getLogger(__name__)

HOSTS = ("127.0.0.1", "localhost")
"""The names every router's certificate carries (its SANs): the cluster runs on loopback."""

_OURS = ("UTM_DATABASE_URL", "UTM_BUS_DEV", "UTM_BUS_CREDENTIAL", "UTM_ZENOH_MODE", "UTM_ZENOH_LISTEN")
"""Variables of the caller's environment the cluster sets itself for its children (or must not inherit)."""

RESTART_BURST = 5
RESTART_WINDOW_S = 60.0
"""A router that exited by itself is started again at most :data:`RESTART_BURST` times in this many seconds
(systemd's ``StartLimitBurst``/``StartLimitIntervalSec``)."""


@dataclass(frozen=True)
class ClusterSpec:
    """What to start.  ``database_url=None`` starts a throw-away PostgreSQL; ``env`` (``UTM_*``) goes to every
    child after the cluster's own settings; ``worker_args`` are appended to each ``utm monitor --worker``, and
    ``router_args`` to each ``utm router``."""

    workers: int = 2
    routers: int = 2
    database_url: str | None = None
    api: bool = True
    recorder: bool = False
    simulation: bool = False
    airspace: str = "default"
    lat0: float = 47.3977
    lon0: float = 8.5456
    alt0: float = 488.0
    api_port: int = 0
    env: Mapping[str, str] = field(default_factory=dict)
    worker_args: Sequence[str] = ()
    router_args: Sequence[str] = ()
    ready_timeout_s: float = 120.0

    def check(self) -> None:
        if self.routers < 1:
            raise DomainError("routers", f"at least 1 router, got {self.routers}")
        if self.workers < 0:
            raise DomainError("workers", f"must be >= 0, got {self.workers}")
        if self.database_url is not None and not self.database_url.startswith("postgresql"):
            raise DomainError(
                "database",
                "the cluster's registry is PostgreSQL (postgresql+psycopg://...): its processes write it at once",
            )


@dataclass
class RouterNode:
    """One router of the mesh: its port, its credential, its process while running."""

    index: int
    port: int
    credential: Credential
    child: Child | None = None

    @property
    def name(self) -> str:
        return f"router-{self.index + 1}"

    @property
    def endpoint(self) -> str:
        return f"tls/127.0.0.1:{self.port}"


class Cluster:
    """The running cluster; a context manager (``with Cluster(spec, directory) as c``) or :meth:`up`/:meth:`down`."""

    def __init__(self, spec: ClusterSpec, directory: Path) -> None:
        spec.check()
        self.spec = spec
        self.directory = directory.resolve()
        self.logs = self.directory / "logs"
        self.postgres: ThrowAwayPostgres | None = None
        self.database_url = spec.database_url or ""
        self.bus: BusDir | None = None
        self.service: Credential | None = None
        self.admin_key = ""
        self.routers: list[RouterNode] = []
        self.workers: dict[str, Child] = {}
        self.worker_metrics: dict[str, int] = {}
        self.api: Child | None = None
        self.api_url = ""
        self.recorder: Child | None = None
        self._engine: Any = None
        self._watch: Any = None
        self._watch_cm: Any = None
        self._killed: set[str] = set()
        self._lock = threading.RLock()  # the routers' children: the supervisor and the caller both start them
        self._stopping = threading.Event()
        self._supervisor: threading.Thread | None = None
        self.router_restarts: dict[str, list[float]] = {}  # router name -> when it was started again

    # -- context manager -------------------------------------------------------------------------------------
    def __enter__(self) -> Cluster:
        self.up()
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.down()

    # -- start -----------------------------------------------------------------------------------------------
    def up(self) -> None:
        """Start everything in order and wait until each part is ready; on any failure stop what started."""
        try:
            self._up()
        except BaseException:
            self.down()
            raise

    def _up(self) -> None:
        from utm.registry.db import create_engine_for, upgrade_to_head

        self.directory.mkdir(parents=True, exist_ok=True)
        self.logs.mkdir(exist_ok=True)
        t0 = time.monotonic()
        if self.spec.database_url is None:
            self.postgres = ThrowAwayPostgres(self.logs)
            self.postgres.start(self.spec.ready_timeout_s)
            self.database_url = self.postgres.url
        upgrade_to_head(self.database_url)
        self._engine = create_engine_for(self.database_url)
        self._make_bus()
        self.admin_key = self._admin_key()
        logger.info("registry and bus ready in %.1f s", time.monotonic() - t0)
        ports: set[int] = set()
        for k in range(self.spec.routers):
            self.routers.append(RouterNode(k, _distinct_port(ports), self._router_credential(k)))
        for r in self.routers:
            self.start_router(r.index, wait=False)
        for r in self.routers:
            self._wait_router(r)
        logger.info("%d router(s) ready after %.1f s", len(self.routers), time.monotonic() - t0)
        self._supervisor = threading.Thread(target=self._supervise, name="cluster-routers", daemon=True)
        self._supervisor.start()
        self._open_watch()
        for k in range(self.spec.workers):
            self.start_worker(f"w{k + 1}", wait=False)
        if self.spec.api:
            self._start_api(_distinct_port(ports) if self.spec.api_port == 0 else self.spec.api_port)
        if self.spec.recorder:
            self._start_recorder()
        self.wait_workers(set(self.workers))
        if self.api is not None:
            self.api.wait_ready(self._api_healthy, self.spec.ready_timeout_s, what="answer /healthz")
        if self.recorder is not None:
            self.recorder.wait_ready(
                lambda: "recording " in self.recorder.tail(100_000) if self.recorder else False,
                self.spec.ready_timeout_s,
                what="start recording",
            )
        logger.info("cluster ready after %.1f s", time.monotonic() - t0)
        self._write_endpoints()

    def _make_bus(self) -> None:
        from utm.bus.deployment import init_bus, issue_credential, record_shared_router
        from utm.registry.bus_credentials import revoke_credential
        from utm.registry.db import session_factory, unit_of_work

        bus_dir = self.directory / "bus"
        if (bus_dir / "bus.json").exists():
            raise DomainError("directory", f"{self.directory} holds a cluster already: give a new or empty directory")
        self.bus = init_bus(bus_dir, hosts=list(HOSTS), simulation=self.spec.simulation)
        with unit_of_work(session_factory(self._engine)) as s:
            # Each router gets its own credential (_router_credential); the shared router/ one is recorded,
            # revoked and deleted at once, so that only the cluster's routers are the ACL's routers.
            shared = record_shared_router(self.bus, s, label="utm cluster (unused: per-router credentials)")
            revoke_credential(s, shared.common_name)
            self.service = issue_credential(self.bus, s, role="service", label="utm cluster")
        shutil.rmtree(self.bus.router)

    def _router_credential(self, index: int) -> Credential:
        from utm.bus.deployment import issue_credential
        from utm.registry.db import session_factory, unit_of_work

        assert self.bus is not None
        with unit_of_work(session_factory(self._engine)) as s:
            return issue_credential(self.bus, s, role="router", hosts=HOSTS, label=f"utm cluster router-{index + 1}")

    def issue(self, role: str, operator: str | None = None, *, days: float | None = None) -> Credential:
        """A new bus credential (recorded in the registry); the routers accept it after their next reload."""
        from utm.bus.deployment import issue_credential
        from utm.registry.db import session_factory, unit_of_work

        assert self.bus is not None
        with unit_of_work(session_factory(self._engine)) as s:
            return issue_credential(self.bus, s, role=role, operator_id=operator, days=days, label="utm cluster")

    def revoke(self, common_name: str) -> None:
        """Revoke a bus credential (a router's too); every router drops it at its next registry check."""
        from utm.registry.bus_credentials import revoke_credential
        from utm.registry.db import session_factory, unit_of_work

        with unit_of_work(session_factory(self._engine)) as s:
            revoke_credential(s, common_name)

    def wait_acl(self, common_name: str, timeout: float | None = None) -> float:
        """Wait until every running router has loaded an ACL that names ``common_name``; the seconds it took.

        A credential issued (:meth:`issue`) is accepted after each router's next registry check (``--reload-s``).
        """
        return self._wait_routers(lambda names: common_name in names, timeout, f"load {common_name} into its ACL")

    def wait_acl_without(self, common_name: str, timeout: float | None = None) -> float:
        """Wait until no running router's ACL names ``common_name`` (after a revocation); the seconds it took."""
        return self._wait_routers(lambda names: common_name not in names, timeout, f"drop {common_name}")

    def _wait_routers(self, ok: Any, timeout: float | None, what: str) -> float:
        timeout = self.spec.ready_timeout_s if timeout is None else timeout
        t0 = time.monotonic()
        for r in self.routers:
            if r.child is None or not r.child.running:
                continue
            status = self.logs / f"{r.name}.json"

            def loaded(status: Path = status) -> bool:
                try:
                    return bool(ok(set(json.loads(status.read_text())["common_names"])))
                except (OSError, ValueError, KeyError):
                    return False

            r.child.wait_ready(loaded, max(0.0, timeout - (time.monotonic() - t0)), what=what)
        return time.monotonic() - t0

    def sessions(self) -> Any:
        """A SQLAlchemy session factory on the cluster's registry (for set-up in tests: operators, vehicles)."""
        from utm.registry.db import session_factory

        return session_factory(self._engine)

    def _admin_key(self) -> str:
        from utm.registry.db import session_factory, unit_of_work
        from utm.registry.keys import create_api_key

        with unit_of_work(session_factory(self._engine)) as s:
            _, secret = create_api_key(s, role="admin", label="utm cluster")
        path = self.directory / "admin.key"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secret + "\n")
        return str(secret)

    def _env(self, credential: Credential | None, connect: Sequence[str], data: str) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if k not in _OURS}
        env |= {
            "UTM_DATA_DIR": str(self.directory / "data" / data),
            "UTM_DATABASE_URL": self.database_url,
            "UTM_ZENOH_MODE": "client",
            "UTM_ZENOH_LISTEN": "[]",
            "UTM_ZENOH_CONNECT": json.dumps(list(connect)),
            "UTM_AIRSPACE": self.spec.airspace,
            "UTM_AIRSPACE_LAT0": repr(self.spec.lat0),
            "UTM_AIRSPACE_LON0": repr(self.spec.lon0),
            "UTM_AIRSPACE_ALT0": repr(self.spec.alt0),
        }
        if credential is not None:
            env["UTM_BUS_CREDENTIAL"] = str(credential.path)
        return env | dict(self.spec.env)

    def endpoints(self, prefer: int = 0) -> list[str]:
        """Every router's endpoint, router ``prefer`` (mod the count) first and the others after it in order."""
        n = len(self.routers)
        return [self.routers[(prefer + k) % n].endpoint for k in range(n)]

    # -- routers ---------------------------------------------------------------------------------------------
    def start_router(self, index: int, *, wait: bool = True) -> None:
        """Start router ``index`` (again, after :meth:`kill_router`) on its port, linked to every other router."""
        with self._lock:
            self._start_router(index)
        if wait:
            self._wait_router(self.routers[index])

    def _start_router(self, index: int) -> None:
        assert self.bus is not None
        r = self.routers[index]
        if r.child is not None and r.child.running:
            raise DomainError("router", f"{r.name} is running")
        status = self.logs / f"{r.name}.json"
        status.unlink(missing_ok=True)
        cmd = [sys.executable, "-m", "utm", "router", "--bus", str(self.bus.path), "--registry", self.database_url]
        cmd += ["--listen", r.endpoint, "--reload-s", "2", "--status-file", str(status)]
        cmd += ["--credential", str(r.credential.path)]
        for other in self.routers:
            if other.index != index:
                cmd += ["--connect", other.endpoint]
        cmd += list(self.spec.router_args)
        env = {k: v for k, v in os.environ.items() if k not in _OURS} | dict(self.spec.env)
        r.child = Child.start(r.name, cmd, self.logs / f"{r.name}.log", env=env)
        self._killed.discard(r.name)

    def _wait_router(self, r: RouterNode) -> None:
        assert r.child is not None
        status = self.logs / f"{r.name}.json"
        r.child.wait_ready(status.exists, self.spec.ready_timeout_s, what="open its session")

    def kill_router(self, index: int) -> None:
        """SIGKILL router ``index`` (a crash); its clients fail over to the others.  It stays down (the
        supervisor leaves it) until :meth:`start_router`."""
        with self._lock:
            child = self.routers[index].child
            if child is not None:
                self._killed.add(child.name)
                child.kill()

    def restart_routers(self) -> list[str]:
        """Start again every router that exited by itself, within its restart budget; the names started."""
        started = []
        with self._lock:
            now = time.monotonic()
            for r in self.routers:
                if self._stopping.is_set() or r.child is None or r.child.running or r.name in self._killed:
                    continue
                if r.child.proc.returncode == 2:
                    continue  # a refusal (a bad option, its credential not in force): starting again changes nothing
                recent = [t for t in self.router_restarts.get(r.name, []) if now - t < RESTART_WINDOW_S]
                if len(recent) >= RESTART_BURST:
                    continue  # given up: exited() names it
                logger.warning("%s exited (status %s) by itself; starting it again", r.name, r.child.proc.returncode)
                self.router_restarts[r.name] = [*self.router_restarts.get(r.name, []), now]
                self._start_router(r.index)
                started.append(r.name)
        return started

    def _supervise(self) -> None:
        while not self._stopping.wait(0.5):
            try:
                self.restart_routers()
            except Exception:  # a start that failed (no Python, no disk): try again at the next round
                logger.exception("restarting a router failed")

    # -- workers ---------------------------------------------------------------------------------------------
    def start_worker(self, worker_id: str, *, wait: bool = True) -> Child:
        """Start monitor worker ``worker_id`` (``utm monitor --worker``), preferring router ``k`` for ``wK``."""
        if worker_id in self.workers and self.workers[worker_id].running:
            raise DomainError("worker", f"{worker_id} is running")
        k = len(self.workers) if worker_id not in self.workers else list(self.workers).index(worker_id)
        port = self.worker_metrics.get(worker_id) or free_port()
        self.worker_metrics[worker_id] = port
        cmd = [sys.executable, "-m", "utm", "monitor", "--worker", worker_id, "--metrics-port", str(port)]
        cmd += list(self.spec.worker_args)
        env = self._env(self.service, self.endpoints(prefer=k), f"worker-{worker_id}")
        child = Child.start(f"worker-{worker_id}", cmd, self.logs / f"worker-{worker_id}.log", env=env)
        self.workers[worker_id] = child
        self._killed.discard(child.name)
        if wait:
            self.wait_workers({worker_id})
        return child

    def kill_worker(self, worker_id: str) -> None:
        """SIGKILL monitor worker ``worker_id`` (a crash); the others take its regions over."""
        self.workers[worker_id].kill()
        self._killed.add(self.workers[worker_id].name)

    def live_workers(self) -> set[str]:
        """The workers whose liveliness token the cluster sees now (through the mesh)."""
        from utm.wire import keys

        replies = self._watch.liveliness().get(keys.workers_all(self.spec.airspace), timeout=2.0)
        return {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}

    def workers_agree(self, live: set[str]) -> bool:
        """Whether every worker in ``live`` has applied a live set as large (its ``utm_monitor_workers_live``): the
        region assignment has converged, so each region has one owner in every worker's view."""
        import httpx
        from prometheus_client.parser import text_string_to_metric_families

        for wid in live:
            try:
                text = httpx.get(f"http://127.0.0.1:{self.worker_metrics[wid]}/metrics", timeout=2.0).text
            except (httpx.HTTPError, KeyError):
                return False
            seen = [s.value for f in text_string_to_metric_families(text) for s in f.samples
                    if s.name == "utm_monitor_workers_live"]  # fmt: skip
            if seen != [len(live)]:
                return False
        return True

    def wait_workers(self, ids: set[str], timeout: float | None = None) -> float:
        """Wait until every worker in ``ids`` is seen alive and every live worker sees as many (:meth:`workers_agree`);
        the seconds it took."""
        timeout = self.spec.ready_timeout_s if timeout is None else timeout
        t0 = time.monotonic()
        while not (ids <= (live := self.live_workers()) and self.workers_agree(live)):
            for wid in ids:
                if not self.workers[wid].running:
                    w = self.workers[wid]
                    raise NotReadyError(f"{w.name} exited ({w.proc.returncode}) before it was seen alive:\n{w.tail()}")
            if time.monotonic() - t0 > timeout:
                raise NotReadyError(
                    f"workers {sorted(ids)} not all seen alive and agreeing within {timeout:.0f} s"
                    f" (seen alive: {sorted(live)})"
                )
            time.sleep(0.1)
        return time.monotonic() - t0

    def _open_watch(self) -> None:
        from utm.transport import open_session

        assert self.service is not None
        self._watch_cm = open_session(self.client_config(self.service))
        self._watch = self._watch_cm.__enter__()

    def client_config(self, credential: Credential, prefer: int = 0, *, only: bool = False) -> Any:
        """A ``zenoh.Config`` for a client of the cluster's routers with ``credential``: router ``prefer`` first,
        failing over to the others, or (``only``) router ``prefer`` alone."""
        from utm.transport import TlsFiles, build_config

        tls = TlsFiles(ca=credential.ca, cert=credential.cert, key=credential.key)
        connect = self.endpoints(prefer)[:1] if only else self.endpoints(prefer)
        return build_config(mode="client", connect=connect, tls=tls)

    @contextmanager
    def client(self, credential: Credential, prefer: int = 0, *, only: bool = False) -> Iterator[Any]:
        """An open Zenoh client session with ``credential`` (closed after the block); see :meth:`client_config`."""
        from utm.transport import open_session

        with open_session(self.client_config(credential, prefer, only=only)) as session:
            yield session

    # -- the API and the recorder ----------------------------------------------------------------------------
    def _start_api(self, port: int) -> None:
        env = self._env(self.service, self.endpoints(), "api")
        env |= {"UTM_MONITOR_ENABLED": "false", "UTM_AUDIT_ENABLED": "false"} | dict(self.spec.env)
        cmd = [sys.executable, "-m", "utm", "serve", "--host", "127.0.0.1", "--port", str(port)]
        self.api = Child.start("api", cmd, self.logs / "api.log", env=env)
        self.api_url = f"http://127.0.0.1:{port}"

    def _api_healthy(self) -> bool:
        import httpx

        try:
            r = httpx.get(f"{self.api_url}/healthz", timeout=2.0)
        except httpx.HTTPError:
            return False
        return r.status_code == 200 and r.json().get("status") == "ok"

    def _start_recorder(self) -> None:
        cred = self.issue("recorder")
        env = self._env(cred, self.endpoints(), "recorder")
        out = self.directory / "recordings"
        cmd = [sys.executable, "-m", "utm", "record", "--out", str(out), "--registry", self.database_url]
        self.recorder = Child.start("recorder", cmd, self.logs / "recorder.log", env=env)

    def exited(self) -> list[str]:
        """The parts that are not running although nobody stopped them (an empty list while all is well); a
        router that exited by itself is started again first, unless it has used up its restarts."""
        self.restart_routers()
        killed = self._killed
        children = [r.child for r in self.routers if r.child is not None] + list(self.workers.values())
        children += [c for c in (self.api, self.recorder) if c is not None]
        if self.postgres is not None and self.postgres.child is not None:
            children.append(self.postgres.child)
        return [c.name for c in children if not c.running and c.name not in killed]

    # -- what it says about itself ---------------------------------------------------------------------------
    def describe(self) -> dict[str, Any]:
        """The endpoints, credentials and logs, as ``<directory>/cluster.json`` holds them."""
        return {
            "started_at": dt.datetime.now(dt.UTC).isoformat(),
            "directory": str(self.directory),
            "database_url": self.database_url,
            "database": "throw-away PostgreSQL" if self.postgres is not None else "given",
            "api": self.api_url or None,
            "admin_key_file": str(self.directory / "admin.key"),
            "bus": str(self.bus.path) if self.bus else None,
            "credentials": str(self.bus.credentials) if self.bus else None,
            "service_credential": str(self.service.path) if self.service else None,
            "routers": [
                {
                    "name": r.name,
                    "endpoint": r.endpoint,
                    "pid": r.child.pid if r.child else None,
                    "credential": str(r.credential.path),
                    "common_name": r.credential.common_name,
                }
                for r in self.routers
            ],
            "workers": [
                {"id": wid, "pid": c.pid, "metrics": f"http://127.0.0.1:{self.worker_metrics[wid]}/metrics"}
                for wid, c in self.workers.items()
            ],
            "recorder": {"pid": self.recorder.pid, "out": str(self.directory / "recordings")}
            if self.recorder
            else None,
            "airspace": self.spec.airspace,
            "logs": str(self.logs),
        }

    def _write_endpoints(self) -> None:
        (self.directory / "cluster.json").write_text(json.dumps(self.describe(), indent=2) + "\n")

    # -- stop ------------------------------------------------------------------------------------------------
    def down(self, timeout: float = 20.0) -> None:
        """Stop every child in the reverse order of start (API, recorder, workers, routers, PostgreSQL)."""
        self._stopping.set()
        if self._supervisor is not None:
            self._supervisor.join()
            self._supervisor = None
        for child in (self.api, self.recorder):
            if child is not None:
                child.stop(timeout)
        for w in reversed(list(self.workers.values())):
            w.stop(timeout)
        if self._watch_cm is not None:
            try:
                self._watch_cm.__exit__(None, None, None)
            except Exception:  # the session's close must not keep the rest running
                logger.warning("closing the cluster's Zenoh session failed", exc_info=True)
            self._watch_cm = self._watch = None
        for r in reversed(self.routers):
            if r.child is not None:
                r.child.stop(timeout)
        if self._engine is not None:
            self._engine.dispose()
            self._engine = None
        if self.postgres is not None:
            self.postgres.stop(timeout)


def _distinct_port(taken: set[int]) -> int:
    """A free port not handed out already in this start (two asks can get the same freed port)."""
    while True:
        port = free_port()
        if port not in taken:
            taken.add(port)
            return port
