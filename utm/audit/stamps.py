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

from collections.abc import Callable, Sequence
from functools import lru_cache
from operator import attrgetter
from typing import Any, Final

import msgspec
import numpy as np
import numpy.typing as npt

__all__ = ["publish_time_ns", "publish_times_ns"]


class _SendTime(msgspec.Struct):
    send_time_ns: int | None = None


class _BatchSendTime(msgspec.Struct):
    states: list[_SendTime] = []


class _EvalTime(msgspec.Struct):
    eval_time_ns: int | None = None


class _MeasuredAt(msgspec.Struct):
    measured_at_ns: int | None = None


def _first_state_send_time(batch: _BatchSendTime) -> int | None:
    return batch.states[0].send_time_ns if batch.states else None


_Reader = tuple[Callable[[bytes], Any], Callable[[Any], int | None]]
"""How to read a kind's stamp: the decoder of the payload, then the field of what it decoded."""

_SEND: Final[_Reader] = (msgspec.json.Decoder(_SendTime).decode, attrgetter("send_time_ns"))
_READERS: Final[dict[str, _Reader]] = {
    "state": _SEND,
    "truth": _SEND,
    "batch": (msgspec.json.Decoder(_BatchSendTime).decode, _first_state_send_time),
    "alerts": (msgspec.json.Decoder(_EvalTime).decode, attrgetter("eval_time_ns")),
    "links": (msgspec.json.Decoder(_MeasuredAt).decode, attrgetter("measured_at_ns")),
}


@lru_cache(maxsize=1 << 16)  # keys repeat (one per vehicle and kind); bounded against a flood of new ones
def _reader_of(key: str) -> _Reader | None:
    parts = key.split("/", 4)
    return _READERS.get(parts[3]) if len(parts) > 3 else None


def publish_time_ns(key: str, payload: bytes, default_ns: int) -> int:
    """The sender's time stamp in ``payload`` received on ``key`` (ns), or ``default_ns``."""
    reader = _reader_of(key)
    if reader is None:
        return default_ns
    decode, stamp = reader
    try:
        value = stamp(decode(payload))
    except (msgspec.DecodeError, msgspec.ValidationError):
        return default_ns
    return value if value is not None and 0 <= value < 2**63 else default_ns


def publish_times_ns(
    keys: Sequence[str], payloads: Sequence[bytes], default_ns: npt.NDArray[np.uint64]
) -> npt.NDArray[np.uint64]:
    """:func:`publish_time_ns` of each message of a batch, as one array.

    When every key is of one kind (a burst of broadcasts, say) the payloads
    are decoded by one ``map`` in C; any payload that does not decode, or a
    stamp that is missing or too large, sends the batch to the per-message
    path, which gives the same answers one by one.
    """
    n = len(keys)
    readers = list(map(_reader_of, keys))
    first = readers[0] if readers else None
    if first is not None and readers.count(first) == n:
        decode, stamp = first
        try:
            values = np.fromiter(map(stamp, map(decode, payloads)), np.int64, n)
        except (msgspec.DecodeError, msgspec.ValidationError, TypeError, OverflowError):
            pass  # None (TypeError), >= 2**63 (OverflowError), not the schema: one by one below
        else:
            return np.where(values >= 0, values.astype(np.uint64), default_ns)
    return np.fromiter(map(publish_time_ns, keys, payloads, default_ns.tolist()), np.uint64, n)
