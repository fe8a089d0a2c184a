"""The wire: message types, their JSON codec, the key space and the airspace ENU frame.

Import what you need from here::

    from utm.wire import VehicleState, StateBatch, encode, decode_state, keys
"""

from __future__ import annotations

from utm.wire import keys
from utm.wire.codec import (
    MALFORMED,
    NON_FINITE,
    REASON_KINDS,
    SCHEMA,
    TOO_LARGE,
    WireDecodeError,
    WireMessage,
    decode,
    decode_alert,
    decode_batch,
    decode_link_report,
    decode_rejection,
    decode_state,
    encode,
)
from utm.wire.messages import (
    ALERT_KINDS,
    ASSUMPTIONS,
    ID_PATTERN,
    Alert,
    AlertKind,
    Assumption,
    HorizontalAccuracy,
    LinkReport,
    Rejection,
    SpeedAccuracy,
    StateBatch,
    VehicleState,
    VerticalAccuracy,
)

__all__ = [
    "ALERT_KINDS",
    "ASSUMPTIONS",
    "ID_PATTERN",
    "MALFORMED",
    "NON_FINITE",
    "REASON_KINDS",
    "SCHEMA",
    "TOO_LARGE",
    "Alert",
    "AlertKind",
    "Assumption",
    "HorizontalAccuracy",
    "LinkReport",
    "Rejection",
    "SpeedAccuracy",
    "StateBatch",
    "VehicleState",
    "VerticalAccuracy",
    "WireDecodeError",
    "WireMessage",
    "decode",
    "decode_alert",
    "decode_batch",
    "decode_link_report",
    "decode_rejection",
    "decode_state",
    "encode",
    "keys",
]
