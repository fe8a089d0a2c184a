"""The one place that turns settings into a ``zenoh.Config`` and opens (and always closes) a session.

Deployment shapes:

- **peer** (default): the embedded service and tests.  Multicast scouting is
  off (no surprise peers on a shared network, no UDP multicast in CI); every
  link is an explicit ``listen``/``connect`` endpoint such as
  ``tcp/127.0.0.1:7447``.
- **client**: a process that reaches the airspace through Zenoh routers,
  listed in ``connect``.
- **router**: ``utm router`` (ops/zenoh/router.json5).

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
from pathlib import Path
from typing import Final, Literal

import zenoh

from utm.errors import DomainError
from utm.settings import Settings

__all__ = ["ZenohMode", "build_config", "config_from_settings", "load_config_file", "open_session"]

logger = logging.getLogger(__name__)

ZenohMode = Literal["peer", "client", "router"]
_MODES: Final = ("peer", "client", "router")
# <protocol>/<address>[#<config>]; the protocol list is Zenoh's link protocols.
_ENDPOINT: Final = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/[^\s/].*$")


def _check_endpoints(field: str, endpoints: Sequence[str]) -> list[str]:
    checked = []
    for endpoint in endpoints:
        if not isinstance(endpoint, str) or _ENDPOINT.fullmatch(endpoint) is None:
            raise DomainError(field, f"{endpoint!r} is not a Zenoh endpoint like 'tcp/127.0.0.1:7447'")
        checked.append(endpoint)
    return checked


def build_config(
    *,
    mode: ZenohMode = "peer",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    multicast_scouting: bool = False,
) -> zenoh.Config:
    """A ``zenoh.Config`` for ``mode`` with explicit endpoints and multicast scouting off by default.

    ``listen``/``connect`` are Zenoh endpoints (``tcp/127.0.0.1:7447``); an
    empty ``listen`` means listening nowhere (not Zenoh's default of every
    interface).  A client needs at least one ``connect`` endpoint (its
    routers), a router at least one ``listen`` endpoint.  Raises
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
    return conf


def config_from_settings(settings: Settings) -> zenoh.Config:
    """:func:`build_config` from ``settings.zenoh_mode``, ``zenoh_listen``, ``zenoh_connect``."""
    return build_config(mode=settings.zenoh_mode, listen=settings.zenoh_listen, connect=settings.zenoh_connect)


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
