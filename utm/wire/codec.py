"""JSON encoding and typed, classified decoding of the wire messages.

Decoders never return a partly valid message: they return the typed Struct
or raise :class:`WireDecodeError` whose ``reason_kind`` says why, so a
receiver can count rejections by kind (the monitor's metrics, the
recorder's :class:`~utm.wire.messages.Rejection`):

- ``too_large``   payload longer than the caller's ``max_bytes``;
- ``malformed``   not JSON (truncated, not UTF-8, garbage);
- ``non_finite``  a number that is NaN or infinite (``NaN``/``Infinity``
  tokens as Python's ``json`` writes them, or ``1e999`` overflowing a double);
- ``schema``      valid JSON of the wrong shape: missing or unknown field,
  wrong type, value outside its bounds or pattern.
"""

from __future__ import annotations

import json
import math
from typing import Any, Final, TypeVar

import msgspec

from utm.errors import DomainError
from utm.wire.messages import Alert, LinkReport, Rejection, StateBatch, VehicleState

__all__ = [
    "MALFORMED",
    "NON_FINITE",
    "REASON_KINDS",
    "SCHEMA",
    "TOO_LARGE",
    "WireDecodeError",
    "WireMessage",
    "decode",
    "decode_alert",
    "decode_batch",
    "decode_link_report",
    "decode_rejection",
    "decode_state",
    "encode",
]

MALFORMED: Final = "malformed"
SCHEMA: Final = "schema"
NON_FINITE: Final = "non_finite"
TOO_LARGE: Final = "too_large"
REASON_KINDS: Final = (MALFORMED, SCHEMA, NON_FINITE, TOO_LARGE)

WireMessage = VehicleState | StateBatch | Alert | LinkReport | Rejection
M = TypeVar("M", VehicleState, StateBatch, Alert, LinkReport, Rejection)

_ENCODER = msgspec.json.Encoder()
_DECODERS: dict[type[Any], msgspec.json.Decoder[Any]] = {
    t: msgspec.json.Decoder(t) for t in (VehicleState, StateBatch, Alert, LinkReport, Rejection)
}


class WireDecodeError(DomainError):
    """A payload that is not a valid message of the expected type.

    ``reason_kind`` is one of :data:`REASON_KINDS`; ``field`` is the JSON
    path of the offending value (``$.lat``) or ``payload``.
    """

    def __init__(self, reason_kind: str, field: str, message: str) -> None:
        super().__init__(field, message)
        self.reason_kind = reason_kind


def encode(msg: WireMessage, *, validate: bool = True) -> bytes:
    """Serialise ``msg`` to compact JSON bytes.

    With ``validate`` (default) the result is decoded again against the
    message's own type, so a producer cannot emit what receivers will refuse
    (NaN becomes ``null`` in msgspec's output and fails here).  Raises
    :class:`WireDecodeError`.  Hot paths that build messages from already
    checked numbers may pass ``validate=False``; it roughly halves the cost.
    """
    payload = _ENCODER.encode(msg)
    if validate:
        try:
            _DECODERS[type(msg)].decode(payload)
        except msgspec.ValidationError as exc:
            kind = NON_FINITE if _has_non_finite(msgspec.to_builtins(msg)) else SCHEMA
            raise WireDecodeError(kind, _path_of(exc), f"refusing to encode {type(msg).__name__}: {exc}") from None
    return payload


def decode(payload: bytes | bytearray | memoryview, type_: type[M], *, max_bytes: int | None = None) -> M:
    """Decode ``payload`` as a ``type_`` message or raise :class:`WireDecodeError`."""
    if max_bytes is not None and len(payload) > max_bytes:
        raise WireDecodeError(TOO_LARGE, "payload", f"{len(payload)} bytes > limit {max_bytes}")
    try:
        result: M = _DECODERS[type_].decode(payload)
    except msgspec.ValidationError as exc:
        text = str(exc)
        if text.startswith("Number out of range"):
            raise WireDecodeError(NON_FINITE, _path_of(exc), text) from None
        raise WireDecodeError(SCHEMA, _path_of(exc), text) from None
    except msgspec.DecodeError as exc:
        kind = NON_FINITE if _parses_with_non_finite(payload) else MALFORMED
        raise WireDecodeError(kind, "payload", str(exc)) from None
    return result


def decode_state(payload: bytes | bytearray | memoryview, *, max_bytes: int | None = None) -> VehicleState:
    """Decode one :class:`VehicleState`; see :func:`decode`."""
    return decode(payload, VehicleState, max_bytes=max_bytes)


def decode_batch(payload: bytes | bytearray | memoryview, *, max_bytes: int | None = None) -> StateBatch:
    """Decode one :class:`StateBatch` (every state checked); see :func:`decode`."""
    return decode(payload, StateBatch, max_bytes=max_bytes)


def decode_alert(payload: bytes | bytearray | memoryview, *, max_bytes: int | None = None) -> Alert:
    """Decode one :class:`Alert`; see :func:`decode`."""
    return decode(payload, Alert, max_bytes=max_bytes)


def decode_link_report(payload: bytes | bytearray | memoryview, *, max_bytes: int | None = None) -> LinkReport:
    """Decode one :class:`LinkReport`; see :func:`decode`."""
    return decode(payload, LinkReport, max_bytes=max_bytes)


def decode_rejection(payload: bytes | bytearray | memoryview, *, max_bytes: int | None = None) -> Rejection:
    """Decode one :class:`Rejection`; see :func:`decode`."""
    return decode(payload, Rejection, max_bytes=max_bytes)


def _path_of(exc: msgspec.ValidationError) -> str:
    # msgspec appends " - at `$.states[3].lat`" to the messages of nested values.
    text = str(exc)
    marker = " - at `"
    if marker in text and text.endswith("`"):
        return text.rsplit(marker, 1)[1][:-1]
    if text.startswith("Object missing required field `") or text.startswith("Object contains unknown field `"):
        return "$." + text.split("`")[1]
    return "payload"


def _parses_with_non_finite(payload: bytes | bytearray | memoryview) -> bool:
    # Only on the error path: the stdlib parser accepts NaN/Infinity tokens, msgspec does not.
    try:
        doc = json.loads(bytes(payload))
    except (ValueError, RecursionError):
        return False
    return _has_non_finite(doc)


def _has_non_finite(doc: Any) -> bool:
    stack = [doc]
    while stack:
        item = stack.pop()
        if isinstance(item, float):
            if not math.isfinite(item):
                return True
        elif isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return False
