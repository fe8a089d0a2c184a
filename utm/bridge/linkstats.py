"""Link statistics measured at the bridge, from the source's own time stamps and sequence numbers (issue 14 §2).

The monitor measures the wire: receive time minus ``send_time_ns``, gaps in
``seq``.  Behind a bridge that is not the source's link: the publisher
numbers ``seq`` itself (so the monitor sees no source loss), and a bridge
without source time stamps puts its own receive time in ``send_time_ns``
(so the monitor sees only the bridge-to-monitor delay).  A
:class:`LinkMeter` is fed by the publisher with each published state and,
by a bridge whose source numbers its packets, with each packet's sequence
number; it reports per vehicle over a sliding window:

- ``interval_mean_s``: mean spacing of the states' time stamps;
- ``delay_*``: the bridge's receive time minus the source's time stamp of
  the state, **only** for states published with ``received_ns`` (the
  bridge had a source time stamp and its own receive time).  Where the
  source has no time stamps the delays are ``None`` and ``delay_basis`` is
  ``receive_time``: *marked*, never guessed.
- ``loss_rate``: from gaps in the source's own packet sequence numbers
  (MAVLink's per-system ``seq``, modulo 256), ``loss_basis`` ``source_seq``;
  ``None`` for a source without them (ADS-B has none).

Pure: no clock (times are arguments), no I/O; :func:`record_measured` writes
reports into the registry for the vehicles it knows.
"""

from __future__ import annotations

import datetime as dt
import logging
import threading
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

__all__ = ["DEFAULT_WINDOW_S", "LinkMeter", "MeasuredLink", "record_measured"]

logger = logging.getLogger(__name__)

DEFAULT_WINDOW_S: Final = 30.0
"""Sliding window of a report (s)."""
_MAX_SAMPLES: Final = 20_000
"""Per vehicle and kind, so a flood cannot grow the meter without bound."""


@dataclass(frozen=True)
class MeasuredLink:
    """One vehicle's link over the window ending at ``measured_at_ns`` (s, fractions; ``None``: not measurable)."""

    vehicle_id: str
    window_s: float
    samples: int
    """States in the window."""
    source_timed: int
    """Of which carried a source time stamp and a receive time (the delay samples)."""
    interval_mean_s: float | None
    loss_rate: float | None
    delay_p50_s: float | None
    delay_p99_s: float | None
    delay_max_s: float | None
    delay_basis: str
    """``source_time`` if the delays come from source time stamps, ``receive_time`` if the source had none."""
    loss_basis: str | None
    """``source_seq``, or ``None`` when the source numbers nothing."""
    measured_at_ns: int


@dataclass
class _Vehicle:
    states: deque[tuple[int, int, int | None]] = field(default_factory=lambda: deque(maxlen=_MAX_SAMPLES))
    """(arrival_ns, send_time_ns, delay_ns or None)"""
    packets: deque[tuple[int, int]] = field(default_factory=lambda: deque(maxlen=_MAX_SAMPLES))
    """(arrival_ns, unwrapped seq)"""
    last_raw: int | None = None
    last_unwrapped: int = 0


def _quantile(sorted_values: list[float], q: float) -> float:
    # nearest rank: a value that was measured, never an interpolation between two
    k = max(0, min(len(sorted_values) - 1, int(-(-q * len(sorted_values) // 1)) - 1))
    return sorted_values[k]


class LinkMeter:
    """Per-vehicle link statistics over a sliding window of arrival times (module docstring).

    The bridge loop feeds it (through the publisher); a reporter thread may
    read it (:class:`utm.bridge.linkstats_feed.LinkStatsFeed`): one lock.
    """

    def __init__(self, *, window_s: float = DEFAULT_WINDOW_S) -> None:
        if not window_s > 0:
            raise ValueError("window_s must be > 0")
        self.window_s = window_s
        self._window_ns = int(window_s * 1e9)
        self._vehicles: dict[str, _Vehicle] = {}
        self._latest_ns = 0
        self._lock = threading.Lock()

    def _vehicle(self, vehicle_id: str) -> _Vehicle:
        v = self._vehicles.get(vehicle_id)
        if v is None:
            v = self._vehicles[vehicle_id] = _Vehicle()
        return v

    def observe_state(self, vehicle_id: str, send_time_ns: int, *, received_ns: int | None = None) -> None:
        """A published state: ``send_time_ns`` as put; ``received_ns`` only if that was a *source* time stamp.

        Without ``received_ns`` the send time is taken as the arrival (it was
        the bridge's receive time) and no delay is measured.
        """
        arrival = send_time_ns if received_ns is None else received_ns
        delay = None if received_ns is None else received_ns - send_time_ns
        with self._lock:
            self._vehicle(vehicle_id).states.append((arrival, send_time_ns, delay))
            self._latest_ns = max(self._latest_ns, arrival)

    def observe_packet(self, vehicle_id: str, seq: int, *, arrival_ns: int, modulus: int = 256) -> None:
        """A packet of any type the source numbered (``seq`` modulo ``modulus``): the basis of the loss rate.

        A step forward (modulo ``modulus``) of at most half the modulus is new
        numbers, so a wrap reads right and the numbers skipped count as lost;
        a larger step is a late (reordered) packet and, like a duplicate,
        adds no number.  So a run of more than half the modulus lost (128 for
        MAVLink) is not seen, and after a source restart up to that many
        packets are not counted until its numbers come round.
        """
        if modulus < 2 or not 0 <= seq < modulus:
            raise ValueError(f"seq {seq!r} must be in [0, {modulus})")
        with self._lock:
            self._packet(self._vehicle(vehicle_id), seq, arrival_ns, modulus)

    def _packet(self, v: _Vehicle, seq: int, arrival_ns: int, modulus: int) -> None:
        if v.last_raw is None:
            v.last_unwrapped = seq
        else:
            step = (seq - v.last_raw) % modulus
            if step == 0 or step > modulus // 2:
                return  # duplicate, or a late packet: no new number
            v.last_unwrapped += step
        v.last_raw = seq
        v.packets.append((arrival_ns, v.last_unwrapped))
        self._latest_ns = max(self._latest_ns, arrival_ns)

    def _trim(self, v: _Vehicle, now_ns: int) -> None:
        start = now_ns - self._window_ns
        while v.states and v.states[0][0] < start:
            v.states.popleft()
        while v.packets and v.packets[0][0] < start:
            v.packets.popleft()

    def report(self, vehicle_id: str, now_ns: int | None = None) -> MeasuredLink | None:
        """The window ending at ``now_ns`` (default: the latest arrival seen); ``None`` if nothing is in it."""
        with self._lock:
            return self._report(vehicle_id, now_ns)

    def _report(self, vehicle_id: str, now_ns: int | None) -> MeasuredLink | None:
        v = self._vehicles.get(vehicle_id)
        now = self._latest_ns if now_ns is None else now_ns
        if v is None:
            return None
        self._trim(v, now)
        if not v.states:
            return None
        sends = sorted(s for _, s, _ in v.states)
        interval = (sends[-1] - sends[0]) / (len(sends) - 1) / 1e9 if len(sends) > 1 else None
        delays = sorted(d / 1e9 for _, _, d in v.states if d is not None)
        loss: float | None = None
        if len(v.packets) > 1:
            numbers = {n for _, n in v.packets}
            expected = max(numbers) - min(numbers) + 1
            loss = 1.0 - len(numbers) / expected
        return MeasuredLink(
            vehicle_id=vehicle_id,
            window_s=self.window_s,
            samples=len(v.states),
            source_timed=len(delays),
            interval_mean_s=interval,
            loss_rate=loss,
            delay_p50_s=_quantile(delays, 0.50) if delays else None,
            delay_p99_s=_quantile(delays, 0.99) if delays else None,
            delay_max_s=delays[-1] if delays else None,
            delay_basis="source_time" if delays else "receive_time",
            loss_basis="source_seq" if loss is not None else None,
            measured_at_ns=now,
        )

    def reports(self, now_ns: int | None = None) -> list[MeasuredLink]:
        """:meth:`report` of every vehicle with states in the window, by vehicle id; forgets the silent ones.

        A forgotten vehicle starts afresh (its packet numbering too) when it is heard again.
        """
        with self._lock:
            out = [self._report(vid, now_ns) for vid in sorted(self._vehicles)]
            # forget vehicles with nothing left in the window: a day of ADS-B sees thousands of aircraft
            for vid in [vid for vid, v in self._vehicles.items() if not v.states and not v.packets]:
                del self._vehicles[vid]
        return [r for r in out if r is not None]


def record_measured(session: Session, reports: Iterable[MeasuredLink], *, source: str) -> int:
    """Append one measured row per report whose vehicle is registered (others are skipped); returns the count.

    Rows are marked ``measured_by="bridge"`` with the report's delay and
    loss basis.  The registry stores delays ``>= 0``: a negative delay (the
    source's clock ahead of the bridge's) is stored as 0.  The caller's unit
    of work commits.
    """
    from utm.registry.links import record_measured_link
    from utm.registry.models import Vehicle

    written = 0
    for r in reports:
        vehicle = session.get(Vehicle, r.vehicle_id)
        if vehicle is None or vehicle.deleted_at is not None:
            continue
        record_measured_link(
            session,
            vehicle_id=r.vehicle_id,
            source=source,
            observed_at=dt.datetime.fromtimestamp(r.measured_at_ns / 1e9, tz=dt.UTC),
            samples=r.samples,
            loss_rate=r.loss_rate,
            delay_p50=_nonneg(r.delay_p50_s),
            delay_p99=_nonneg(r.delay_p99_s),
            delay_max=_nonneg(r.delay_max_s),
            interval_mean=r.interval_mean_s,
            measured_by="bridge",
            delay_basis=r.delay_basis,
            loss_basis=r.loss_basis,
        )
        written += 1
    return written


def _nonneg(x: float | None) -> float | None:
    return None if x is None else max(0.0, x)
