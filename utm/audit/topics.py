"""MCAP topic names of the audit log, and how a topic maps to its message type.

Broadcasts, alerts and link reports keep the Zenoh key they arrived on as
their MCAP topic (``utm/v1/<airspace>/state/<vehicle_id>`` ...), so one
channel per key.  What never travels on Zenoh — the monitor's rejections,
certificate events, the recorder's own status and the Foxglove scene — gets
a topic under ``utm/v1/<airspace>/audit/``, which is outside the Zenoh key
space of :mod:`utm.wire.keys` (no publisher can collide with it).
"""

from __future__ import annotations

from typing import Final

from utm.wire import keys

__all__ = [
    "AUDIT",
    "CERTIFICATES",
    "CLOCK",
    "RECORDER",
    "REGISTRY",
    "REJECTIONS",
    "SCENE",
    "audit_topic",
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


def audit_topic(airspace: str, name: str) -> str:
    """``utm/v1/<airspace>/audit/<name>`` for one of the audit-only channels."""
    if name not in _AUDIT_NAMES:
        raise keys.InvalidKeyError("name", f"{name!r} is not an audit topic, expected one of {_AUDIT_NAMES}")
    return f"{keys.PREFIX}/{keys.VERSION}/{keys.check_chunk('airspace', airspace)}/{AUDIT}/{name}"


def kind_of(topic: str) -> str | None:
    """The message kind of ``topic``: a :data:`utm.wire.keys.KINDS` value, ``audit/<name>``, or ``None``.

    ``None`` means the topic is outside the ``utm/v1`` key space (a stray
    publisher under the airspace); the recorder still keeps its bytes, on a
    channel without a schema.
    """
    parts = topic.split("/")
    if len(parts) == 5 and parts[3] == AUDIT and parts[4] in _AUDIT_NAMES and parts[:2] == [keys.PREFIX, keys.VERSION]:
        return f"{AUDIT}/{parts[4]}"
    try:
        return keys.parse_key(topic).kind
    except keys.InvalidKeyError:
        return None
