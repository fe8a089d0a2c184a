"""Broadcast link of Assumption 2: period ``T_s``, delay ``tau_d``, Bernoulli loss ``theta``, hold-last-value.

Every broadcaster ``j`` sends its estimate every ``T_s,j`` (on the engine's
step grid, with a phase), each packet is lost with probability
``theta_j`` — **one draw per packet**, shared by every receiver, as on a
broadcast medium — and a packet sent at ``t`` arrives at ``t + tau_d,j``
(a delay line).  Receivers hold the last packet received (Remark 2,
eq. packetloss): between arrivals, and when packets are lost, the held value
stays.  Because the realisation is shared, one held value per broadcaster
serves every receiver, and a monitor fed with exactly the delivered packets
sees what the vehicles saw.

Time is kept as integer steps ``k`` of ``tick_ns`` nanoseconds (``t = k h``),
so "has it arrived" never depends on float rounding.  A delay that is not a
multiple of the step is recorded exactly (``arrival_ns = send_ns + tau_d``)
and becomes visible at the first step at or after it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray
from utm.errors import DomainError

__all__ = ["BroadcastLink", "Packets"]

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Packets:
    """A set of packets, one row each.

    ``arrival_ns`` is ``send_ns + tau_d`` (also for lost packets, which never
    arrive: see ``lost``).  ``p_hat`` (m) is the broadcaster's position
    estimate in the airspace ENU frame and ``v`` (m/s) its velocity.
    """

    sender: npt.NDArray[np.intp]
    seq: IntArray
    send_ns: IntArray
    arrival_ns: IntArray
    lost: BoolArray
    p_hat: FloatArray
    v: FloatArray

    def __len__(self) -> int:
        return int(self.sender.shape[0])

    @staticmethod
    def concatenate(parts: list[Packets]) -> Packets:
        """One :class:`Packets` with the rows of ``parts`` in order."""
        if not parts:
            return Packets(
                sender=np.zeros(0, np.intp),
                seq=np.zeros(0, np.int64),
                send_ns=np.zeros(0, np.int64),
                arrival_ns=np.zeros(0, np.int64),
                lost=np.zeros(0, bool),
                p_hat=np.zeros((0, 3)),
                v=np.zeros((0, 3)),
            )
        return Packets(
            sender=np.concatenate([p.sender for p in parts]),
            seq=np.concatenate([p.seq for p in parts]),
            send_ns=np.concatenate([p.send_ns for p in parts]),
            arrival_ns=np.concatenate([p.arrival_ns for p in parts]),
            lost=np.concatenate([p.lost for p in parts]),
            p_hat=np.concatenate([p.p_hat for p in parts]),
            v=np.concatenate([p.v for p in parts]),
        )

    def to_bytes(self) -> bytes:
        """Canonical bytes of every field, for byte-equality checks of two runs."""
        return b"".join(
            np.ascontiguousarray(a).tobytes()
            for a in (self.sender, self.seq, self.send_ns, self.arrival_ns, self.lost, self.p_hat, self.v)
        )


class BroadcastLink:
    """Delay line, loss and hold-last-value for ``n`` broadcasters (see the module docstring).

    Parameters
    ----------
    period_ticks : (n,) ``T_s`` of each broadcaster in steps, ``>= 1``.
    phase_ticks : (n,) step offset of each broadcaster's schedule, ``0 <= phase < period``.
    delay_ns : (n,) ``tau_d`` in ns, ``>= 0``.
    theta : (n,) loss probability, ``0 <= theta <= 1``.
    tick_ns : step ``h`` in ns.
    rng : the generator for the loss draws (a stream of its own, so the
        loss realisation does not change when noise models change).
    """

    def __init__(
        self,
        *,
        period_ticks: npt.ArrayLike,
        phase_ticks: npt.ArrayLike,
        delay_ns: npt.ArrayLike,
        theta: npt.ArrayLike,
        tick_ns: int,
        rng: np.random.Generator,
    ) -> None:
        self.period = np.asarray(period_ticks, dtype=np.int64)
        self.phase = np.asarray(phase_ticks, dtype=np.int64)
        self.delay_ns = np.asarray(delay_ns, dtype=np.int64)
        self.theta = np.asarray(theta, dtype=np.float64)
        n = self.period.shape[0]
        for name, arr in (("phase", self.phase), ("tau_d", self.delay_ns), ("theta", self.theta)):
            if arr.shape != (n,):
                raise DomainError(name, f"needs one value per broadcaster ({n}), got shape {arr.shape}")
        if tick_ns <= 0:
            raise DomainError("step", f"must be > 0, got {tick_ns} ns")
        if np.any(self.period < 1):
            raise DomainError("T_s", "must be at least one step")
        if np.any((self.phase < 0) | (self.phase >= self.period)):
            raise DomainError("phase", "must be in [0, T_s) steps")
        if np.any(self.delay_ns < 0):
            raise DomainError("tau_d", "must be >= 0")
        if not np.all(np.isfinite(self.theta)) or np.any((self.theta < 0) | (self.theta > 1)):
            raise DomainError("theta", "must be in [0, 1]")
        self.n = n
        self.tick_ns = int(tick_ns)
        self.rng = rng
        self.delay_ticks = -(-self.delay_ns // self.tick_ns)  # ceil: visible at the first step >= arrival
        depth = int(self.delay_ticks.max(initial=0)) + 1
        self._depth = depth
        self._buf_step = np.full((depth, n), np.iinfo(np.int64).min, dtype=np.int64)
        self._buf_ok = np.zeros((depth, n), dtype=bool)
        self._buf_seq = np.zeros((depth, n), dtype=np.int64)
        self._buf_p = np.zeros((depth, n, 3))
        self._buf_v = np.zeros((depth, n, 3))
        self.next_seq = np.zeros(n, dtype=np.int64)
        self.received = np.zeros(n, dtype=bool)
        self.held_p = np.full((n, 3), np.nan)
        self.held_v = np.full((n, 3), np.nan)
        self.held_seq = np.full(n, -1, dtype=np.int64)
        self.held_send_ns = np.zeros(n, dtype=np.int64)
        self._cols = np.arange(n)

    def sending(self, k: int) -> npt.NDArray[np.intp]:
        """Indices of the broadcasters whose schedule has a packet at step ``k``."""
        return np.flatnonzero((k - self.phase) % self.period == 0)

    def send(self, k: int, p_hat: FloatArray, v: FloatArray) -> Packets:
        """Broadcast at step ``k`` from every scheduled sender; ``p_hat``, ``v`` are (n, 3) for all vehicles."""
        idx = self.sending(k)
        send_ns = np.full(idx.shape[0], k * self.tick_ns, dtype=np.int64)
        lost = self.rng.random(idx.shape[0]) < self.theta[idx]
        seq = self.next_seq[idx].copy()
        self.next_seq[idx] += 1
        slot = k % self._depth
        self._buf_step[slot, idx] = k
        self._buf_ok[slot, idx] = ~lost
        self._buf_seq[slot, idx] = seq
        self._buf_p[slot, idx] = p_hat[idx]
        self._buf_v[slot, idx] = v[idx]
        return Packets(
            sender=idx,
            seq=seq,
            send_ns=send_ns,
            arrival_ns=send_ns + self.delay_ns[idx],
            lost=lost,
            p_hat=p_hat[idx].copy(),
            v=v[idx].copy(),
        )

    def deliver(self, k: int) -> Packets:
        """Packets that become visible at step ``k``; the held values are updated with them."""
        sent_at = k - self.delay_ticks
        slot = sent_at % self._depth
        arriving = (self._buf_step[slot, self._cols] == sent_at) & self._buf_ok[slot, self._cols]
        idx = np.flatnonzero(arriving)
        s = slot[idx]
        p = self._buf_p[s, idx]
        v = self._buf_v[s, idx]
        seq = self._buf_seq[s, idx]
        send_ns = sent_at[idx] * self.tick_ns
        self.held_p[idx] = p
        self.held_v[idx] = v
        self.held_seq[idx] = seq
        self.held_send_ns[idx] = send_ns
        self.received[idx] = True
        return Packets(
            sender=idx,
            seq=seq,
            send_ns=send_ns,
            arrival_ns=send_ns + self.delay_ns[idx],
            lost=np.zeros(idx.shape[0], dtype=bool),
            p_hat=p,
            v=v,
        )
