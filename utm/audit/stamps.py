"""The sender's time stamp of a raw payload (the recorder's hot path, on its writer thread).

The MCAP publish time of a recorded sample is the time its sender put in
it: ``send_time_ns`` for broadcasts and truth (the first state's for a
batch), ``eval_time_ns`` for alerts, ``measured_at_ns`` for link reports.
A msgspec decoder that knows only that field parses the JSON and skips the
rest in C (about 0.3 us for a state), so the stamp is the field a JSON
reader would see, not a byte pattern.  When the payload is not JSON, lacks
the field or holds something other than an integer in ``[0, 2**63)``, the
receive time is used.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import msgspec

__all__ = ["publish_time_ns"]


class _SendTime(msgspec.Struct):
    send_time_ns: int | None = None


class _BatchSendTime(msgspec.Struct):
    states: list[_SendTime] = []


class _EvalTime(msgspec.Struct):
    eval_time_ns: int | None = None


class _MeasuredAt(msgspec.Struct):
    measured_at_ns: int | None = None


_SEND: Final = msgspec.json.Decoder(_SendTime)
_BATCH: Final = msgspec.json.Decoder(_BatchSendTime)
_EVAL: Final = msgspec.json.Decoder(_EvalTime)
_MEASURED: Final = msgspec.json.Decoder(_MeasuredAt)


def _batch_send_time(payload: bytes) -> int | None:
    states = _BATCH.decode(payload).states
    return states[0].send_time_ns if states else None


_READERS: Final[dict[str, Callable[[bytes], int | None]]] = {
    "state": lambda payload: _SEND.decode(payload).send_time_ns,
    "truth": lambda payload: _SEND.decode(payload).send_time_ns,
    "batch": _batch_send_time,
    "alerts": lambda payload: _EVAL.decode(payload).eval_time_ns,
    "links": lambda payload: _MEASURED.decode(payload).measured_at_ns,
}


def publish_time_ns(key: str, payload: bytes, default_ns: int) -> int:
    """The sender's time stamp in ``payload`` received on ``key`` (ns), or ``default_ns``."""
    parts = key.split("/", 4)
    read = _READERS.get(parts[3]) if len(parts) > 3 else None
    if read is None:
        return default_ns
    try:
        value = read(payload)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return default_ns
    return value if value is not None and 0 <= value < 2**63 else default_ns
