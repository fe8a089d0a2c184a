"""Broadcast link of Assumption 2: period ``T_s``, delay ``tau_d`` with jitter, packet loss, hold-newest.

Every broadcaster ``j`` sends its estimate every ``T_s,j`` (on the engine's
step grid, with a phase).  Each packet is lost or not by the broadcaster's
loss model (:mod:`sim_agents.loss`: i.i.d. ``theta_j`` by default, or
bursty Gilbert-Elliott) — **one draw per packet**, shared by every
receiver, as on a broadcast medium.  A packet sent at ``t`` arrives at
``t + d`` with its own transport delay ``d`` uniform in
``[tau_d,j, tau_d,j + jitter_j]`` (integer ns; ``d = tau_d,j`` without
jitter), so ``tau_dm = tau_d + jitter`` bounds the transport delay of every
received packet.  With jitter packets can arrive out of order; receivers
hold the **newest** packet received (highest sequence number; Remark 2,
eq. packetloss): an older packet arriving after a newer one is discarded,
and between arrivals, and when packets are lost, the held value stays.
Because the realisation is shared, one held value per broadcaster serves
every receiver, and a monitor fed with exactly the delivered packets sees
what the vehicles saw.

The link counts, per broadcaster, the current run of consecutive lost
packets (``run_now``) and the longest so far (``run_max``).  With at most
``n`` losses in a row the held age at a step is below
``tau_dm + (n + 1) T_s`` (:mod:`utm.core.heldage`).

Time is kept as integer steps ``k`` of ``tick_ns`` nanoseconds (``t = k h``),
so "has it arrived" never depends on float rounding.  A delay that is not a
multiple of the step is recorded exactly (``arrival_ns = send_ns + d``)
and becomes visible at the first step at or after it.

Loss draws come from ``rng`` and jitter draws from ``jitter_rng``, streams
of their own: adding jitter does not change which packets are lost, and
with the defaults (Bernoulli ``theta``, no jitter) the draws are those the
link always made.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray
from sim_agents.loss import BernoulliLoss, LossModel
from utm.errors import DomainError

__all__ = ["BroadcastLink", "Packets"]

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Packets:
    """A set of packets, one row each.

    ``arrival_ns`` is ``send_ns`` plus the packet's own transport delay (also
    for lost packets, which never arrive: see ``lost``).  ``p_hat`` (m) is the broadcaster's position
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
    """Delay line with jitter, loss and hold-newest for ``n`` broadcasters (see the module docstring).

    Parameters
    ----------
    period_ticks : (n,) ``T_s`` of each broadcaster in steps, ``>= 1``.
    phase_ticks : (n,) step offset of each broadcaster's schedule, ``0 <= phase < period``.
    delay_ns : (n,) ``tau_d`` in ns, ``>= 0``: the smallest transport delay.
    theta : (n,) loss probability, ``0 <= theta <= 1`` (used when ``loss`` is not given).
    tick_ns : step ``h`` in ns.
    rng : the generator for the loss draws (a stream of its own, so the
        loss realisation does not change when noise models change).
    jitter_ns : (n,) ns, ``>= 0``: each packet's delay is uniform in
        ``[delay_ns, delay_ns + jitter_ns]`` (default 0: every packet ``delay_ns``).
    jitter_rng : the generator for the delay draws; required when any jitter is > 0.
    loss : the loss model (:mod:`sim_agents.loss`); default ``BernoulliLoss(theta)``.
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
        jitter_ns: npt.ArrayLike | None = None,
        jitter_rng: np.random.Generator | None = None,
        loss: LossModel | None = None,
    ) -> None:
        self.period = np.asarray(period_ticks, dtype=np.int64)
        self.phase = np.asarray(phase_ticks, dtype=np.int64)
        self.delay_ns = np.asarray(delay_ns, dtype=np.int64)
        self.theta = np.asarray(theta, dtype=np.float64)
        n = self.period.shape[0]
        self.jitter_ns = np.zeros(n, np.int64) if jitter_ns is None else np.asarray(jitter_ns, dtype=np.int64)
        for name, arr in (
            ("phase", self.phase),
            ("tau_d", self.delay_ns),
            ("theta", self.theta),
            ("jitter", self.jitter_ns),
        ):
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
        if np.any(self.jitter_ns < 0):
            raise DomainError("jitter", "must be >= 0")
        if not np.all(np.isfinite(self.theta)) or np.any((self.theta < 0) | (self.theta > 1)):
            raise DomainError("theta", "must be in [0, 1]")
        self.jittered = bool(np.any(self.jitter_ns > 0))
        if self.jittered and jitter_rng is None:
            raise DomainError("jitter", "a jittered link needs jitter_rng")
        self.loss: LossModel = BernoulliLoss(self.theta) if loss is None else loss
        if self.loss.n != n:
            raise DomainError("loss", f"needs one state per broadcaster ({n}), has {self.loss.n}")
        self.n = n
        self.tick_ns = int(tick_ns)
        self.rng = rng
        self.jitter_rng = jitter_rng
        self.delay_ticks = -(-self.delay_ns // self.tick_ns)  # ceil: visible at the first step >= arrival
        self.max_delay_ticks = -(-(self.delay_ns + self.jitter_ns) // self.tick_ns)
        # The ring is keyed by ARRIVAL step: slot a % depth holds, per sender,
        # the newest packet becoming visible at step a.  Depth max_delay_ticks + 1
        # suffices: when send(k) writes, every undelivered entry has an arrival
        # step in [k, k + D] (deliver(k - 1) took those before k; a packet sent
        # at or before k arrives at most D = max delay ticks after it), and the
        # D + 1 steps of that window fall in D + 1 distinct slots.  So a write
        # only ever lands on an entry with the same arrival step (an older send
        # of the same sender: the new one has the higher seq and replaces it) or
        # on a stale, already delivered one; deliver(k) reads slot k % depth and
        # takes only entries stamped with step k.  One send and one deliver per
        # step, each O(n).
        depth = int(self.max_delay_ticks.max(initial=0)) + 1
        self._depth = depth
        self._buf_step = np.full((depth, n), np.iinfo(np.int64).min, dtype=np.int64)
        self._buf_seq = np.zeros((depth, n), dtype=np.int64)
        self._buf_send_ns = np.zeros((depth, n), dtype=np.int64)
        self._buf_arrival_ns = np.zeros((depth, n), dtype=np.int64)
        self._buf_p = np.zeros((depth, n, 3))
        self._buf_v = np.zeros((depth, n, 3))
        self.next_seq = np.zeros(n, dtype=np.int64)
        self.received = np.zeros(n, dtype=bool)
        self.held_p = np.full((n, 3), np.nan)
        self.held_v = np.full((n, 3), np.nan)
        self.held_seq = np.full(n, -1, dtype=np.int64)
        self.held_send_ns = np.zeros(n, dtype=np.int64)
        self.run_now = np.zeros(n, dtype=np.int64)
        """(n,) consecutive packets lost since the broadcaster's latest packet that was not lost."""
        self.run_max = np.zeros(n, dtype=np.int64)
        """(n,) longest run of consecutive lost packets so far."""

    def sending(self, k: int) -> npt.NDArray[np.intp]:
        """Indices of the broadcasters whose schedule has a packet at step ``k``."""
        return np.flatnonzero((k - self.phase) % self.period == 0)

    def send(self, k: int, p_hat: FloatArray, v: FloatArray) -> Packets:
        """Broadcast at step ``k`` from every scheduled sender; ``p_hat``, ``v`` are (n, 3) for all vehicles.

        Call once per step, before :meth:`deliver` of the same step.
        """
        idx = self.sending(k)
        send_ns = np.full(idx.shape[0], k * self.tick_ns, dtype=np.int64)
        lost = self.loss.draw(idx, self.rng)
        delay = self.delay_ns[idx]
        if self.jitter_rng is not None and self.jittered:
            delay = delay + self.jitter_rng.integers(0, self.jitter_ns[idx] + 1)
        arrival_ns = send_ns + delay
        seq = self.next_seq[idx].copy()
        self.next_seq[idx] += 1
        run = np.where(lost, self.run_now[idx] + 1, 0)
        self.run_now[idx] = run
        self.run_max[idx] = np.maximum(self.run_max[idx], run)
        ok = ~lost
        j = idx[ok]
        at = k + (-(-delay[ok] // self.tick_ns))
        slot = at % self._depth
        self._buf_step[slot, j] = at
        self._buf_seq[slot, j] = seq[ok]
        self._buf_send_ns[slot, j] = send_ns[ok]
        self._buf_arrival_ns[slot, j] = arrival_ns[ok]
        self._buf_p[slot, j] = p_hat[j]
        self._buf_v[slot, j] = v[j]
        return Packets(
            sender=idx,
            seq=seq,
            send_ns=send_ns,
            arrival_ns=arrival_ns,
            lost=lost,
            p_hat=p_hat[idx].copy(),
            v=v[idx].copy(),
        )

    def deliver(self, k: int) -> Packets:
        """Packets that become visible at step ``k`` and are newer than the held ones; those become held.

        Call once per step.  A packet overtaken by a newer one of the same
        sender (possible with jitter) is not delivered: a hold-newest receiver
        drops it.
        """
        slot = k % self._depth
        arriving = (self._buf_step[slot] == k) & (self._buf_seq[slot] > self.held_seq)
        idx = np.flatnonzero(arriving)
        p = self._buf_p[slot, idx]
        v = self._buf_v[slot, idx]
        seq = self._buf_seq[slot, idx]
        send_ns = self._buf_send_ns[slot, idx]
        self.held_p[idx] = p
        self.held_v[idx] = v
        self.held_seq[idx] = seq
        self.held_send_ns[idx] = send_ns
        self.received[idx] = True
        return Packets(
            sender=idx,
            seq=seq,
            send_ns=send_ns,
            arrival_ns=self._buf_arrival_ns[slot, idx],
            lost=np.zeros(idx.shape[0], dtype=bool),
            p_hat=p,
            v=v,
        )
