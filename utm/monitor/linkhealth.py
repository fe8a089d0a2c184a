"""Link health per broadcaster: interval, loss, delay and silence, measured from received packets.

For every broadcaster the monitor keeps the last ``K`` accepted packets
(sequence number, send time, receive time) in a ring, as arrays of shape
``(capacity, K)``.  From the ring:

- **interval** ``T_s``: ``(max send - min send) / (max seq - min seq)``,
  the sender's period per sequence step;
- **loss**: sequence gaps, ``1 - received / (max seq - min seq + 1)``; a packet
  whose delay exceeds ``tau_dm`` counts as lost, as Remark 3 of the paper
  says it should;
- **delay**: ``receive - send`` (s), median, 99th percentile and maximum.

Clock synchronisation assumption: delay is measured as the monitor's
receive clock minus the broadcaster's send clock, so it is only as good as
the two clocks' agreement.  The service assumes both are disciplined to UTC
(GNSS time or NTP) to well under ``clock_tolerance_s``; a constant offset
shows up as a constant bias in every measured delay, and a broadcaster whose
clock runs ahead by more than the tolerance is rejected as ``future``.

``tau_dm`` has one meaning here as everywhere (:data:`utm.core.TAU_DM_MEANING`):
a bound on the **transport delay** (receive minus send time) of every packet
that counts as received; a later packet counts as lost.

**Loss runs** (for formula 2 certificates): beside the ring, each row keeps
the highest sequence number accepted so far and the longest run of missing
sequence numbers between two accepted packets since the last
:meth:`LinkHealth.take_runs` (``seq - highest - 1`` when a packet newer than
every earlier one arrives).  A packet that arrives after a newer one does
not shorten a run already counted: the receiver held the newer one.  Late
packets (delay beyond ``tau_dm``) are not counted as missing here; the held
age check of :mod:`utm.monitor.linkcheck` covers what they do to the age.

Loss above ``theta_m`` is declared only when it is statistically clear: the
Wilson score lower bound (one-sided ``z``) of the loss proportion exceeds
``theta_m``, and at least ``min_span`` sequence numbers are spanned — so a
link exactly at its bound does not raise alarms from sampling noise alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["LinkAssessment", "LinkHealth", "LinkStats", "wilson_lower"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class LinkStats:
    """Measured statistics of broadcasters ``rows`` (arrays of shape ``(m,)``; NaN where unknown)."""

    rows: npt.NDArray[np.intp]
    samples: IntArray
    span: IntArray
    window_s: FloatArray
    interval_mean_s: FloatArray
    loss_rate: FloatArray
    delay_p50_s: FloatArray
    delay_p99_s: FloatArray
    delay_max_s: FloatArray
    last_seq: IntArray
    last_recv_ns: IntArray


@dataclass(frozen=True)
class LinkAssessment:
    """Judgement of links against assumptions ``(T_s, tau_dm, theta_m)``, arrays of shape ``(m,)``.

    ``loss_rate`` counts late packets (delay > ``tau_dm``) as lost.
    """

    rows: npt.NDArray[np.intp]
    loss_rate: FloatArray
    late_rate: FloatArray
    silent_s: FloatArray
    loss_violated: npt.NDArray[np.bool_]
    delay_violated: npt.NDArray[np.bool_]
    stale: npt.NDArray[np.bool_]

    @property
    def violated(self) -> npt.NDArray[np.bool_]:
        return self.loss_violated | self.delay_violated | self.stale


def wilson_lower(failures: npt.ArrayLike, trials: npt.ArrayLike, z: float) -> FloatArray:
    """Wilson score lower confidence bound of a proportion ``failures / trials`` (0 where ``trials == 0``)."""
    f = np.asarray(failures, dtype=np.float64)
    n = np.asarray(trials, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n > 0, f / np.maximum(n, 1.0), 0.0)
        z2 = z * z
        centre = p + z2 / (2 * n)
        spread = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
        lo = (centre - spread) / (1 + z2 / n)
    return np.where(n > 0, np.clip(lo, 0.0, 1.0), 0.0)


class LinkHealth:
    """Rings of the last ``window`` accepted packets per broadcaster (aligned with the track table)."""

    def __init__(self, window: int = 64) -> None:
        self.window = int(window)
        self.count: IntArray = np.zeros(0, dtype=np.int64)
        self.seq: IntArray = np.zeros((0, self.window), dtype=np.int64)
        self.send_ns: IntArray = np.zeros((0, self.window), dtype=np.int64)
        self.recv_ns: IntArray = np.zeros((0, self.window), dtype=np.int64)
        self.top_seq: IntArray = np.zeros(0, dtype=np.int64)  # highest sequence number accepted; -1 = none
        self.max_run: IntArray = np.zeros(0, dtype=np.int64)  # longest run of missing numbers since take_runs

    def grow(self, capacity: int) -> None:
        """Extend the rings to ``capacity`` broadcasters (listener of :class:`TrackTable`)."""
        old = self.count.shape[0]
        if capacity <= old:
            return
        k = self.window
        for name in ("seq", "send_ns", "recv_ns"):
            arr = getattr(self, name)
            new = np.zeros((capacity, k), dtype=np.int64)
            new[:old] = arr
            setattr(self, name, new)
        count = np.zeros(capacity, dtype=np.int64)
        count[:old] = self.count
        self.count = count
        for name, fill in (("top_seq", -1), ("max_run", 0)):
            arr = np.full(capacity, fill, dtype=np.int64)
            arr[:old] = getattr(self, name)
            setattr(self, name, arr)

    def reset(self, rows: npt.NDArray[np.intp]) -> None:
        """Forget the history of ``rows`` (a broadcaster restarted its sequence numbers)."""
        self.count[rows] = 0
        self.top_seq[rows] = -1

    def take_runs(self) -> IntArray:
        """Longest run of missing sequence numbers per row since the previous call (then reset to 0)."""
        out = self.max_run.copy()
        self.max_run[:] = 0
        return out

    def record(self, rows: npt.NDArray[np.intp], seq: IntArray, send_ns: IntArray, recv_ns: IntArray) -> None:
        """Append accepted packets (several per row allowed, kept in the given order)."""
        if rows.size == 0:
            return
        order = np.argsort(rows, kind="stable")
        r = rows[order]
        # rank of each packet within its row's group in this call
        start = np.r_[0, np.flatnonzero(r[1:] != r[:-1]) + 1]
        group_len = np.diff(np.r_[start, r.size])
        rank = np.arange(r.size) - np.repeat(start, group_len)
        slot = (self.count[r] + rank) % self.window
        # when one call brings more than `window` packets for a row, later ones win
        self.seq[r, slot] = seq[order]
        self.send_ns[r, slot] = send_ns[order]
        self.recv_ns[r, slot] = recv_ns[order]
        np.add.at(self.count, r, 1)
        self._record_runs(r, seq[order], start)

    def _record_runs(self, r: npt.NDArray[np.intp], seq: IntArray, start: npt.NDArray[np.intp]) -> None:
        """Runs of missing sequence numbers of packets grouped by row (``start``: first index of each group)."""
        # the highest number before each packet: the row's previous top, or an earlier packet of this call
        group = np.repeat(np.arange(start.size), np.diff(np.r_[start, r.size]))
        lo = int(seq.min()) if seq.size else 0
        span = int(seq.max()) - lo + 2 if seq.size else 1
        shifted = seq - lo + group.astype(np.int64) * span  # later groups above earlier ones: one global cummax
        run_max = np.maximum.accumulate(shifted) - group.astype(np.int64) * span + lo
        before = np.r_[np.int64(-1), run_max[:-1]]
        before[start] = -1  # the first packet of a row has no earlier one in this call
        before = np.maximum(before, self.top_seq[r])
        gap = np.where(before >= 0, seq - before - 1, 0)
        np.maximum.at(self.max_run, r, np.maximum(gap, 0))
        np.maximum.at(self.top_seq, r, seq)

    def stats(self, rows: npt.NDArray[np.intp]) -> LinkStats:
        """Statistics of ``rows`` over their current windows."""
        k = self.window
        filled = np.minimum(self.count[rows], k)
        valid = np.arange(k)[None, :] < filled[:, None]
        seq = self.seq[rows]
        send = self.send_ns[rows]
        recv = self.recv_ns[rows]
        big = np.iinfo(np.int64).max
        seq_min = np.where(valid, seq, big).min(axis=1)
        seq_max = np.where(valid, seq, -1).max(axis=1)
        send_min = np.where(valid, send, big).min(axis=1)
        send_max = np.where(valid, send, 0).max(axis=1)
        recv_min = np.where(valid, recv, big).min(axis=1)
        recv_max = np.where(valid, recv, 0).max(axis=1)
        has = filled > 0
        span = np.where(has, seq_max - seq_min + 1, 0)
        steps = span - 1
        with np.errstate(invalid="ignore", divide="ignore"):
            interval = np.where(steps > 0, (send_max - send_min) / np.maximum(steps, 1) * 1e-9, np.nan)
            loss = np.where(span > 0, 1.0 - filled / np.maximum(span, 1), np.nan)
        delay = np.where(valid, (recv - send) * 1e-9, np.inf)
        delay.sort(axis=1)
        idx50 = np.maximum(0, np.floor(0.5 * (filled - 1))).astype(np.intp)
        idx99 = np.maximum(0, np.ceil(0.99 * (filled - 1))).astype(np.intp)
        idxmax = np.maximum(0, filled - 1).astype(np.intp)
        take = np.arange(rows.size)
        p50 = np.where(has, delay[take, idx50], np.nan)
        p99 = np.where(has, delay[take, idx99], np.nan)
        dmax = np.where(has, delay[take, idxmax], np.nan)
        last_slot = (np.maximum(self.count[rows], 1) - 1) % k
        return LinkStats(
            rows=rows,
            samples=filled.astype(np.int64),
            span=span.astype(np.int64),
            window_s=np.where(has, (recv_max - recv_min) * 1e-9, np.nan),
            interval_mean_s=interval,
            loss_rate=loss,
            delay_p50_s=p50,
            delay_p99_s=p99,
            delay_max_s=dmax,
            last_seq=np.where(has, seq_max, -1),
            last_recv_ns=np.where(has, recv[take, last_slot], 0),
        )

    def assess(
        self,
        rows: npt.NDArray[np.intp],
        last_recv_ns: IntArray,
        now_ns: int,
        tau_dm: FloatArray,
        theta_m: FloatArray,
        stale_after: FloatArray,
        z: float,
        min_span: int,
    ) -> LinkAssessment:
        """Judge ``rows`` against per-row assumptions (``tau_dm``, ``theta_m``, silence limit ``stale_after``, s).

        ``last_recv_ns`` is the receive time of each row's latest accepted
        packet (from the track table); silence is ``now - last_recv``.
        """
        k = self.window
        filled = np.minimum(self.count[rows], k)
        valid = np.arange(k)[None, :] < filled[:, None]
        seq = self.seq[rows]
        big = np.iinfo(np.int64).max
        seq_min = np.where(valid, seq, big).min(axis=1)
        seq_max = np.where(valid, seq, -1).max(axis=1)
        span = np.where(filled > 0, seq_max - seq_min + 1, 0)
        delay = (self.recv_ns[rows] - self.send_ns[rows]) * 1e-9
        late = (valid & (delay > tau_dm[:, None])).sum(axis=1)
        missing = span - filled
        lost = missing + late
        with np.errstate(invalid="ignore", divide="ignore"):
            loss_rate = np.where(span > 0, lost / np.maximum(span, 1), np.nan)
            late_rate = np.where(filled > 0, late / np.maximum(filled, 1), np.nan)
        judged = span >= min_span
        loss_violated = judged & (wilson_lower(lost, span, z) > theta_m)
        # delay alone explains the excess when the late packets by themselves exceed theta_m
        delay_violated = loss_violated & (wilson_lower(late, span, z) > theta_m)
        loss_only = loss_violated & ~delay_violated
        silent = ((now_ns - last_recv_ns) * 1e-9).astype(np.float64)
        stale = silent > stale_after
        return LinkAssessment(
            rows=rows,
            loss_rate=loss_rate,
            late_rate=late_rate,
            silent_s=silent,
            loss_violated=loss_only,
            delay_violated=delay_violated,
            stale=stale,
        )
