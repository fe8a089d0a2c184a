"""Short history of each track, so an ownship's estimate can be judged against what it held of the obstacle.

Why: the paper's ``e_o(t) = xi_hat(t) - xi_hat_o(t)`` is formed **on board**,
from the ownship's current estimate and the obstacle's held, delayed one.
The monitor receives the ownship's estimate late too (sent at ``s_i``).
Comparing it with the obstacle's *latest* estimate mixes times: the
obstacle looks ``age_i`` seconds fresher than it was to the ownship, and
``||e_o||`` comes out too small by up to ``v_o * age_i``.  Alignment takes
instead the obstacle's estimate **as the monitor held it at ``s_i``**: when
the obstacle's broadcast reaches the ownship as it reaches the monitor
(same delay and losses; clocks in agreement), that is exactly the
estimate the ownship held when it sent its own, so the monitor reproduces
the on-board ``e_o(s_i)``.

Each row keeps ``depth`` slots, one per ``step_s`` bucket of receive time
(the newest packet of the bucket wins), so the reconstruction is exact up
to ``step_s`` of hold time: an error of at most ``v_o * step_s``.  Memory:
40 bytes per slot (positions as float32, 4 mm at 50 km).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["StateHistory"]

IntArray = npt.NDArray[np.int64]
IntpArray = npt.NDArray[np.intp]


class StateHistory:
    """Per-row rings of ``(recv_ns, send_ns, pos, vel)`` bucketed by ``step_s`` (aligned with the track table)."""

    def __init__(self, depth: int = 32, step_s: float = 0.1) -> None:
        self.depth = int(depth)
        self.step_ns = int(step_s * 1e9)
        self.recv_ns: IntArray = np.zeros((0, self.depth), dtype=np.int64)
        self.send_ns: IntArray = np.zeros((0, self.depth), dtype=np.int64)
        self.pos = np.zeros((0, self.depth, 3), dtype=np.float32)
        self.vel = np.zeros((0, self.depth, 3), dtype=np.float32)
        self.head: IntArray = np.zeros(0, dtype=np.int64)  # slot of the newest bucket; -1 = empty
        self.bucket: IntArray = np.zeros(0, dtype=np.int64)

    def grow(self, capacity: int) -> None:
        old = self.head.shape[0]
        if capacity <= old:
            return
        for name in ("recv_ns", "send_ns", "pos", "vel"):
            arr = getattr(self, name)
            new = np.zeros((capacity, *arr.shape[1:]), dtype=arr.dtype)
            new[:old] = arr
            setattr(self, name, new)
        for name, fill in (("head", -1), ("bucket", -1)):
            arr = np.full(capacity, fill, dtype=np.int64)
            arr[:old] = getattr(self, name)
            setattr(self, name, arr)

    def reset(self, rows: IntpArray) -> None:
        self.head[rows] = -1
        self.bucket[rows] = -1
        self.recv_ns[rows] = 0

    def record(
        self,
        rows: IntpArray,
        recv_ns: IntArray,
        send_ns: IntArray,
        pos: npt.NDArray[np.float64],
        vel: npt.NDArray[np.float64],
    ) -> None:
        """Store the new state of each row (one per row: the tracks' newest accepted packet)."""
        if rows.size == 0 or self.depth == 0:
            return
        b = recv_ns // max(self.step_ns, 1)
        new_bucket = b != self.bucket[rows]
        slot = np.where(new_bucket, (self.head[rows] + 1) % self.depth, np.maximum(self.head[rows], 0))
        self.head[rows] = slot
        self.bucket[rows] = b
        self.recv_ns[rows, slot] = recv_ns
        self.send_ns[rows, slot] = send_ns
        self.pos[rows, slot] = pos
        self.vel[rows, slot] = vel

    def as_of(
        self, rows: IntpArray, t_ns: IntArray
    ) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64], npt.NDArray[np.float64], IntArray]:
        """The state each row was held at ``t_ns`` (newest slot received at or before it).

        Returns ``found`` (False where nothing that old is kept; the caller
        then uses the current track), positions, velocities and send times.
        """
        # Walk back from the newest slot: slots are in receive order, and nearly every lookup
        # ends at the newest or the one before, so this touches O(m) values instead of O(m * depth).
        m = rows.size
        best = np.zeros(m, dtype=np.int64)
        found = np.zeros(m, dtype=bool)
        head = self.head[rows]
        todo = np.flatnonzero(head >= 0)
        for back in range(self.depth):
            if todo.size == 0:
                break
            slot = (head[todo] - back) % self.depth
            recv = self.recv_ns[rows[todo], slot]
            hit = (recv > 0) & (recv <= t_ns[todo])
            best[todo[hit]] = slot[hit]
            found[todo[hit]] = True
            # an empty slot means the ring has not wrapped yet: nothing older exists
            todo = todo[~hit & (recv > 0)]
        take = (rows, best)
        return (
            found,
            self.pos[take].astype(np.float64),
            self.vel[take].astype(np.float64),
            self.send_ns[take],
        )
