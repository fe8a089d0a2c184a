"""The sender's time stamp of a raw payload, found without decoding it (the recorder's hot path).

The MCAP publish time of a recorded sample is the time its sender put in
it: ``send_time_ns`` for broadcasts and truth (the first state's for a
batch), ``eval_time_ns`` for alerts, ``measured_at_ns`` for link reports.
Decoding every payload would cost more than the whole recording; a bytes
search for the field costs about as much as a dict lookup.  When the field
is absent or unreadable, the receive time is used.
"""

from __future__ import annotations

from typing import Final

__all__ = ["publish_time_ns"]

_FIELD: Final = {
    "state": b'"send_time_ns"',
    "truth": b'"send_time_ns"',
    "batch": b'"send_time_ns"',
    "alerts": b'"eval_time_ns"',
    "links": b'"measured_at_ns"',
}
_DIGITS: Final = frozenset(b"0123456789")
_MAX_DIGITS: Final = 19


def publish_time_ns(key: str, payload: bytes, default_ns: int) -> int:
    """The sender's time stamp in ``payload`` received on ``key`` (ns), or ``default_ns``."""
    parts = key.split("/", 4)
    field = _FIELD.get(parts[3]) if len(parts) > 3 else None
    if field is None:
        return default_ns
    at = payload.find(field)
    if at < 0:
        return default_ns
    i = at + len(field)
    n = len(payload)
    while i < n and payload[i] in b" \t\r\n:":
        i += 1
    j = i
    while j < n and j - i <= _MAX_DIGITS and payload[j] in _DIGITS:
        j += 1
    if j == i or j - i > _MAX_DIGITS:
        return default_ns
    value = int(payload[i:j])
    return value if value < 2**63 else default_ns
