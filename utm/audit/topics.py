"""MCAP topic names of the audit log, and how a topic maps to its message type.

Broadcasts, alerts and link reports keep the Zenoh key they arrived on as
their MCAP topic (``utm/v2/<airspace>/state/<operator>/<vehicle_id>`` ...), so
one channel per key.  What never travels on Zenoh — the monitor's rejections,
certificate events, the recorder's own status and the Foxglove scene — gets
a topic under ``utm/v2/<airspace>/audit/``, which is outside the Zenoh key
space of :mod:`utm.wire.keys` (no publisher can collide with it).

Recordings made before the operator chunk (key space ``utm/v1``) stay
readable: :func:`kind_of` knows both layouts (the message types did not
change), and :func:`utm.audit.replay` puts their samples on the ``v2`` keys.

A tiled deployment's inputs (key space ``utm/v3``, monitor workers) are recorded on their ``v3`` keys,
``utm/v3/<airspace>/state/<operator>/<region>/<tile>/<vehicle_id>``: :func:`kind_of` reads them
(:func:`utm.wire.keys.parse_key`), and :func:`current_key` gives their ``v2`` key, which a replaying
monitor (one, not a worker per region) subscribes to.
"""

from __future__ import annotations

from typing import Final

from utm.wire import keys

__all__ = [
    "AUDIT",
    "CERTIFICATES",
    "CLOCK",
    "LEGACY_OPERATOR",
    "RECORDER",
    "REGISTRY",
    "REJECTIONS",
    "SCENE",
    "audit_topic",
    "current_key",
    "kind_of",
]

AUDIT: Final = "audit"
REJECTIONS: Final = "rejections"
CERTIFICATES: Final = "certificates"
RECORDER: Final = "recorder"
SCENE: Final = "scene"
CLOCK: Final = "clock"
REGISTRY: Final = "registry"
_AUDIT_NAMES: Final = (REJECTIONS, CERTIFICATES, RECORDER, SCENE, CLOCK, REGISTRY)
LEGACY_OPERATOR: Final = "v1-recording"
"""Operator chunk under which the samples of a recording made with key space ``utm/v1`` are replayed."""


def audit_topic(airspace: str, name: str) -> str:
    """``utm/v2/<airspace>/audit/<name>`` for one of the audit-only channels."""
    if name not in _AUDIT_NAMES:
        raise keys.InvalidKeyError("name", f"{name!r} is not an audit topic, expected one of {_AUDIT_NAMES}")
    return f"{keys.PREFIX}/{keys.VERSION}/{keys.check_chunk('airspace', airspace)}/{AUDIT}/{name}"


def kind_of(topic: str) -> str | None:
    """The message kind of ``topic``: a :data:`utm.wire.keys.KINDS` value, ``audit/<name>``, or ``None``.

    ``None`` means the topic is outside the key space (a stray publisher
    under the airspace); the recorder still keeps its bytes, on a channel
    without a schema.  Topics of the old ``utm/v1`` layout (no operator
    chunk) are recognised too, so older recordings keep their kinds.
    """
    parts = topic.split("/")
    if (
        len(parts) == 5
        and parts[3] == AUDIT
        and parts[4] in _AUDIT_NAMES
        and parts[0] == keys.PREFIX
        and parts[1] in (keys.VERSION, keys.V1)
    ):
        return f"{AUDIT}/{parts[4]}"
    parse = keys.parse_v1_key if len(parts) > 1 and parts[1] == keys.V1 else keys.parse_key
    try:
        return parse(topic).kind
    except keys.InvalidKeyError:
        return None


def current_key(topic: str) -> str:
    """The ``utm/v2`` key of a recorded topic: ``utm/v1`` ones (no operator) go under :data:`LEGACY_OPERATOR`.

    Their registry snapshots name no operator either, so a replaying monitor lets that one operator
    claim every vehicle and judges exactly as the recorded one did.  A tiled ``utm/v3`` state or batch
    key loses its region and tile (the operator and id stay).  Other topics are returned as they are.
    """
    try:
        if topic.startswith(f"{keys.PREFIX}/{keys.V1}/"):
            return keys.upgrade_v1_key(topic, LEGACY_OPERATOR)
        if topic.startswith(f"{keys.PREFIX}/{keys.V3}/"):
            p = keys.parse_key(topic)
            build = keys.state_key if p.kind == keys.STATE else keys.batch_key
            return build(p.airspace, p.operator or "", p.ids[0] or "")
    except keys.InvalidKeyError:
        pass
    return topic
