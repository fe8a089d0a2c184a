"""Track table: the latest accepted estimate of every vehicle, in numpy arrays.

Hold-last-value, as the paper's receiver (eq. (packetloss)): a track keeps
its last accepted position and velocity until a newer packet arrives.
Rows are indexed by a dense integer assigned on first sight of a vehicle id
and never reused, so indices can key pair state.  Capacity doubles on
demand; 100,000 vehicles take about 10 MB.

Each row also has an **owner**, the operator whose keys may carry its
states (``utm/v2/<airspace>/state/<operator>/<vehicle_id>``): the registry's
operator of a registered vehicle (:meth:`TrackTable.set_registry_owners`,
at every registry load), otherwise the operator whose key first carried an
accepted-looking state of it (a claim).  Operators are interned as small
integer codes so that the check is vectorised.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Protocol, TypeVar

import numpy as np
import numpy.typing as npt

__all__ = ["TrackTable"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class TrackTable:
    """Latest estimate per vehicle.

    Arrays (row ``k`` = vehicle ``ids[k]``):

    - ``pos`` ``(cap, 3)``: ENU position (m); ``vel`` ``(cap, 3)``: ENU velocity (m/s);
    - ``send_ns`` / ``recv_ns``: send and receive time of that estimate (ns since the Unix epoch);
    - ``seq``: its sequence number; ``seen_mask``: bit ``d`` set when ``seq - d`` was received
      (the replay window); ``has_state``: whether any packet was accepted yet;
    - ``owner``: code of the owning operator (``operators[code]``), ``-1`` while unowned;
    - ``accuracy`` ``(cap, 2)``: bounds of the estimate's F3411 categories, horizontal (m) and speed
      (m/s); NaN when the state reported none, infinity for an unbounded category.
    """

    def __init__(self, capacity: int = 1024) -> None:
        cap = max(16, int(capacity))
        self._index: dict[str, int] = {}
        self.ids: list[str] = []
        self.pos: FloatArray = np.zeros((cap, 3))
        self.vel: FloatArray = np.zeros((cap, 3))
        self.accuracy: FloatArray = np.full((cap, 2), np.nan)
        self.send_ns: IntArray = np.zeros(cap, dtype=np.int64)
        self.recv_ns: IntArray = np.zeros(cap, dtype=np.int64)
        self.seq: IntArray = np.full(cap, -1, dtype=np.int64)
        self.seen_mask: npt.NDArray[np.uint64] = np.zeros(cap, dtype=np.uint64)
        self.has_state: npt.NDArray[np.bool_] = np.zeros(cap, dtype=bool)
        self.owner: npt.NDArray[np.int32] = np.full(cap, -1, dtype=np.int32)
        self.operators: list[str] = []
        self._op_index: dict[str, int] = {}
        self._registry_owner: dict[str, str] = {}
        self._listeners: list[_GrowListener] = []

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def capacity(self) -> int:
        return int(self.seq.shape[0])

    def index_of(self, vehicle_id: str) -> int | None:
        """Row of ``vehicle_id``, or ``None`` if never seen."""
        return self._index.get(vehicle_id)

    def operator_codes(self, operator_ids: Sequence[str]) -> npt.NDArray[np.int32]:
        """Codes of ``operator_ids`` (interned on first sight; codes are never reused)."""
        index = self._op_index
        found = list(map(index.get, operator_ids))
        if None in found:
            for k, code in enumerate(found):
                if code is None:
                    name = operator_ids[k]
                    code = index.get(name)
                    if code is None:
                        code = index[name] = len(self.operators)
                        self.operators.append(name)
                    found[k] = code
        return np.fromiter(found, dtype=np.int32, count=len(found))

    def set_registry_owners(self, owners: dict[str, str]) -> None:
        """Registered vehicle id -> operator: every such row (and every row created later) is owned by it.

        Rows of vehicles the mapping does not name keep their owner (a claim,
        or the registry's previous operator of a vehicle since deleted).
        """
        self._registry_owner = dict(owners)
        rows = [(row, op) for vid, op in self._registry_owner.items() if (row := self._index.get(vid)) is not None]
        if rows:
            idx = np.fromiter((r for r, _ in rows), dtype=np.intp, count=len(rows))
            self.owner[idx] = self.operator_codes([op for _, op in rows])

    def owner_of(self, row: int) -> str | None:
        """Operator owning ``row``, or ``None`` while unowned."""
        code = int(self.owner[row])
        return self.operators[code] if code >= 0 else None

    def registered_owner(self, vehicle_id: str) -> str | None:
        """The registry's operator of ``vehicle_id`` (last loaded snapshot), or ``None``."""
        return self._registry_owner.get(vehicle_id)

    def on_grow(self, listener: _GrowListener) -> None:
        """Call ``listener.grow(new_capacity)`` whenever the table grows (keeps side arrays aligned)."""
        self._listeners.append(listener)
        listener.grow(self.capacity)

    def indices(self, vehicle_ids: Sequence[str]) -> tuple[npt.NDArray[np.intp], list[int]]:
        """Rows of ``vehicle_ids``, creating rows for new ids.

        Returns the rows and the list of rows created by this call.
        """
        index = self._index
        found = list(map(index.get, vehicle_ids))  # C-level loop: the hot path at 100,000 states
        created: list[int] = []
        if None in found:
            for k, row in enumerate(found):
                if row is None:
                    vid = vehicle_ids[k]
                    row = index.get(vid)
                    if row is None:
                        row = len(self.ids)
                        index[vid] = row
                        self.ids.append(vid)
                        created.append(row)
                    found[k] = row
        out = np.fromiter(found, dtype=np.intp, count=len(found))
        if len(self.ids) > self.capacity:
            self._grow(len(self.ids))
        if created and self._registry_owner:
            reg = self._registry_owner
            owned = [(row, reg[self.ids[row]]) for row in created if self.ids[row] in reg]
            if owned:
                idx = np.fromiter((r for r, _ in owned), dtype=np.intp, count=len(owned))
                self.owner[idx] = self.operator_codes([op for _, op in owned])
        return out, created

    def _grow(self, needed: int) -> None:
        cap = self.capacity
        while cap < needed:
            cap *= 2
        self.pos = _resize(self.pos, cap)
        self.vel = _resize(self.vel, cap)
        self.accuracy = _resize(self.accuracy, cap, fill=np.nan)
        self.send_ns = _resize(self.send_ns, cap)
        self.recv_ns = _resize(self.recv_ns, cap)
        self.seq = _resize(self.seq, cap, fill=-1)
        self.seen_mask = _resize(self.seen_mask, cap)
        self.has_state = _resize(self.has_state, cap)
        self.owner = _resize(self.owner, cap, fill=-1)
        for listener in self._listeners:
            listener.grow(cap)

    def active(self, now_ns: int, expiry_s: float) -> npt.NDArray[np.intp]:
        """Rows with a state received within ``expiry_s`` of ``now_ns``."""
        n = len(self.ids)
        limit = now_ns - int(expiry_s * 1e9)
        ok = self.has_state[:n] & (self.recv_ns[:n] >= limit)
        return np.flatnonzero(ok)

    def ids_of(self, rows: Iterable[int]) -> list[str]:
        ids = self.ids
        return [ids[int(r)] for r in rows]


class _GrowListener(Protocol):
    """Anything keeping arrays parallel to the track table."""

    def grow(self, capacity: int) -> None: ...


_T = TypeVar("_T", bound=np.generic)


def _resize(arr: npt.NDArray[_T], cap: int, fill: int | float = 0) -> npt.NDArray[_T]:
    shape = (cap, *arr.shape[1:])
    out = np.full(shape, fill, dtype=arr.dtype)
    out[: arr.shape[0]] = arr
    return out
