"""A deployment's bus directory: its CA, its router certificate, and the credentials utm issues from it.

Layout of ``DIR`` (``utm bus init DIR``)::

    DIR/bus.json                deployment facts: name, router hosts, simulation or not
    DIR/ca.pem                  the CA certificate (give it to every client)
    DIR/ca.key                  the CA private key (0600; only `utm bus issue` reads it)
    DIR/router/                 the shared router credential (server + client certificate, SANs = hosts)
    DIR/credentials/<CN>/       each issued credential, unless written elsewhere with --out

A mesh's routers may share ``router/`` or each have their own credential
(``utm bus issue DIR --role router --host <its host>``: a server and client
certificate whose SANs are that router's names, ``utm router --credential``).
Either way every router credential in force gets the ACL's ``router``
subject (:func:`mesh_common_names`), and each can be revoked alone.

A credential directory (what ``UTM_BUS_CREDENTIAL`` points at) holds
``ca.pem``, ``cert.pem``, ``key.pem`` (0600) and ``credential.json`` (its
common name, role, operator, serial, validity).  The registry records every
issued credential (:mod:`utm.registry.bus_credentials`), never a private key.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from utm.bus.acl import Identity
from utm.bus.ca import Authority, Leaf, create_ca, issue, load_authority, new_serial, write_private, write_public
from utm.errors import DomainError, NotFoundError
from utm.registry import bus_credentials
from utm.registry.models import BUS_ROLES

__all__ = [
    "DEFAULT_DAYS",
    "BusDir",
    "Credential",
    "common_name_for",
    "identities_in_force",
    "init_bus",
    "issue_credential",
    "load_credential",
    "mesh_common_names",
    "record_shared_router",
]

DEFAULT_DAYS = {
    "operator": 7.0,
    "dashboard": 7.0,
    "simulator": 2.0,
    "service": 90.0,
    "auditor": 30.0,
    "recorder": 90.0,
    "router": 365.0,
}
"""Default validity (days) per role: short for operators, longer for the deployment's own services."""

_PREFIX = {
    "operator": "op",
    "dashboard": "dash",
    "simulator": "sim",
    "service": "service",
    "auditor": "auditor",
    "recorder": "recorder",
    "router": "router",
}


def common_name_for(role: str, operator_id: str | None, serial: str) -> str:
    """``op.<operator>.<serial>``, ``service.<serial>``...: unique per credential, readable in router logs."""
    parts = [_PREFIX[role]] + ([operator_id] if operator_id else []) + [serial]
    return ".".join(parts)


@dataclass(frozen=True)
class Credential:
    """A credential directory: the files a bus client configures TLS from."""

    path: Path
    common_name: str
    role: str
    operator_id: str | None
    serial: str
    not_after: dt.datetime

    @property
    def ca(self) -> Path:
        return self.path / "ca.pem"

    @property
    def cert(self) -> Path:
        return self.path / "cert.pem"

    @property
    def key(self) -> Path:
        return self.path / "key.pem"


def load_credential(path: Path) -> Credential:
    """The credential in directory ``path``; :class:`DomainError` naming ``bus_credential`` if incomplete."""
    meta_file = path / "credential.json"
    try:
        meta = json.loads(meta_file.read_text())
        cred = Credential(
            path=path,
            common_name=str(meta["common_name"]),
            role=str(meta["role"]),
            operator_id=meta.get("operator_id"),
            serial=str(meta["serial"]),
            not_after=dt.datetime.fromisoformat(meta["not_after"]),
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DomainError(
            "bus_credential", f"{path} is not a credential directory from `utm bus issue` ({exc})"
        ) from None
    for f in (cred.ca, cred.cert, cred.key):
        if not f.is_file():
            raise DomainError("bus_credential", f"{path}: {f.name} is missing")
    return cred


def _write_credential(out: Path, ca_pem: bytes, leaf: Leaf, role: str, operator_id: str | None) -> Credential:
    if (out / "key.pem").exists():
        raise DomainError("out", f"{out} already holds a credential; choose another directory")
    out.mkdir(parents=True, exist_ok=True)
    out.chmod(0o700)
    write_public(out / "ca.pem", ca_pem)
    write_public(out / "cert.pem", leaf.cert_pem)
    write_private(out / "key.pem", leaf.key_pem)
    meta = {
        "common_name": leaf.common_name,
        "role": role,
        "operator_id": operator_id,
        "serial": leaf.serial,
        "not_before": leaf.not_before.isoformat(),
        "not_after": leaf.not_after.isoformat(),
    }
    (out / "credential.json").write_text(json.dumps(meta, indent=2) + "\n")
    return load_credential(out)


@dataclass(frozen=True)
class BusDir:
    """An initialised bus directory."""

    path: Path
    name: str
    hosts: tuple[str, ...]
    simulation: bool

    @property
    def ca_cert(self) -> Path:
        return self.path / "ca.pem"

    @property
    def ca_key(self) -> Path:
        return self.path / "ca.key"

    @property
    def router(self) -> Path:
        return self.path / "router"

    @property
    def credentials(self) -> Path:
        return self.path / "credentials"

    @property
    def has_shared_router(self) -> bool:
        """Whether this copy of the bus directory holds the shared ``router/`` credential (a router host that
        has its own credential need not)."""
        return (self.router / "credential.json").is_file()

    @property
    def router_common_name(self) -> str:
        """The common name of the shared router certificate (``router/``); :class:`DomainError` without it."""
        return load_credential(self.router).common_name

    def authority(self) -> Authority:
        return load_authority(self.ca_cert.read_bytes(), self.ca_key.read_bytes())

    @classmethod
    def open(cls, path: Path) -> BusDir:
        """A bus directory made by :func:`init_bus`; :class:`DomainError` naming ``bus`` otherwise."""
        try:
            meta: dict[str, Any] = json.loads((path / "bus.json").read_text())
            bus = cls(path, str(meta["name"]), tuple(meta["hosts"]), bool(meta["simulation"]))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise DomainError("bus", f"{path} is not a bus directory from `utm bus init` ({exc})") from None
        if not bus.ca_cert.is_file():
            raise DomainError("bus", f"{path}: {bus.ca_cert.name} is missing")
        return bus


def init_bus(
    path: Path,
    *,
    hosts: Sequence[str],
    simulation: bool = False,
    name: str = "utm",
    ca_days: float = 3650.0,
    router_days: float = 365.0,
) -> BusDir:
    """Create the CA and the router's credential in ``path`` (which must not hold a bus already)."""
    if not hosts:
        raise DomainError("host", "name at least one host or IP address the router is reached at")
    if (path / "bus.json").exists() or (path / "ca.key").exists():
        raise DomainError("bus", f"{path} already holds a bus; a second CA would orphan every issued credential")
    path.mkdir(parents=True, exist_ok=True)
    ca, ca_key = create_ca(f"{name} bus CA", days=ca_days)
    write_private(path / "ca.key", ca_key)
    write_public(path / "ca.pem", ca.cert_pem)
    leaf = issue(ca, f"router.{new_serial():016x}", server_hosts=hosts, client=True, days=router_days)
    _write_credential(path / "router", ca.cert_pem, leaf, "router", None)
    meta = {"name": name, "hosts": list(hosts), "simulation": simulation}
    (path / "bus.json").write_text(json.dumps(meta, indent=2) + "\n")
    return BusDir.open(path)


def issue_credential(
    bus: BusDir,
    session: Session,
    *,
    role: str,
    operator_id: str | None = None,
    days: float | None = None,
    not_before: dt.datetime | None = None,
    not_after: dt.datetime | None = None,
    out: Path | None = None,
    label: str = "",
    hosts: Sequence[str] = (),
) -> Credential:
    """Issue a client certificate for ``role`` (and ``operator_id``), record it, write its directory.

    A ``router`` credential is a server certificate too, for ``hosts`` (its names or IP addresses, the SANs
    its clients and the other routers check); no other role takes ``hosts``.  The registry row is added to
    ``session`` (the caller's unit of work commits it); the private key goes only to ``out``/``key.pem``
    (0600).
    """
    if role not in BUS_ROLES:
        raise DomainError("role", f"must be one of {', '.join(BUS_ROLES)}, got {role!r}")
    bus_credentials.check_bus_role(role, operator_id)
    if role == "router" and not hosts:
        raise DomainError("host", "a router credential names the host(s) or IP address(es) the router is reached at")
    if role != "router" and hosts:
        raise DomainError("host", f"a {role} credential is a client certificate only: no host names")
    if role == "simulator" and not bus.simulation:
        raise DomainError(
            "role",
            f"{bus.path} is not a simulation deployment (utm bus init --simulation): truth keys do not exist here",
        )
    validity = DEFAULT_DAYS[role] if days is None else days
    if not validity > 0:
        raise DomainError("days", f"must be > 0, got {validity}")
    serial = new_serial()
    hex_serial = f"{serial:016x}"
    cn = common_name_for(role, operator_id, hex_serial)
    leaf = issue(
        bus.authority(),
        cn,
        server_hosts=hosts,
        client=True,
        days=validity,
        not_before=not_before,
        not_after=not_after,
        serial=serial,
    )
    bus_credentials.record_credential(
        session,
        serial=leaf.serial,
        common_name=cn,
        role=role,
        operator_id=operator_id,
        not_before=leaf.not_before,
        not_after=leaf.not_after,
        label=label,
    )
    session.flush()
    return _write_credential(out or bus.credentials / cn, bus.ca_cert.read_bytes(), leaf, role, operator_id)


def identities_in_force(session: Session, *, now: dt.datetime | None = None) -> list[Identity]:
    """The registry's credentials in force at ``now``, as the ACL generator's identities."""
    return [Identity(row.common_name, row.role, row.operator_id) for row in bus_credentials.in_force(session, now=now)]


def record_shared_router(bus: BusDir, session: Session, *, label: str = "utm bus init") -> Credential:
    """Record the bus's shared ``router/`` certificate in the registry (role ``router``), so it can be revoked."""
    cred = load_credential(bus.router)
    bus_credentials.record_credential(
        session,
        serial=cred.serial,
        common_name=cred.common_name,
        role="router",
        operator_id=None,
        not_before=_not_before(cred),
        not_after=cred.not_after,
        label=label,
    )
    session.flush()
    return cred


def _not_before(cred: Credential) -> dt.datetime:
    meta = json.loads((cred.path / "credential.json").read_text())
    return dt.datetime.fromisoformat(meta["not_before"])


def mesh_common_names(bus: BusDir, session: Session) -> list[str]:
    """Router common names the ACL must add to the registry's router credentials in force (the ``routers``
    argument of :func:`utm.bus.acl.access_control`): the shared ``router/`` certificate of a bus made before
    router credentials were recorded (no registry row for it), else none; a recorded one is in force or not
    like any other credential.  A copy of the bus directory without ``router/`` (a router host with its own
    credential) adds none."""
    if not bus.has_shared_router:
        return []
    shared = bus.router_common_name
    try:
        bus_credentials.find_credential(session, shared)
    except NotFoundError:
        return [shared]
    return []
