"""Key expressions of the service's Zenoh key space, version ``v1``, per airspace.

::

    utm/v1/<airspace>/state/<vehicle_id>              VehicleState, one vehicle
    utm/v1/<airspace>/batch/<fleet>                   StateBatch, a fleet gateway
    utm/v1/<airspace>/alerts/<ownship>/<obstacle>     Alert, directed pair (obstacle "_" = none)
    utm/v1/<airspace>/links/<vehicle_id>              LinkReport, measured link of a broadcaster
    utm/v1/<airspace>/truth/<vehicle_id>              VehicleState, ground truth (simulation only)

The truth keys exist so a simulation can be recorded and audited against
what really happened; the monitor never subscribes to them for decisions.

Every variable part is one chunk matching :data:`utm.wire.messages.ID_PATTERN`
(so no ``/``, ``*``, ``$``, ``?``, ``#``, and no leading ``@``); builders
raise :class:`InvalidKeyError` otherwise, so a hostile id can never widen a
subscription or publish outside its key.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final, Literal

from utm.errors import DomainError
from utm.wire.messages import ID_PATTERN

__all__ = [
    "ALERTS",
    "BATCH",
    "KINDS",
    "LINKS",
    "NO_OBSTACLE",
    "PREFIX",
    "STATE",
    "TRUTH",
    "VERSION",
    "InvalidKeyError",
    "KeyKind",
    "ParsedKey",
    "airspace_all",
    "alert_key",
    "alerts_all",
    "alerts_for_ownship",
    "batch_key",
    "batches_all",
    "check_chunk",
    "link_key",
    "links_all",
    "parse_key",
    "state_key",
    "states_all",
    "truth_all",
    "truth_key",
]

PREFIX: Final = "utm"
VERSION: Final = "v1"
STATE: Final = "state"
BATCH: Final = "batch"
ALERTS: Final = "alerts"
LINKS: Final = "links"
TRUTH: Final = "truth"
KeyKind = Literal["state", "batch", "alerts", "links", "truth"]
KINDS: Final[tuple[str, ...]] = (STATE, BATCH, ALERTS, LINKS, TRUTH)

NO_OBSTACLE: Final = "_"
"""Obstacle chunk of an alert about the ownship alone; never a valid id (ids start alphanumeric)."""

_CHUNK = re.compile(ID_PATTERN)


class InvalidKeyError(DomainError):
    """A key-expression chunk or a received key outside the ``utm/v1`` key space."""


def check_chunk(field: str, value: str) -> str:
    """Return ``value`` if it is a safe single chunk (:data:`ID_PATTERN`), else raise :class:`InvalidKeyError`."""
    if not isinstance(value, str) or _CHUNK.fullmatch(value) is None:
        raise InvalidKeyError(field, f"{value!r} is not a key chunk matching {ID_PATTERN}")
    return value


def _base(airspace: str) -> str:
    return f"{PREFIX}/{VERSION}/{check_chunk('airspace', airspace)}"


def state_key(airspace: str, vehicle_id: str) -> str:
    """``utm/v1/<airspace>/state/<vehicle_id>``."""
    return f"{_base(airspace)}/{STATE}/{check_chunk('vehicle_id', vehicle_id)}"


def batch_key(airspace: str, fleet: str) -> str:
    """``utm/v1/<airspace>/batch/<fleet>``."""
    return f"{_base(airspace)}/{BATCH}/{check_chunk('fleet', fleet)}"


def alert_key(airspace: str, ownship_id: str, obstacle_id: str | None) -> str:
    """``utm/v1/<airspace>/alerts/<ownship>/<obstacle>``; ``obstacle_id=None`` gives the chunk ``_``."""
    obstacle = NO_OBSTACLE if obstacle_id is None else check_chunk("obstacle_id", obstacle_id)
    return f"{_base(airspace)}/{ALERTS}/{check_chunk('ownship_id', ownship_id)}/{obstacle}"


def link_key(airspace: str, vehicle_id: str) -> str:
    """``utm/v1/<airspace>/links/<vehicle_id>``."""
    return f"{_base(airspace)}/{LINKS}/{check_chunk('vehicle_id', vehicle_id)}"


def truth_key(airspace: str, vehicle_id: str) -> str:
    """``utm/v1/<airspace>/truth/<vehicle_id>`` (simulation ground truth)."""
    return f"{_base(airspace)}/{TRUTH}/{check_chunk('vehicle_id', vehicle_id)}"


def states_all(airspace: str) -> str:
    """Subscription to every vehicle's broadcasts: ``utm/v1/<airspace>/state/*``."""
    return f"{_base(airspace)}/{STATE}/*"


def batches_all(airspace: str) -> str:
    """Subscription to every fleet gateway: ``utm/v1/<airspace>/batch/*``."""
    return f"{_base(airspace)}/{BATCH}/*"


def alerts_all(airspace: str) -> str:
    """Subscription to every alert: ``utm/v1/<airspace>/alerts/*/*``."""
    return f"{_base(airspace)}/{ALERTS}/*/*"


def alerts_for_ownship(airspace: str, ownship_id: str) -> str:
    """Alerts where ``ownship_id`` is the ownship: ``utm/v1/<airspace>/alerts/<ownship>/*``."""
    return f"{_base(airspace)}/{ALERTS}/{check_chunk('ownship_id', ownship_id)}/*"


def links_all(airspace: str) -> str:
    """Subscription to every link report: ``utm/v1/<airspace>/links/*``."""
    return f"{_base(airspace)}/{LINKS}/*"


def truth_all(airspace: str) -> str:
    """Subscription to every truth key: ``utm/v1/<airspace>/truth/*``."""
    return f"{_base(airspace)}/{TRUTH}/*"


def airspace_all(airspace: str) -> str:
    """Everything in the airspace (recorder): ``utm/v1/<airspace>/**``."""
    return f"{_base(airspace)}/**"


@dataclass(frozen=True, slots=True)
class ParsedKey:
    """A received key split into its parts.

    ``ids`` is ``(vehicle_id,)`` for state/links/truth, ``(fleet,)`` for
    batch and ``(ownship_id, obstacle_id)`` for alerts, where
    ``obstacle_id`` is ``None`` for the ``_`` chunk.
    """

    airspace: str
    kind: KeyKind
    ids: tuple[str | None, ...]


_ARITY: Final = {STATE: 1, BATCH: 1, ALERTS: 2, LINKS: 1, TRUTH: 1}


def parse_key(key: str) -> ParsedKey:
    """Split a concrete received key (no wildcards) or raise :class:`InvalidKeyError`."""
    parts = str(key).split("/")
    if len(parts) < 5 or parts[0] != PREFIX or parts[1] != VERSION:
        raise InvalidKeyError("key", f"{key!r} is not in the {PREFIX}/{VERSION} key space")
    airspace, kind, ids = parts[2], parts[3], parts[4:]
    check_chunk("airspace", airspace)
    if kind not in _ARITY:
        raise InvalidKeyError("key", f"{key!r}: unknown kind {kind!r}, expected one of {KINDS}")
    if len(ids) != _ARITY[kind]:
        raise InvalidKeyError("key", f"{key!r}: kind {kind!r} takes {_ARITY[kind]} id chunk(s), got {len(ids)}")
    if kind == ALERTS:
        ownship = check_chunk("ownship_id", ids[0])
        obstacle = None if ids[1] == NO_OBSTACLE else check_chunk("obstacle_id", ids[1])
        return ParsedKey(airspace, "alerts", (ownship, obstacle))
    return ParsedKey(airspace, kind, (check_chunk("id", ids[0]),))  # type: ignore[arg-type]
