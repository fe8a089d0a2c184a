"""Key expressions of the service's Zenoh key space, version ``v2``, per airspace.

::

    utm/v2/<airspace>/state/<operator>/<vehicle_id>            VehicleState, one vehicle
    utm/v2/<airspace>/batch/<operator>/<fleet>                 StateBatch, a fleet gateway
    utm/v2/<airspace>/alerts/<operator>/<ownship>/<obstacle>   Alert, directed pair (obstacle "_" = none)
    utm/v2/<airspace>/links/<operator>/<vehicle_id>            LinkReport, measured link of a broadcaster
    utm/v2/<airspace>/truth/<operator>/<vehicle_id>            VehicleState, ground truth (simulation only)

``<operator>`` is the registry's operator of the vehicle (for alerts: of
the ownship).  It is in the key so that a router's access control needs one
rule per operator, never one per vehicle: a new vehicle, a transfer or a
deletion changes no router rule (``docs/wire.md``, "Who may put what").
The monitor checks that the vehicle of a state belongs to the operator of
its key (``docs/monitor.md``).

The truth keys exist so a simulation can be recorded and audited against
what really happened; the monitor never subscribes to them for decisions.

Every variable part is one chunk matching :data:`utm.wire.messages.ID_PATTERN`
(so no ``/``, ``*``, ``$``, ``?``, ``#``, and no leading ``@``); builders
raise :class:`InvalidKeyError` otherwise, so a hostile id can never widen a
subscription or publish outside its key.

Version ``v3`` (beside v2, opt-in: monitor workers, ``docs/monitor.md`` "Tiles and workers") adds the
tile of the state's position to the *input* keys only, after the operator, so the router's access
control stays one rule per operator (``utm/v3/*/state/<op>/**``)::

    utm/v3/<airspace>/state/<operator>/<region>/<tile>/<vehicle_id>   VehicleState
    utm/v3/<airspace>/batch/<operator>/<region>/<tile>/<fleet>        StateBatch, the fleet's states in one tile
    utm/v3/<airspace>/workers/<worker_id>                             liveliness token of a monitor worker

``<tile>`` is the H3 cell (resolution 8) of the position, ``<region>`` its parent (resolution 5),
:mod:`utm.wire.tiles`.  Alerts and link reports keep their v2 keys: their subscribers see no change.

Version ``v1`` (no operator chunk) is no longer published or subscribed;
:func:`parse_v1_key` and :func:`upgrade_v1_key` read the keys (MCAP topics)
of recordings made with it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final, Literal

from utm.errors import DomainError
from utm.wire.messages import ID_PATTERN
from utm.wire.tiles import is_region, is_tile, region_of

__all__ = [
    "ALERTS",
    "BATCH",
    "KINDS",
    "LINKS",
    "NO_OBSTACLE",
    "PREFIX",
    "STATE",
    "TILED_KINDS",
    "TRUTH",
    "V1",
    "V3",
    "VERSION",
    "WORKERS",
    "InvalidKeyError",
    "KeyKind",
    "ParsedKey",
    "airspace_all",
    "airspace_all_v3",
    "alert_key",
    "alerts_all",
    "alerts_for_operator",
    "alerts_for_ownship",
    "batch_key",
    "batch_key_v3",
    "batches_all",
    "batches_for_operator",
    "batches_in_region",
    "batches_in_tile",
    "batches_v3_all",
    "check_chunk",
    "check_region",
    "check_tile",
    "inputs_in_region",
    "inputs_in_tile",
    "kind_for_operator",
    "link_key",
    "links_all",
    "links_for_operator",
    "parse_key",
    "parse_v1_key",
    "state_key",
    "state_key_v3",
    "states_all",
    "states_for_operator",
    "states_in_region",
    "states_in_tile",
    "states_v3_all",
    "truth_all",
    "truth_for_operator",
    "truth_key",
    "upgrade_v1_key",
    "worker_token",
    "workers_all",
]

PREFIX: Final = "utm"
VERSION: Final = "v2"
V1: Final = "v1"
V3: Final = "v3"
"""Tiled input keys (state, batch) and worker liveliness, beside v2 (``utm.wire.tiles``)."""
WORKERS: Final = "workers"
"""The previous layout (no operator chunk), read only from recordings."""
STATE: Final = "state"
BATCH: Final = "batch"
ALERTS: Final = "alerts"
LINKS: Final = "links"
TRUTH: Final = "truth"
KeyKind = Literal["state", "batch", "alerts", "links", "truth"]
KINDS: Final[tuple[str, ...]] = (STATE, BATCH, ALERTS, LINKS, TRUTH)
TILED_KINDS: Final[tuple[str, ...]] = (STATE, BATCH)
"""The kinds that also have ``v3`` (tiled) keys."""

NO_OBSTACLE: Final = "_"
"""Obstacle chunk of an alert about the ownship alone; never a valid id (ids start alphanumeric)."""

_CHUNK = re.compile(ID_PATTERN)


class InvalidKeyError(DomainError):
    """A key-expression chunk or a received key outside the ``utm/v2`` key space."""


def check_chunk(field: str, value: str) -> str:
    """Return ``value`` if it is a safe single chunk (:data:`ID_PATTERN`), else raise :class:`InvalidKeyError`."""
    if not isinstance(value, str) or _CHUNK.fullmatch(value) is None:
        raise InvalidKeyError(field, f"{value!r} is not a key chunk matching {ID_PATTERN}")
    return value


def _base(airspace: str) -> str:
    return f"{PREFIX}/{VERSION}/{check_chunk('airspace', airspace)}"


def _kind_op(airspace: str, kind: str, operator_id: str) -> str:
    return f"{_base(airspace)}/{kind}/{check_chunk('operator_id', operator_id)}"


def state_key(airspace: str, operator_id: str, vehicle_id: str) -> str:
    """``utm/v2/<airspace>/state/<operator>/<vehicle_id>``."""
    return f"{_kind_op(airspace, STATE, operator_id)}/{check_chunk('vehicle_id', vehicle_id)}"


def batch_key(airspace: str, operator_id: str, fleet: str) -> str:
    """``utm/v2/<airspace>/batch/<operator>/<fleet>``."""
    return f"{_kind_op(airspace, BATCH, operator_id)}/{check_chunk('fleet', fleet)}"


def alert_key(airspace: str, operator_id: str, ownship_id: str, obstacle_id: str | None) -> str:
    """``utm/v2/<airspace>/alerts/<operator>/<ownship>/<obstacle>``; ``<operator>`` is the ownship's.

    ``obstacle_id=None`` gives the chunk ``_``.
    """
    obstacle = NO_OBSTACLE if obstacle_id is None else check_chunk("obstacle_id", obstacle_id)
    return f"{_kind_op(airspace, ALERTS, operator_id)}/{check_chunk('ownship_id', ownship_id)}/{obstacle}"


def link_key(airspace: str, operator_id: str, vehicle_id: str) -> str:
    """``utm/v2/<airspace>/links/<operator>/<vehicle_id>``."""
    return f"{_kind_op(airspace, LINKS, operator_id)}/{check_chunk('vehicle_id', vehicle_id)}"


def truth_key(airspace: str, operator_id: str, vehicle_id: str) -> str:
    """``utm/v2/<airspace>/truth/<operator>/<vehicle_id>`` (simulation ground truth)."""
    return f"{_kind_op(airspace, TRUTH, operator_id)}/{check_chunk('vehicle_id', vehicle_id)}"


def states_all(airspace: str) -> str:
    """Subscription to every vehicle's broadcasts: ``utm/v2/<airspace>/state/*/*``."""
    return f"{_base(airspace)}/{STATE}/*/*"


def batches_all(airspace: str) -> str:
    """Subscription to every fleet gateway: ``utm/v2/<airspace>/batch/*/*``."""
    return f"{_base(airspace)}/{BATCH}/*/*"


def alerts_all(airspace: str) -> str:
    """Subscription to every alert: ``utm/v2/<airspace>/alerts/*/*/*``."""
    return f"{_base(airspace)}/{ALERTS}/*/*/*"


def links_all(airspace: str) -> str:
    """Subscription to every link report: ``utm/v2/<airspace>/links/*/*``."""
    return f"{_base(airspace)}/{LINKS}/*/*"


def truth_all(airspace: str) -> str:
    """Subscription to every truth key: ``utm/v2/<airspace>/truth/*/*``."""
    return f"{_base(airspace)}/{TRUTH}/*/*"


def airspace_all(airspace: str) -> str:
    """Everything in the airspace (recorder): ``utm/v2/<airspace>/**``."""
    return f"{_base(airspace)}/**"


def kind_for_operator(airspace: str, kind: str, operator_id: str) -> str:
    """Every key of one kind of one operator: ``utm/v2/<airspace>/<kind>/<operator>/**``.

    The unit of the router's access control (one rule per operator and kind).
    """
    if kind not in KINDS:
        raise InvalidKeyError("kind", f"{kind!r} is not a key kind {KINDS}")
    return f"{_kind_op(airspace, kind, operator_id)}/**"


def states_for_operator(airspace: str, operator_id: str) -> str:
    """One operator's vehicle states: ``utm/v2/<airspace>/state/<operator>/*``."""
    return f"{_kind_op(airspace, STATE, operator_id)}/*"


def batches_for_operator(airspace: str, operator_id: str) -> str:
    """One operator's fleet gateways: ``utm/v2/<airspace>/batch/<operator>/*``."""
    return f"{_kind_op(airspace, BATCH, operator_id)}/*"


def alerts_for_operator(airspace: str, operator_id: str) -> str:
    """Alerts whose ownship is one operator's: ``utm/v2/<airspace>/alerts/<operator>/*/*``."""
    return f"{_kind_op(airspace, ALERTS, operator_id)}/*/*"


def alerts_for_ownship(airspace: str, operator_id: str, ownship_id: str) -> str:
    """Alerts where ``ownship_id`` (of ``operator_id``) is the ownship: ``.../alerts/<operator>/<ownship>/*``."""
    return f"{_kind_op(airspace, ALERTS, operator_id)}/{check_chunk('ownship_id', ownship_id)}/*"


def links_for_operator(airspace: str, operator_id: str) -> str:
    """Link reports of one operator's vehicles: ``utm/v2/<airspace>/links/<operator>/*``."""
    return f"{_kind_op(airspace, LINKS, operator_id)}/*"


def truth_for_operator(airspace: str, operator_id: str) -> str:
    """Ground truth of one operator's simulated vehicles: ``utm/v2/<airspace>/truth/<operator>/*``."""
    return f"{_kind_op(airspace, TRUTH, operator_id)}/*"


# -- v3: tiled inputs -----------------------------------------------------------------------


def check_tile(value: str) -> str:
    """Return ``value`` if it is an H3 cell at the tile resolution, else raise :class:`InvalidKeyError`."""
    if not isinstance(value, str) or not is_tile(value):
        raise InvalidKeyError("tile", f"{value!r} is not an H3 cell at the tile resolution")
    return value


def check_region(value: str) -> str:
    """Return ``value`` if it is an H3 cell at the region resolution, else raise :class:`InvalidKeyError`."""
    if not isinstance(value, str) or not is_region(value):
        raise InvalidKeyError("region", f"{value!r} is not an H3 cell at the region resolution")
    return value


def _base3(airspace: str) -> str:
    return f"{PREFIX}/{V3}/{check_chunk('airspace', airspace)}"


def _tiled(airspace: str, kind: str, operator_id: str, tile: str) -> str:
    check_tile(tile)
    return f"{_base3(airspace)}/{kind}/{check_chunk('operator_id', operator_id)}/{region_of(tile)}/{tile}"


def state_key_v3(airspace: str, operator_id: str, tile: str, vehicle_id: str) -> str:
    """``utm/v3/<airspace>/state/<operator>/<region>/<tile>/<vehicle_id>``."""
    return f"{_tiled(airspace, STATE, operator_id, tile)}/{check_chunk('vehicle_id', vehicle_id)}"


def batch_key_v3(airspace: str, operator_id: str, tile: str, fleet: str) -> str:
    """``utm/v3/<airspace>/batch/<operator>/<region>/<tile>/<fleet>`` (the fleet's states in that tile)."""
    return f"{_tiled(airspace, BATCH, operator_id, tile)}/{check_chunk('fleet', fleet)}"


def states_v3_all(airspace: str) -> str:
    """Every tiled state: ``utm/v3/<airspace>/state/*/*/*/*``."""
    return f"{_base3(airspace)}/{STATE}/*/*/*/*"


def batches_v3_all(airspace: str) -> str:
    """Every tiled batch: ``utm/v3/<airspace>/batch/*/*/*/*``."""
    return f"{_base3(airspace)}/{BATCH}/*/*/*/*"


def states_in_region(airspace: str, region: str) -> str:
    """States in one region, every operator: ``utm/v3/<airspace>/state/*/<region>/*/*``."""
    return f"{_base3(airspace)}/{STATE}/*/{check_region(region)}/*/*"


def batches_in_region(airspace: str, region: str) -> str:
    """Batches in one region, every operator: ``utm/v3/<airspace>/batch/*/<region>/*/*``."""
    return f"{_base3(airspace)}/{BATCH}/*/{check_region(region)}/*/*"


def states_in_tile(airspace: str, tile: str) -> str:
    """States in one tile, every operator: ``utm/v3/<airspace>/state/*/<region>/<tile>/*``."""
    return f"{_base3(airspace)}/{STATE}/*/{region_of(check_tile(tile))}/{tile}/*"


def batches_in_tile(airspace: str, tile: str) -> str:
    """Batches in one tile, every operator: ``utm/v3/<airspace>/batch/*/<region>/<tile>/*``."""
    return f"{_base3(airspace)}/{BATCH}/*/{region_of(check_tile(tile))}/{tile}/*"


def inputs_in_region(airspace: str, region: str) -> str:
    """States and batches in one region (one subscription): ``utm/v3/<airspace>/*/*/<region>/*/*``.

    Only the ``state`` and ``batch`` kinds have that many chunks in ``v3``.
    """
    return f"{_base3(airspace)}/*/*/{check_region(region)}/*/*"


def inputs_in_tile(airspace: str, tile: str) -> str:
    """States and batches in one tile (one subscription): ``utm/v3/<airspace>/*/*/<region>/<tile>/*``."""
    return f"{_base3(airspace)}/*/*/{region_of(check_tile(tile))}/{tile}/*"


def airspace_all_v3(airspace: str) -> str:
    """Everything tiled in the airspace (recorder): ``utm/v3/<airspace>/**``.

    A plain subscriber on it receives the tiled states and batches; the workers' liveliness tokens are
    seen only by liveliness subscribers.
    """
    return f"{_base3(airspace)}/**"


def worker_token(airspace: str, worker_id: str) -> str:
    """Liveliness token of a monitor worker: ``utm/v3/<airspace>/workers/<worker_id>``."""
    return f"{_base3(airspace)}/{WORKERS}/{check_chunk('worker_id', worker_id)}"


def workers_all(airspace: str) -> str:
    """Every monitor worker's liveliness token: ``utm/v3/<airspace>/workers/*``."""
    return f"{_base3(airspace)}/{WORKERS}/*"


@dataclass(frozen=True, slots=True)
class ParsedKey:
    """A received key split into its parts.

    ``operator`` is the key's operator chunk (for alerts: the ownship's);
    ``None`` only for a key of the old ``v1`` layout (:func:`parse_v1_key`).
    ``ids`` is ``(vehicle_id,)`` for state/links/truth, ``(fleet,)`` for
    batch and ``(ownship_id, obstacle_id)`` for alerts, where
    ``obstacle_id`` is ``None`` for the ``_`` chunk.
    """

    airspace: str
    kind: KeyKind
    operator: str | None
    ids: tuple[str | None, ...]
    tile: str | None = None
    """The H3 tile of a ``v3`` state or batch key; ``None`` for v2."""


_ARITY: Final = {STATE: 1, BATCH: 1, ALERTS: 2, LINKS: 1, TRUTH: 1}


def _parse(key: str, version: str, with_operator: bool) -> ParsedKey:
    parts = str(key).split("/")
    head = 4 if with_operator else 3
    if len(parts) < head + 1 or parts[0] != PREFIX or parts[1] != version:
        raise InvalidKeyError("key", f"{key!r} is not in the {PREFIX}/{version} key space")
    airspace, kind = parts[2], parts[3]
    check_chunk("airspace", airspace)
    if kind not in _ARITY:
        raise InvalidKeyError("key", f"{key!r}: unknown kind {kind!r}, expected one of {KINDS}")
    operator = check_chunk("operator_id", parts[4]) if with_operator else None
    ids = parts[head + 1 :]
    if len(ids) != _ARITY[kind]:
        raise InvalidKeyError("key", f"{key!r}: kind {kind!r} takes {_ARITY[kind]} id chunk(s), got {len(ids)}")
    if kind == ALERTS:
        ownship = check_chunk("ownship_id", ids[0])
        obstacle = None if ids[1] == NO_OBSTACLE else check_chunk("obstacle_id", ids[1])
        return ParsedKey(airspace, "alerts", operator, (ownship, obstacle))
    return ParsedKey(airspace, kind, operator, (check_chunk("id", ids[0]),))  # type: ignore[arg-type]


def _parse_v3(key: str) -> ParsedKey:
    parts = str(key).split("/")
    if len(parts) != 8 or parts[3] not in TILED_KINDS:
        raise InvalidKeyError("key", f"{key!r}: a {V3} key is utm/v3/<airspace>/state|batch/<op>/<region>/<tile>/<id>")
    airspace = check_chunk("airspace", parts[2])
    operator = check_chunk("operator_id", parts[4])
    tile = check_tile(parts[6])
    if parts[5] != region_of(tile):
        raise InvalidKeyError("key", f"{key!r}: region {parts[5]!r} is not the parent of tile {tile}")
    kind: KeyKind = "state" if parts[3] == STATE else "batch"
    return ParsedKey(airspace, kind, operator, (check_chunk("id", parts[7]),), tile)


def parse_key(key: str) -> ParsedKey:
    """Split a concrete received ``utm/v2`` or ``utm/v3`` (state, batch) key or raise :class:`InvalidKeyError`."""
    if str(key).startswith(f"{PREFIX}/{V3}/"):
        return _parse_v3(key)
    return _parse(key, VERSION, with_operator=True)


def parse_v1_key(key: str) -> ParsedKey:
    """Split a key of the old ``utm/v1`` layout (``operator`` is ``None``) or raise :class:`InvalidKeyError`."""
    return _parse(key, V1, with_operator=False)


def upgrade_v1_key(key: str, operator_id: str) -> str:
    """The ``utm/v2`` key of a ``utm/v1`` key, under ``operator_id`` (reading recordings made with ``v1``)."""
    p = parse_v1_key(key)
    if p.kind == "alerts":
        return alert_key(p.airspace, operator_id, p.ids[0] or "", p.ids[1])
    build = {STATE: state_key, BATCH: batch_key, LINKS: link_key, TRUTH: truth_key}[p.kind]
    return build(p.airspace, operator_id, p.ids[0] or "")
