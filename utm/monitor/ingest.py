"""Validation and acceptance of received vehicle states, vectorised per batch.

Input is an :class:`Observations` batch already decoded and converted to
the airspace's ENU frame (the wire decoder rejects what it cannot parse and
reports its own reason kinds, which the engine counts with the rest).
Validation never corrupts state: each packet is checked against the track
as it was before the batch and against the other packets of the batch, the
rejected ones are counted by kind, and the rest are applied.

Rejection kinds (:data:`REJECTION_KINDS`): the wire decoder's ``malformed``,
``schema``, ``non_finite``, ``too_large``; ``key_mismatch`` (a state whose
vehicle id is not its key's); and, here:

- ``non_finite``: NaN or infinity in a position, velocity or time;
- ``out_of_airspace``: position outside the configured ENU box / range;
- ``future``: send time later than the receive time by more than the clock tolerance;
- ``duplicate``: the same sequence number with the same send time as a packet already accepted;
- ``replayed``: a sequence number already seen (or older than the replay window) without a
  newer send time, or a sequence number that moves forward while its send time moves back;
- ``reordered``: an older sequence number never seen before (a late packet): it counts as
  received for loss statistics but does not regress the track.

- ``foreign_operator``: a state on another operator's key: the vehicle is registered to
  operator ``Y`` (or, unregistered, already claimed by ``Y``) and the state came on
  ``state/X/...`` or ``batch/X/...`` with ``X != Y``.  Checked before anything else
  about the vehicle, so it never touches the owner's sequence, replay window or track.

- ``implausible``: a state the held track cannot have reached: farther from the held
  estimate than ``slack (v + v_b) |dt| + 2 b + margin`` (``dt`` between the two send times,
  the vehicle's registered speed, speed-noise and noise bounds, or documented defaults for
  an unregistered or incomplete vehicle; :class:`KinematicBounds`; a held estimate older
  than the track expiry is no reference).  Checked before the
  sequence number, so a forged "next" packet far away neither advances the sequence
  high-water mark nor marks the replay window: the real packets with those numbers are
  still accepted.

``unknown_vehicle`` is counted for states of vehicles absent from the
registry; those states are still accepted so that ``uncertified``
proximity can be raised.  A sequence number that falls back by more than
the replay window **with a newer send time** is a broadcaster restart: it
is accepted, its link history reset, and counted as ``seq_reset`` (not a
rejection).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import overload

import numpy as np
import numpy.typing as npt

from utm.monitor.config import Airspace
from utm.monitor.tracks import TrackTable

__all__ = [
    "DECODER_KINDS",
    "REJECTION_KINDS",
    "AcceptResult",
    "KinematicBounds",
    "Observations",
    "OperatorColumn",
    "Rejection",
    "validate_and_apply",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

DECODER_KINDS = ("malformed", "schema", "non_finite", "too_large")
"""Reason kinds of :mod:`utm.wire.codec` (counted by the service before observations exist)."""
REJECTION_KINDS = (
    "malformed",
    "schema",
    "non_finite",
    "too_large",
    "key_mismatch",
    "out_of_airspace",
    "future",
    "duplicate",
    "replayed",
    "reordered",
    "foreign_operator",
    "implausible",
)

_OK = 0
_CODES = {kind: code for code, kind in enumerate(REJECTION_KINDS, start=1)}


class OperatorColumn(Sequence[str]):
    """Per-state key operators stored as distinct ``names`` and an index per state (what the decoder builds).

    A sequence of strings like a list, but the ownership check maps the few distinct names and
    gathers, instead of looking up every state's string.
    """

    __slots__ = ("idx", "names")

    def __init__(self, names: Sequence[str], idx: npt.NDArray[np.intp]) -> None:
        self.names = list(names)
        self.idx = np.asarray(idx, dtype=np.intp)

    def __len__(self) -> int:
        return int(self.idx.shape[0])

    @overload
    def __getitem__(self, i: int) -> str: ...
    @overload
    def __getitem__(self, i: slice) -> list[str]: ...
    def __getitem__(self, i: int | slice) -> str | list[str]:
        if isinstance(i, slice):
            return [self.names[k] for k in self.idx[i].tolist()]
        return self.names[int(self.idx[i])]


@dataclass(frozen=True)
class Observations:
    """A batch of received states in ENU, arrays of length ``n`` (positions ``(n, 3)`` m, velocities m/s).

    ``operator`` is, per state, the operator chunk of the key it arrived on.
    ``None`` (observations built in process, not received from a bus) skips
    the ownership check.
    """

    vehicle_id: list[str]
    seq: IntArray
    send_ns: IntArray
    recv_ns: IntArray
    pos: FloatArray
    vel: FloatArray
    operator: Sequence[str] | None = None
    accuracy: FloatArray | None = None
    """Per state ``(horizontal bound m, speed bound m/s)`` of its F3411 categories
    (:mod:`utm.wire.accuracy`): NaN when not reported, infinity for an unbounded
    category; ``None``: not carried (observations built in process)."""

    def __post_init__(self) -> None:
        n = len(self.vehicle_id)
        if self.operator is not None and len(self.operator) != n:
            raise ValueError(f"operator must have {n} entries")
        for name in ("seq", "send_ns", "recv_ns"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"{name} must have shape ({n},)")
        for name in ("pos", "vel"):
            if np.shape(getattr(self, name)) != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3)")
        if self.accuracy is not None and np.shape(self.accuracy) != (n, 2):
            raise ValueError(f"accuracy must have shape ({n}, 2)")

    def __len__(self) -> int:
        return len(self.vehicle_id)

    @classmethod
    def empty(cls) -> Observations:
        z = np.zeros(0, dtype=np.int64)
        return cls([], z, z.copy(), z.copy(), np.zeros((0, 3)), np.zeros((0, 3)), [])


@dataclass(frozen=True)
class Rejection:
    """One rejected (or counted) packet: what and why, for logs and the audit recorder."""

    kind: str
    vehicle_id: str
    seq: int
    recv_ns: int
    detail: str = ""
    key: str = ""
    payload_size: int = 0
    operator: str = ""
    """Operator chunk of the key it arrived on, when known (to name the key when ``key`` is empty)."""


@dataclass
class AcceptResult:
    """Outcome of one batch: accepted packet positions in the batch and rejections by kind."""

    accepted: npt.NDArray[np.intp]
    counts: dict[str, int] = field(default_factory=dict)
    rejections: list[Rejection] = field(default_factory=list)
    created_rows: list[int] = field(default_factory=list)
    reset_rows: npt.NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    link_rows: npt.NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    link_index: npt.NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    updated_rows: npt.NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))


@dataclass(frozen=True)
class KinematicBounds:
    """The plausibility gate: how far a vehicle's estimate can move between two of its broadcasts.

    ``per_row(rows)`` gives, for track rows, ``(speed, speed_noise, noise)``: a bound on the
    true speed (m/s), on the rate of the estimate's error (m/s) and on the error itself (m).
    A state whose position is farther from the held estimate than
    ``slack * (speed + speed_noise) * |dt| + 2 * noise + margin_m`` is ``implausible``
    (``dt``: the two send times, s).

    A held estimate older than ``horizon_s`` (the track expiry) is no reference: the speed
    bound holds in flight, and a vehicle silent that long may have landed and been carried
    elsewhere.  The first state after it seeds the track again, as a new vehicle's does.
    """

    per_row: Callable[[npt.NDArray[np.intp]], tuple[FloatArray, FloatArray, FloatArray]]
    margin_m: float = 10.0
    slack: float = 1.0
    horizon_s: float = math.inf


def _inside(pos: FloatArray, airspace: Airspace) -> npt.NDArray[np.bool_]:
    e, n, u = pos[:, 0], pos[:, 1], pos[:, 2]
    ok = (
        (e >= airspace.east_m[0])
        & (e <= airspace.east_m[1])
        & (n >= airspace.north_m[0])
        & (n <= airspace.north_m[1])
        & (u >= airspace.up_m[0])
        & (u <= airspace.up_m[1])
    )
    if airspace.max_range_m is not None:
        ok &= np.hypot(e, n) <= airspace.max_range_m
    return ok


def validate_and_apply(
    tracks: TrackTable,
    obs: Observations,
    *,
    airspace: Airspace,
    clock_tolerance_s: float,
    replay_window: int,
    bounds: KinematicBounds | None = None,
) -> AcceptResult:
    """Check ``obs`` against ``tracks`` and update the tracks with the accepted packets.

    ``bounds``: the plausibility gate (``None``: off).

    The track of a vehicle moves to the accepted packet with the highest
    sequence number; ``seen_mask`` records every accepted sequence number
    within ``replay_window``.  ``link_rows`` / ``link_index`` are the rows and
    batch positions of every packet that counts as received for link
    statistics (accepted and reordered ones).
    """
    n = len(obs)
    if n == 0:
        return AcceptResult(accepted=np.zeros(0, dtype=np.intp))
    code = np.zeros(n, dtype=np.int8)
    finite = np.isfinite(obs.pos).all(axis=1) & np.isfinite(obs.vel).all(axis=1) & (obs.send_ns > 0) & (obs.seq >= 0)
    code[~finite] = _CODES["non_finite"]
    pos = np.where(finite[:, None], obs.pos, 0.0)
    code[(code == _OK) & ~_inside(pos, airspace)] = _CODES["out_of_airspace"]
    tol_ns = int(clock_tolerance_s * 1e9)
    code[(code == _OK) & (obs.send_ns > obs.recv_ns + tol_ns)] = _CODES["future"]

    # rows only for packets that passed the stateless checks, so garbage never creates tracks
    live_idx = np.flatnonzero(code == _OK)
    rows = np.zeros(n, dtype=np.intp)
    ids = obs.vehicle_id
    live_rows, created = tracks.indices([ids[i] for i in live_idx.tolist()])
    rows[live_idx] = live_rows
    if obs.operator is not None and live_idx.size:
        _check_owner(tracks, code, rows, live_idx, obs.operator)
    if bounds is not None and live_idx.size:
        _check_plausible(tracks, code, rows, obs, pos, bounds)
    seq, send = obs.seq, obs.send_ns
    last_seq = tracks.seq[rows]
    last_send = tracks.send_ns[rows]
    mask = tracks.seen_mask[rows]
    known = tracks.has_state[rows]
    back = last_seq - seq  # > 0: older than the track
    live = code == _OK

    same = live & known & (back == 0)
    code[same & (send == last_send)] = _CODES["duplicate"]
    code[same & (send != last_send)] = _CODES["replayed"]
    older = live & known & (back > 0)
    in_window = older & (back < replay_window)
    bit = np.zeros(n, dtype=np.uint64)
    bit[in_window] = np.left_shift(np.uint64(1), back[in_window].astype(np.uint64))
    seen = in_window & ((mask & bit) != 0)
    code[seen] = _CODES["replayed"]
    reordered = in_window & ~seen & (send < last_send)
    code[reordered] = _CODES["reordered"]
    code[in_window & ~seen & (send >= last_send)] = _CODES["replayed"]
    far = older & ~in_window
    restart = far & (send > last_send)
    code[far & ~restart] = _CODES["replayed"]
    newer = live & (~known | (back < 0))
    code[newer & known & (send <= last_send)] = _CODES["replayed"]

    # within the batch: the same (row, seq) twice is a duplicate of the first
    cand = np.flatnonzero((code == _OK) | (code == _CODES["reordered"]))
    if cand.size > 1:
        key = rows[cand].astype(np.int64) * (1 << 40) + seq[cand]
        _, first = np.unique(key, return_index=True)
        dup = np.ones(cand.size, dtype=bool)
        dup[first] = False
        code[cand[dup]] = _CODES["duplicate"]

    _reject_inconsistent_times(code, rows, seq, send)
    accepted = np.flatnonzero(code == _OK)
    reordered_idx = np.flatnonzero(code == _CODES["reordered"])
    reset_rows = np.unique(rows[accepted[restart[accepted]]])
    if reset_rows.size:
        # a restarted broadcaster starts a fresh window
        tracks.seq[reset_rows] = -1
        tracks.seen_mask[reset_rows] = 0
        tracks.has_state[reset_rows] = False

    _mark_reordered(tracks, rows[reordered_idx], back[reordered_idx])
    updated = _apply_newest(tracks, rows, accepted, obs, replay_window)

    counts: dict[str, int] = {}
    rejections: list[Rejection] = []
    for kind, c in _CODES.items():
        idx = np.flatnonzero(code == c)
        if idx.size:
            counts[kind] = int(idx.size)
            ops = obs.operator
            if kind == "foreign_operator" and ops is not None:
                rejections.extend(
                    Rejection(
                        kind,
                        obs.vehicle_id[i],
                        int(seq[i]),
                        int(obs.recv_ns[i]),
                        f"state of {obs.vehicle_id[i]} on operator {ops[i]}'s key; "
                        f"it belongs to {tracks.owner_of(int(rows[i]))}",
                        operator=ops[i],
                    )
                    for i in idx.tolist()
                )
            elif ops is not None:
                rejections.extend(
                    Rejection(kind, obs.vehicle_id[i], int(seq[i]), int(obs.recv_ns[i]), operator=ops[i])
                    for i in idx.tolist()
                )
            else:
                rejections.extend(
                    Rejection(kind, obs.vehicle_id[i], int(seq[i]), int(obs.recv_ns[i])) for i in idx.tolist()
                )
    if reset_rows.size:
        counts["seq_reset"] = int(reset_rows.size)
    link_index = np.sort(np.r_[accepted, reordered_idx]).astype(np.intp)
    return AcceptResult(
        accepted=accepted,
        counts=counts,
        rejections=rejections,
        created_rows=created,
        reset_rows=reset_rows,
        link_rows=rows[link_index],
        link_index=link_index,
        updated_rows=updated,
    )


def _check_owner(
    tracks: TrackTable,
    code: npt.NDArray[np.int8],
    rows: npt.NDArray[np.intp],
    live_idx: npt.NDArray[np.intp],
    operator: Sequence[str],
) -> None:
    """Refuse as ``foreign_operator`` every live state whose key's operator does not own its vehicle.

    A row without an owner (unregistered, never seen) is claimed by the first
    of the batch's live states for it; the batch's others on another
    operator's key are refused with it.
    """
    if isinstance(operator, OperatorColumn):
        key_op = tracks.operator_codes(operator.names)[operator.idx[live_idx]]
    elif live_idx.size == len(operator):
        key_op = tracks.operator_codes(operator)
    else:
        key_op = tracks.operator_codes([operator[i] for i in live_idx.tolist()])
    r = rows[live_idx]
    owner = tracks.owner[r]
    unowned = owner < 0
    if unowned.any():
        first_rows, first = np.unique(r[unowned], return_index=True)
        tracks.owner[first_rows] = key_op[np.flatnonzero(unowned)[first]]
        owner = tracks.owner[r]
    code[live_idx[owner != key_op]] = _CODES["foreign_operator"]


def _check_plausible(
    tracks: TrackTable,
    code: npt.NDArray[np.int8],
    rows: npt.NDArray[np.intp],
    obs: Observations,
    pos: FloatArray,
    bounds: KinematicBounds,
) -> None:
    """Refuse as ``implausible`` every live state that its vehicle's reference estimate cannot have reached.

    The reference is the held track; for a vehicle without one yet, the first of its live states
    in this batch (in arrival order): a forgery that answers a first broadcast within the same
    cycle is judged against it.
    """
    live = np.flatnonzero(code == _OK)
    if live.size == 0:
        return
    held = tracks.has_state[rows[live]] & (
        (obs.send_ns[live] - tracks.send_ns[rows[live]]) * 1e-9 <= bounds.horizon_s
    )  # a track silent past the horizon is no reference
    if live.size == rows.size and held.all():  # the common cycle: every state valid, every track held
        speed, speed_noise, noise = bounds.per_row(rows)
        reach = bounds.slack * (speed + speed_noise) * (np.abs(obs.send_ns - tracks.send_ns[rows]) * 1e-9)
        reach += 2.0 * noise + bounds.margin_m
        d = pos - tracks.pos[rows]
        code[np.einsum("ij,ij->i", d, d) > reach * reach] = _CODES["implausible"]
        return
    idx = live[held]
    ref_pos, ref_send = tracks.pos[rows[idx]], tracks.send_ns[rows[idx]]
    new = live[~held]
    if new.size > 1:
        r_new = rows[new]
        first_rows, first = np.unique(r_new, return_index=True)
        if first_rows.size < new.size:
            ref = new[first[np.searchsorted(first_rows, r_new)]]
            later = new != ref
            idx = np.r_[idx, new[later]]
            ref_pos = np.r_[ref_pos, pos[ref[later]]]
            ref_send = np.r_[ref_send, obs.send_ns[ref[later]]]
    if idx.size == 0:
        return
    speed, speed_noise, noise = bounds.per_row(rows[idx])
    dt_s = np.abs(obs.send_ns[idx] - ref_send).astype(np.float64) * 1e-9
    reach = bounds.slack * (speed + speed_noise) * dt_s + 2.0 * noise + bounds.margin_m
    d = pos[idx] - ref_pos
    far = np.einsum("ij,ij->i", d, d) > reach * reach
    code[idx[far]] = _CODES["implausible"]


def _reject_inconsistent_times(
    code: npt.NDArray[np.int8], rows: npt.NDArray[np.intp], seq: IntArray, send: IntArray
) -> None:
    """Within one batch, a higher sequence number of a vehicle must carry a later send time.

    A packet whose send time is not later than that of a lower sequence
    number of the same vehicle in the batch is ``replayed`` (checked against
    the track, this already holds across batches; it matters for a vehicle's
    first batch, where there is no track to compare with).
    """
    idx = np.flatnonzero(code == _OK)
    if idx.size < 2:
        return
    r, q = rows[idx], seq[idx]
    order = np.lexsort((q, r))
    r_s = r[order]
    group = np.r_[0, np.cumsum(r_s[1:] != r_s[:-1])]
    if group[-1] == idx.size - 1:
        return  # one packet per vehicle: nothing to compare
    _, send_rank = np.unique(send[idx][order], return_inverse=True)
    key = group.astype(np.int64) * (idx.size + 1) + send_rank.reshape(-1)
    running = np.maximum.accumulate(key)
    first = np.r_[True, r_s[1:] != r_s[:-1]]
    prev = np.r_[-1, running[:-1]]
    bad = ~first & (prev >= key)
    code[idx[order[bad]]] = _CODES["replayed"]


def _mark_reordered(tracks: TrackTable, rows: npt.NDArray[np.intp], back: IntArray) -> None:
    if rows.size == 0:
        return
    bits = np.left_shift(np.uint64(1), back.astype(np.uint64))
    np.bitwise_or.at(tracks.seen_mask, rows, bits)


def _apply_newest(
    tracks: TrackTable, rows: npt.NDArray[np.intp], accepted: npt.NDArray[np.intp], obs: Observations, window: int
) -> npt.NDArray[np.intp]:
    """Move each track to its newest accepted packet and update the replay window; returns the rows moved."""
    if accepted.size == 0:
        return np.zeros(0, dtype=np.intp)
    r = rows[accepted]
    s = obs.seq[accepted]
    order = np.lexsort((s, r))
    r_sorted = r[order]
    last_of_row = np.r_[r_sorted[1:] != r_sorted[:-1], True]
    newest = accepted[order[last_of_row]]
    nr = rows[newest]
    old_seq = np.where(tracks.has_state[nr], tracks.seq[nr], obs.seq[newest])
    shift = (obs.seq[newest] - old_seq).astype(np.uint64)
    big = shift >= np.uint64(64)
    mask = np.where(big, np.uint64(0), tracks.seen_mask[nr] << np.where(big, np.uint64(0), shift))
    mask = np.where(tracks.has_state[nr], mask, np.uint64(0))
    tracks.seen_mask[nr] = mask
    tracks.seq[nr] = obs.seq[newest]
    tracks.send_ns[nr] = obs.send_ns[newest]
    tracks.recv_ns[nr] = obs.recv_ns[newest]
    tracks.pos[nr] = obs.pos[newest]
    tracks.vel[nr] = obs.vel[newest]
    if obs.accuracy is not None:
        tracks.accuracy[nr] = obs.accuracy[newest]
    tracks.has_state[nr] = True
    # every accepted seq within the window of the new latest, including the newest itself
    back = tracks.seq[r] - s
    within = back < window
    bits = np.left_shift(np.uint64(1), back[within].astype(np.uint64))
    np.bitwise_or.at(tracks.seen_mask, r[within], bits)
    return nr.astype(np.intp)
