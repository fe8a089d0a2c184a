"""Replay pacing and fleet batching shared by the file bridges (``mavlink`` tlogs, ``ulog``).

:class:`Pacer` holds a recording to ``speed`` source seconds per wall
second (``None``: as fast as possible) and stays responsive to a stop
request across long gaps.  :class:`Retimer` shifts a recording's send
times by one constant so that its first state is sent "now" (a live
monitor judges delay and age from them; a recording's own times are
minutes to years old).  :class:`BatchWindow` flushes a fleet
publisher's pending :class:`~utm.wire.StateBatch` once its first state is
``window_ns`` of source time old, so a batch holds one source tick of many
vehicles instead of one state, or minutes of them.
"""

from __future__ import annotations

import threading
import time
from typing import Final

import msgspec

from utm.bridge.publish import StatePublisher
from utm.wire import VehicleState

__all__ = ["DEFAULT_BATCH_WINDOW_NS", "BatchWindow", "Pacer", "Retimer"]

DEFAULT_BATCH_WINDOW_NS: Final = 50_000_000
"""A fleet batch spans at most this much source time (50 ms: one tick of a 20 Hz stream)."""


class Pacer:
    """Wait until a source time stamp is due (``speed`` source s per wall s); ``None`` never waits."""

    def __init__(self, speed: float | None, stop: threading.Event) -> None:
        if speed is not None and not speed > 0.0:
            raise ValueError("speed must be > 0")
        self.speed = speed
        self._stop = stop
        self._t0: tuple[float, int] | None = None  # (wall monotonic s, source ns)

    def wait(self, source_ns: int) -> bool:
        """Block until ``source_ns`` is due; ``False`` if stop was requested meanwhile."""
        if self.speed is None:
            return not self._stop.is_set()
        if self._t0 is None:
            self._t0 = (time.monotonic(), source_ns)
            return not self._stop.is_set()
        due = self._t0[0] + (source_ns - self._t0[1]) / 1e9 / self.speed
        while (wait := due - time.monotonic()) > 0:
            if self._stop.wait(min(wait, 0.5)):
                return False
        return not self._stop.is_set()


class BatchWindow:
    """Flush ``publisher``'s batch when it spans ``window_ns`` of source time (no-op without a fleet)."""

    def __init__(self, publisher: StatePublisher, window_ns: int = DEFAULT_BATCH_WINDOW_NS) -> None:
        self._pub = publisher
        self._window_ns = window_ns
        self._since: int | None = None

    def before_publish(self, source_ns: int) -> None:
        """Call before each state goes to the publisher, with its source time."""
        if self._pub.fleet is None:
            return
        if self._since is not None and (source_ns - self._since >= self._window_ns or source_ns < self._since):
            self.flush()
        if self._since is None:
            self._since = source_ns

    def flush(self) -> None:
        """Put what is pending now (end of input, an idle live source)."""
        self._pub.flush()
        self._since = None


class Retimer:
    """Shift every ``send_time_ns`` by one constant, fixed at the first state: that state's wall-clock time."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.shift_ns: int | None = None

    def __call__(self, state: VehicleState) -> VehicleState:
        if not self.enabled:
            return state
        if self.shift_ns is None:
            self.shift_ns = time.time_ns() - state.send_time_ns
        return msgspec.structs.replace(state, send_time_ns=max(state.send_time_ns + self.shift_ns, 0))
