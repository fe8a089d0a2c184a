"""From received Zenoh samples to :class:`~utm.monitor.ingest.Observations`: decode, check the key, go to ENU.

Each state keeps the operator chunk of the key it came on
(``state/<operator>/<vehicle_id>``, ``batch/<operator>/<fleet>``); the
ingest checks it against the vehicle's owner.

Decoding is :mod:`utm.wire.codec`'s (its reason kinds are counted as they
are).  A :class:`~utm.wire.StateBatch` that fails as a whole is salvaged
state by state, so one bad state in a gateway's batch does not discard the
valid ones around it.  Positions and velocities are converted to the
airspace's ENU frame with :class:`utm.wire.geodesy.EnuFrame`, vectorised
over every state of a cycle.
"""

from __future__ import annotations

import logging
import operator
from collections.abc import Iterable
from dataclasses import dataclass, field
from itertools import repeat
from typing import Any, NamedTuple

import msgspec
import numpy as np

from utm.monitor.ingest import Observations, OperatorColumn, Rejection
from utm.transport import Received
from utm.wire import VehicleState, WireDecodeError, decode_batch, decode_state, keys
from utm.wire.accuracy import HORIZONTAL_BOUND_M, SPEED_BOUND_MPS
from utm.wire.codec import NON_FINITE, SCHEMA
from utm.wire.geodesy import EnuFrame
from utm.wire.keys import InvalidKeyError

__all__ = ["DecodedBatch", "StampedBatch", "decode_samples"]

logger = logging.getLogger(__name__)


class StampedBatch(NamedTuple):
    """One cycle's received samples as the monitor hands them on, with each one's send time (ns) or ``None``."""

    received: list[Received]
    send_ns: list[int | None]


@dataclass
class DecodedBatch:
    """Observations decoded from a list of samples, and what was refused before becoming one."""

    observations: Observations
    rejections: list[Rejection] = field(default_factory=list)
    sample_send_ns: list[int | None] = field(default_factory=list)
    """Per sample, in order: its sender's ``send_time_ns`` (a batch's first state's), ``None`` if nothing decoded.

    The audit recorder's publish time, so that it need not parse the payload again."""


def _salvage_batch(payload: bytes) -> tuple[list[VehicleState], list[str]]:
    """States of a batch that failed as a whole, one by one; and the reason kinds of the bad ones."""
    try:
        doc: Any = msgspec.json.decode(payload)
    except msgspec.DecodeError:
        return [], []
    if not isinstance(doc, dict) or not isinstance(doc.get("states"), list):
        return [], []
    good: list[VehicleState] = []
    bad: list[str] = []
    for item in doc["states"]:
        try:
            good.append(decode_state(msgspec.json.encode(item)))
        except WireDecodeError as exc:
            bad.append(exc.reason_kind)
        except (TypeError, OverflowError):
            bad.append(NON_FINITE)
    return good, bad


def decode_samples(
    samples: Iterable[Received], frame: EnuFrame, *, max_bytes: int | None = None, accuracy: bool = False
) -> DecodedBatch:
    """Decode state and batch samples; everything refused is returned as a :class:`Rejection`.

    ``accuracy`` also decodes each state's accuracy categories into bounds
    (:attr:`Observations.accuracy`); off by default, since only certificates
    built under an uncertainty policy need them.
    """
    states: list[VehicleState] = []
    recv: list[int] = []
    op_names: dict[str, int] = {}
    op_codes: list[int] = []  # per sample that gave states
    op_counts: list[int] = []
    rejections: list[Rejection] = []
    stamps: list[int | None] = []
    for s in samples:
        stamps.append(None)
        try:
            parsed = keys.parse_key(s.key)
        except InvalidKeyError as exc:
            rejections.append(Rejection(SCHEMA, "", -1, s.received_at_ns, str(exc), s.key, len(s.payload)))
            continue
        try:
            if parsed.kind == "state":
                state = decode_state(s.payload, max_bytes=max_bytes)
                if state.vehicle_id != parsed.ids[0]:
                    rejections.append(
                        Rejection(
                            "key_mismatch",
                            state.vehicle_id,
                            state.seq,
                            s.received_at_ns,
                            f"state of {state.vehicle_id} on key {s.key}",
                            s.key,
                            len(s.payload),
                        )
                    )
                    continue
                states.append(state)
                recv.append(s.received_at_ns)
                op_codes.append(op_names.setdefault(parsed.operator or "", len(op_names)))
                op_counts.append(1)
                stamps[-1] = state.send_time_ns
            elif parsed.kind == "batch":
                try:
                    batch = decode_batch(s.payload, max_bytes=max_bytes).states
                except WireDecodeError as exc:
                    if exc.reason_kind not in (SCHEMA, NON_FINITE):
                        raise
                    batch, bad = _salvage_batch(s.payload)
                    if not batch and not bad:
                        raise
                    for kind in bad:
                        rejections.append(
                            Rejection(kind, "", -1, s.received_at_ns, "one state of a batch", s.key, len(s.payload))
                        )
                states.extend(batch)
                recv.extend([s.received_at_ns] * len(batch))
                op_codes.append(op_names.setdefault(parsed.operator or "", len(op_names)))
                op_counts.append(len(batch))
                stamps[-1] = batch[0].send_time_ns if batch else None
        except WireDecodeError as exc:
            rejections.append(
                Rejection(exc.reason_kind, "", -1, s.received_at_ns, str(exc)[:500], s.key, len(s.payload))
            )
    ops = OperatorColumn(list(op_names), np.repeat(np.asarray(op_codes, dtype=np.intp), op_counts))
    return DecodedBatch(_to_observations(states, recv, ops, frame, accuracy), rejections, stamps)


_KINEMATICS = tuple(operator.attrgetter(f) for f in ("lat", "lon", "alt", "v_east", "v_north", "v_up"))
_SEQ = operator.attrgetter("seq")
_SEND = operator.attrgetter("send_time_ns")
_ID = operator.attrgetter("vehicle_id")
_NAN = float("nan")
_INF = float("inf")
# F3411 category -> its bound; None (not reported) -> NaN; an unbounded category (Unknown, ...Plus) -> infinity
_H_BOUND: dict[str | None, float] = {None: _NAN}
_H_BOUND.update(HORIZONTAL_BOUND_M)
_S_BOUND: dict[str | None, float] = {None: _NAN}
_S_BOUND.update(SPEED_BOUND_MPS)
_ACC_H = operator.attrgetter("accuracy_h")
_ACC_S = operator.attrgetter("speed_accuracy")


def _to_observations(
    states: list[VehicleState], recv: list[int], ops: OperatorColumn, frame: EnuFrame, with_accuracy: bool = False
) -> Observations:
    if not states:
        return Observations.empty()
    n = len(states)
    cols = np.column_stack([np.fromiter(map(get, states), dtype=np.float64, count=n) for get in _KINEMATICS])
    seq = np.fromiter(map(_SEQ, states), dtype=np.int64, count=n)
    send = np.fromiter(map(_SEND, states), dtype=np.int64, count=n)
    pos = frame.to_enu(cols[:, 0], cols[:, 1], cols[:, 2])
    vel = frame.velocity_to_enu(cols[:, 0], cols[:, 1], cols[:, 3:6])
    accuracy = None
    if with_accuracy:  # C-level maps only: about the cost of two more kinematic columns
        accuracy = np.column_stack(
            [
                np.fromiter(map(_H_BOUND.get, map(_ACC_H, states), repeat(_INF)), np.float64, n),
                np.fromiter(map(_S_BOUND.get, map(_ACC_S, states), repeat(_INF)), np.float64, n),
            ]
        )
    return Observations(
        vehicle_id=list(map(_ID, states)),
        seq=seq,
        send_ns=send,
        recv_ns=np.asarray(recv, dtype=np.int64),
        pos=pos,
        vel=vel,
        operator=ops,
        accuracy=accuracy,
    )
