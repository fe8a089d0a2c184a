"""A Zenoh router whose access control follows the registry: it reloads when the credentials in force change.

Zenoh 1.10 reads ``access_control`` once, when a session opens; neither
the Python API nor the admin space can swap it in a running router.  So
:class:`ReloadingRouter` polls the registry every ``poll_s`` seconds,
regenerates the ACL (:func:`utm.bus.acl.access_control`) and, when its
fingerprint changed (a credential issued, revoked or expired; an operator
deleted), **closes the router session and opens a new one on the same
endpoints**.  Clients (``mode: client``) reconnect by themselves and
re-declare their subscriptions; a revoked credential's open sessions are
dropped with the old session and, reconnecting, match no subject.

A **mesh** (``connect``: the other routers' ``tls/`` endpoints): each
router presents its own credential (``credential``, from ``utm bus issue
--role router --host <its host>``) or the bus's shared ``router/`` one,
mutual TLS between routers, and the ACL gives every router credential in
force the ``router`` subject, which may forward everything
(:func:`utm.bus.acl.access_control`).  A revoked router credential leaves
that subject at each router's next reload, so the others stop forwarding
to and from it.  A router retries its ``connect`` endpoints forever, so a
restarted peer is linked again.

The gap (no routing between the close and the clients' reconnection) is
measured by ``tests/bus/test_router_reload.py`` and written in
``docs/bus.md``; every reload logs how long the router itself took.

**One router of a mesh at a time** (``stagger_s``): a router reloads a changed
ACL ``k · stagger_s`` seconds after it first read it, ``k`` being its own
common name's place in the ACL's sorted ``router`` subject; so while one
router reloads the others route, and its clients fail over to them instead
of every client of the mesh losing every router at once.  Routers sharing the
bus's ``router/`` credential all have place 0 (they reload together).

**A router that no longer routes exits** (:class:`RoutingBrokenError`): every poll
it first checks, with a :class:`utm.transport.probe.RoutingProbe`, that it
hears itself and every router it is linked to that answered before (a panic
inside Zenoh can leave the process up and routing nothing,
``docs/deployment.md``).  **A router whose own credential is no
longer in force stops** (:class:`DomainError` naming ``credential``): revoked,
it would otherwise keep serving its own clients, cut off from the mesh.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import socket
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh
from sqlalchemy.exc import SQLAlchemyError

from utm.bus.acl import Identity, access_control, fingerprint
from utm.bus.deployment import BusDir, Credential, identities_in_force, mesh_common_names
from utm.errors import DomainError
from utm.registry.db import create_engine_for, session_factory
from utm.transport.probe import RoutingProbe, stable_zid
from utm.transport.zenoh_session import TlsFiles, build_config

__all__ = ["ReloadingRouter", "RoutingBrokenError", "mesh_names", "reload_place", "router_config"]

logger = logging.getLogger(__name__)


def router_config(
    bus: BusDir,
    listen: Sequence[str],
    acl: dict[str, Any],
    connect: Sequence[str] = (),
    credential: Credential | None = None,
) -> zenoh.Config:
    """A router's configuration: TLS listen endpoints, mutual TLS with the bus CA, and ``acl``.

    It presents ``credential`` (its own router credential) or, without one, the bus's shared ``router/``."""
    for endpoint in listen:
        if not endpoint.startswith("tls/"):
            raise DomainError("listen", f"{endpoint!r}: a secured router listens on tls/<host>:<port> only")
    if credential is None:
        if not bus.has_shared_router:
            raise DomainError("credential", f"{bus.path} has no router/ credential: give the router's own")
        tls = TlsFiles(ca=bus.ca_cert, cert=bus.router / "cert.pem", key=bus.router / "key.pem")
    else:
        tls = TlsFiles(ca=bus.ca_cert, cert=credential.cert, key=credential.key)
    return build_config(mode="router", listen=listen, connect=connect, tls=tls, access_control=acl)


class RoutingBrokenError(RuntimeError):
    """The router no longer routes, for itself (Zenoh panicked under it) or across its mesh: the process must go."""


def mesh_names(acl: dict[str, Any]) -> list[str]:
    """The common names of ``acl``'s ``router`` subject (sorted): every router credential in force."""
    return next((list(s["cert_common_names"]) for s in acl["subjects"] if s["id"] == "router"), [])


def reload_place(acl: dict[str, Any], common_name: str) -> int:
    """A router's place in its mesh's reload order: its common name's index in ``acl``'s ``router`` subject
    (sorted), 0 if it is not there (a revoked router reloads at once, out of the mesh)."""
    names = mesh_names(acl)
    return names.index(common_name) if common_name in names else 0


class ReloadingRouter:
    """Run a secured router for ``bus`` on ``listen``, reloading it when the registry's ACL changes."""

    def __init__(
        self,
        bus: BusDir,
        listen: Sequence[str],
        registry_url: str,
        *,
        poll_s: float = 2.0,
        stagger_s: float = 0.0,
        status_file: Path | None = None,
        connect: Sequence[str] = (),
        credential: Credential | None = None,
    ) -> None:
        if not poll_s > 0:
            raise DomainError("reload_s", f"must be > 0, got {poll_s}")
        if not stagger_s >= 0:
            raise DomainError("reload_stagger_s", f"must be >= 0, got {stagger_s}")
        self.bus = bus
        self.listen = list(listen)
        self.connect = list(connect)
        for endpoint in self.connect:
            if not endpoint.startswith("tls/"):
                raise DomainError("connect", f"{endpoint!r}: routers of a mesh link over tls/<host>:<port> only")
        self.poll_s = poll_s
        self.stagger_s = stagger_s
        self.status_file = status_file
        self.generation = 0
        self.credential = credential
        if credential is not None and credential.role != "router":
            raise DomainError("credential", f"{credential.path} is a {credential.role} credential, not a router's")
        self._engine = create_engine_for(registry_url)
        self._sessions = session_factory(self._engine)
        router_config(bus, self.listen, self._acl([], []), self.connect, credential)  # validates early

    @property
    def common_name(self) -> str:
        """The common name this router presents: its own credential's, or the bus's shared ``router/``."""
        return self.credential.common_name if self.credential is not None else self.bus.router_common_name

    def check_credential(self, acl: dict[str, Any] | None = None) -> None:
        """:class:`DomainError` naming ``credential`` unless the router's own credential is in force in ``acl``
        (default: the registry's now), whose ``router`` subject lists every router credential in force (and
        the shared certificate of a bus that does not record it, in force while the CA is)."""
        if self.common_name not in mesh_names(self.current_acl() if acl is None else acl):
            raise DomainError(
                "credential",
                f"the router's credential {self.common_name} is not in force (revoked, expired or unknown)",
            )

    def current_acl(self) -> dict[str, Any]:
        """The ACL the registry asks for now."""
        with self._sessions() as s:
            return self._acl(identities_in_force(s), mesh_common_names(self.bus, s))

    def _acl(self, identities: list[Identity], routers: list[str]) -> dict[str, Any]:
        return access_control(identities, simulation=self.bus.simulation, routers=routers)

    def _open(self, acl: dict[str, Any]) -> zenoh.Session:
        conf = router_config(self.bus, self.listen, acl, self.connect, self.credential)
        # One Zenoh id across reloads (its peers' probes remember that it answered), distinct per router: its
        # common name (shared by every router of the bus's router/ credential), host and endpoints.
        conf.insert_json5("id", json.dumps(stable_zid(self.common_name, socket.gethostname(), self.listen)))
        deadline = time.monotonic() + 10.0
        while True:  # the old session's listening socket may take a moment to be released
            try:
                return zenoh.open(conf)
            except zenoh.ZError:
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.05)

    def _write_status(self, acl: dict[str, Any], took_s: float, zid: str) -> None:
        names = sorted(n for subject in acl["subjects"] for n in subject["cert_common_names"])
        logger.info(
            "router ACL generation %d (%s): %d subject(s), %d credential(s) in force; opened in %.3f s",
            self.generation,
            fingerprint(acl),
            len(acl["subjects"]),
            len(names),
            took_s,
        )
        if self.status_file is None:
            return
        status = {
            "generation": self.generation,
            "zid": zid,
            "fingerprint": fingerprint(acl),
            "common_names": names,
            "listen": self.listen,
            "connect": self.connect,
            "opened_at": dt.datetime.now(dt.UTC).isoformat(),
            "open_s": took_s,
        }
        tmp = self.status_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(status, indent=2) + "\n")
        os.replace(tmp, self.status_file)

    def run(self, stop: threading.Event, *, run_for: float | None = None) -> None:
        """Serve until ``stop`` is set (or ``run_for`` seconds pass), reloading on every ACL change in this
        router's turn; :class:`RoutingBrokenError` (the session left open: closing it may panic too) when its own
        session stops routing."""
        deadline = None if run_for is None else time.monotonic() + run_for
        acl = self.current_acl()
        t0 = time.monotonic()
        session = self._open(acl)
        self.generation = 1
        self._write_status(acl, time.monotonic() - t0, str(session.zid()))
        probe = RoutingProbe(session)
        due: float | None = None  # when the changed ACL read is loaded here (this router's turn in the mesh)
        broken = False
        try:
            while not stop.wait(self.poll_s if due is None else min(self.poll_s, max(0.0, due - time.monotonic()))):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                reason = probe.check()
                if reason is not None:
                    broken = True
                    raise RoutingBrokenError(f"router {session.zid()} (ACL generation {self.generation}): {reason}")
                try:
                    new = self.current_acl()
                except SQLAlchemyError as exc:  # the registry is away: keep routing with the rules we have
                    logger.warning("registry unreadable, keeping ACL generation %d: %s", self.generation, exc)
                    continue
                self.check_credential(new)  # revoked or expired: DomainError, the router stops (status 2)
                if fingerprint(new) == fingerprint(acl):
                    due = None
                    continue
                if due is None:
                    place = reload_place(new, self.common_name)
                    due = time.monotonic() + place * self.stagger_s
                    if place:
                        logger.info("ACL changed (%s); reloading in %.1f s, place %d in the mesh's order",
                                    fingerprint(new), place * self.stagger_s, place)  # fmt: skip
                if time.monotonic() < due:
                    continue
                due = None
                t0 = time.monotonic()
                session.close()  # type: ignore[no-untyped-call]  # untyped in zenoh stubs
                session = self._open(new)
                acl = new
                self.generation += 1
                self._write_status(acl, time.monotonic() - t0, str(session.zid()))
                probe = RoutingProbe(session)
        finally:
            if not broken:
                session.close()  # type: ignore[no-untyped-call]
            self._engine.dispose()
