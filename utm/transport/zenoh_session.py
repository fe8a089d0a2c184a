"""The one place that turns settings into a ``zenoh.Config`` and opens (and always closes) a session.

Deployment shapes:

- **peer** (default): the embedded service and tests.  Multicast scouting is
  off (no surprise peers on a shared network, no UDP multicast in CI); every
  link is an explicit ``listen``/``connect`` endpoint such as
  ``tcp/127.0.0.1:7447``.
- **client**: a process that reaches the airspace through Zenoh routers,
  listed in ``connect``.
- **router**: ``utm router`` (ops/zenoh/router.json5, or ``--bus DIR``:
  TLS, mutual TLS and access control generated from the registry).

Security (``docs/bus.md``): with ``tls`` (:class:`TlsFiles`) every link is
TLS and, given a certificate, mutual TLS; a router adds ``access_control``.
:func:`require_secure_bus` is what ``utm serve``/``monitor``/``record`` call
first: in a deployment they are clients of the routers over TLS with a
credential, and refuse anything else unless told it is a development run.

A Python process with an open subscriber can hang at interpreter exit, so
sessions are only opened through :func:`open_session`, which closes them on
every path out of the ``with`` block.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

import zenoh

from utm.errors import DomainError
from utm.settings import Settings

__all__ = [
    "TlsFiles",
    "ZenohMode",
    "build_config",
    "config_from_settings",
    "load_config_file",
    "open_session",
    "require_secure_bus",
    "tls_from_settings",
]

logger = logging.getLogger(__name__)

ZenohMode = Literal["peer", "client", "router"]
_MODES: Final = ("peer", "client", "router")
# <protocol>/<address>[#<config>]; the protocol list is Zenoh's link protocols.
_CLIENT_RETRY: Final = {"period_init_ms": 100, "period_max_ms": 2000, "period_increase_factor": 2}
_ENDPOINT: Final = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/[^\s/].*$")


def _check_endpoints(field: str, endpoints: Sequence[str]) -> list[str]:
    checked = []
    for endpoint in endpoints:
        if not isinstance(endpoint, str) or _ENDPOINT.fullmatch(endpoint) is None:
            raise DomainError(field, f"{endpoint!r} is not a Zenoh endpoint like 'tcp/127.0.0.1:7447'")
        checked.append(endpoint)
    return checked


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for Zenoh's TLS links: the CA that signs every peer, and this side's certificate and key.

    With ``cert``/``key`` the link is mutual TLS (the other side checks this
    side's certificate too); a router's ACL matches its common name.
    """

    ca: Path
    cert: Path | None = None
    key: Path | None = None

    def section(self, mode: str) -> dict[str, Any]:
        """The ``transport/link/tls`` section for a session in ``mode``."""
        tls: dict[str, Any] = {"root_ca_certificate": str(self.ca)}
        if self.cert is not None and self.key is not None:
            tls |= {"enable_mtls": True, "connect_certificate": str(self.cert), "connect_private_key": str(self.key)}
            if mode != "client":  # routers and peers also accept links: the same certificate serves both ends
                tls |= {"listen_certificate": str(self.cert), "listen_private_key": str(self.key)}
        return tls


def build_config(
    *,
    mode: ZenohMode = "peer",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    multicast_scouting: bool = False,
    tls: TlsFiles | None = None,
    access_control: dict[str, Any] | None = None,
) -> zenoh.Config:
    """A ``zenoh.Config`` for ``mode`` with explicit endpoints and multicast scouting off by default.

    ``listen``/``connect`` are Zenoh endpoints (``tcp/127.0.0.1:7447``); an
    empty ``listen`` means listening nowhere (not Zenoh's default of every
    interface).  ``tls`` configures the TLS links (``tls/`` endpoints);
    ``access_control`` is a router's ACL section (:mod:`utm.bus.acl`).  A
    client needs at least one ``connect`` endpoint (its routers), a router at
    least one ``listen`` endpoint.  Raises
    :class:`utm.errors.DomainError` naming the bad field.
    """
    if mode not in _MODES:
        raise DomainError("zenoh_mode", f"{mode!r} is not one of {_MODES}")
    listen_ = _check_endpoints("zenoh_listen", listen)
    connect_ = _check_endpoints("zenoh_connect", connect)
    if mode == "client" and not connect_:
        raise DomainError("zenoh_connect", "client mode needs at least one router endpoint to connect to")
    if mode == "router" and not listen_:
        raise DomainError("zenoh_listen", "a router needs at least one endpoint to listen on")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    # Always explicit: Zenoh's own default would listen on every interface (tcp/[::]:0 for a peer).
    conf.insert_json5("listen/endpoints", json.dumps(listen_))
    conf.insert_json5("connect/endpoints", json.dumps(connect_))
    if mode == "client" or (mode == "router" and connect_):
        # Reconnect to a restarted or reloading router within 0.1 s (Zenoh's default first retry is after 1 s);
        # `utm router --bus` reopens its session whenever the ACL changes (docs/bus.md, "Reload"). A router
        # of a mesh relinks to a restarted peer as fast.
        conf.insert_json5("connect/retry", json.dumps(_CLIENT_RETRY))
    if tls is not None:
        conf.insert_json5("transport/link/tls", json.dumps(tls.section(mode)))
    if access_control is not None:
        conf.insert_json5("access_control", json.dumps(access_control))
    return conf


def tls_from_settings(settings: Settings) -> TlsFiles | None:
    """The TLS files of ``settings.bus_credential`` (a directory from ``utm bus issue``), if set."""
    if settings.bus_credential is None:
        return None
    from utm.bus.deployment import load_credential

    cred = load_credential(settings.bus_credential)
    return TlsFiles(ca=cred.ca, cert=cred.cert, key=cred.key)


def config_from_settings(settings: Settings) -> zenoh.Config:
    """:func:`build_config` from ``settings.zenoh_mode``, ``zenoh_listen``, ``zenoh_connect``, ``bus_credential``."""
    return build_config(
        mode=settings.zenoh_mode,
        listen=settings.zenoh_listen,
        connect=settings.zenoh_connect,
        tls=tls_from_settings(settings),
    )


_SECURE_LINKS: Final = ("tls/", "quic/")


def require_secure_bus(settings: Settings, what: str, roles: Sequence[str] = ()) -> None:
    """Refuse an unauthenticated bus for ``what`` (``utm serve``...) unless ``settings.bus_dev``.

    A session with no endpoint at all (nothing configured) is no bus and is
    let through.  In a deployment the process is a **client of the routers** only: mode
    ``client``, no listen endpoint (no multicast scouting either, see
    :func:`build_config`), every connect endpoint TLS, and a credential
    (``UTM_BUS_CREDENTIAL``) so the router's mutual TLS and ACL know who it
    is.  Raises :class:`DomainError` (field ``bus``) saying what is missing
    and how to proceed; a development run (``UTM_BUS_DEV=1``/``--dev``) is
    let through with a warning.  A credential that is given is checked even
    then: it must be a credential directory, not expired, and of one of
    ``roles`` (if any): a service run with an operator's credential would be
    denied its alerts by the router without a word.
    """
    if settings.bus_credential is not None:
        import datetime as dt

        from utm.bus.deployment import load_credential

        cred = load_credential(settings.bus_credential)
        if cred.not_after <= dt.datetime.now(dt.UTC):
            raise DomainError("bus_credential", f"{cred.common_name} expired at {cred.not_after.isoformat()}")
        if roles and cred.role not in roles:
            raise DomainError(
                "bus_credential", f"{what} needs a {' or '.join(roles)} credential; {cred.common_name} is {cred.role}"
            )
    if settings.bus_credential is None and not settings.zenoh_listen and not settings.zenoh_connect:
        # No endpoint at all: a session nobody can reach and that reaches nobody (the API alone, a laptop).
        logger.info("%s: no Zenoh endpoint configured: no bus, nothing will be received or published", what)
        return
    problems = []
    if settings.bus_credential is None:
        problems.append("no bus credential (UTM_BUS_CREDENTIAL, a directory from `utm bus issue`)")
    if settings.zenoh_mode != "client":
        problems.append(f"Zenoh mode {settings.zenoh_mode!r} (a deployment's services are clients of the routers)")
    if settings.zenoh_listen:
        problems.append(f"listening on {settings.zenoh_listen} (clients of the routers accept no links)")
    if not settings.zenoh_connect:
        problems.append("no router to connect to (UTM_ZENOH_CONNECT)")
    plain = [e for e in settings.zenoh_connect if not e.startswith(_SECURE_LINKS)]
    if plain:
        problems.append(f"unencrypted endpoints {plain} (use tls/<router>:<port>)")
    if not problems:
        return
    if settings.bus_dev:
        logger.warning("%s: development bus, unauthenticated (%s)", what, "; ".join(problems))
        return
    raise DomainError(
        "bus",
        f"{what} refuses an unauthenticated bus: {'; '.join(problems)}. Anyone who reaches such a bus can put"
        " any vehicle's state. In a deployment run it as a client of the routers: UTM_ZENOH_MODE=client"
        " UTM_ZENOH_CONNECT='[\"tls/<router>:7447\"]' UTM_BUS_CREDENTIAL=<dir from `utm bus issue`>"
        " (docs/bus.md). For a local development run set UTM_BUS_DEV=1 or pass --dev.",
    )


def load_config_file(path: Path) -> zenoh.Config:
    """A ``zenoh.Config`` from a JSON5 file (e.g. ``ops/zenoh/router.json5``); DomainError if unreadable."""
    if not path.is_file():
        raise DomainError("config", f"{path} does not exist")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise DomainError("config", f"{path}: {exc}") from None


@contextmanager
def open_session(config: zenoh.Config | Settings) -> Iterator[zenoh.Session]:
    """Open a Zenoh session for the ``with`` block and close it however the block ends.

    Accepts a ready ``zenoh.Config`` (from :func:`build_config`) or the
    service :class:`~utm.settings.Settings`.
    """
    conf = config_from_settings(config) if isinstance(config, Settings) else config
    session = zenoh.open(conf)
    logger.debug("zenoh session %s open", session.zid())
    try:
        yield session
    finally:
        session.close()  # type: ignore[no-untyped-call]  # untyped in zenoh stubs
        logger.debug("zenoh session closed")
