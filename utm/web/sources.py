"""Where a page's stream comes from: the running monitor (live) or a recording (:mod:`utm.web.replay`).

A :class:`Source` yields one :class:`Tick` per call of :meth:`Source.tick`:
the latest traffic picture, the alerts and link reports since the previous
tick.  Both kinds go through the same session loop and protocol
(:mod:`utm.web.session`, :mod:`utm.web.protocol`), so the page cannot tell
them apart except by the ``replay`` flag.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass, field
from typing import Any, Protocol

from utm.monitor.picture import TrackPicture
from utm.monitor.service import Monitor
from utm.wire import Alert, LinkReport

__all__ = ["LiveSource", "Source", "Tick"]

_FEED_CAPACITY = 10_000


@dataclass
class Tick:
    """What a source has for one tick; ``ended`` when a replay reached its end."""

    picture: TrackPicture | None
    alerts: list[Alert] = field(default_factory=list)
    links: list[LinkReport] = field(default_factory=list)
    dropped: int = 0
    ended: bool = False


class Source(Protocol):
    """A stream of ticks at a pace the session asks for."""

    replay: bool

    def describe(self) -> dict[str, Any]:
        """What the ``hello`` message says about the source."""
        ...

    async def tick(self, period_s: float) -> Tick:
        """Wait until the next tick (``period_s`` after the previous one) and return it."""
        ...

    def control(self, message: dict[str, Any]) -> None:
        """Apply a client message meant for the source (e.g. replay speed); ignore others."""
        ...

    def close(self) -> None: ...


class LiveSource:
    """The running monitor: its :class:`~utm.monitor.picture.PictureTap` and its alert and link feeds.

    Attaching counts one viewer on the tap (so the monitor builds pictures)
    and one bounded feed per output; a slow page fills its own feed and the
    drops are counted there (``utm_monitor_feed_dropped_total``), never in the monitor.
    """

    replay = False

    def __init__(self, monitor: Monitor, name: str) -> None:
        self.monitor = monitor
        self._stack = contextlib.ExitStack()
        self._stack.enter_context(monitor.picture.watching())
        self._alerts = monitor.alerts.attach(f"web:{name}", capacity=_FEED_CAPACITY)
        self._stack.callback(monitor.alerts.detach, self._alerts)
        self._links = monitor.link_reports.attach(f"web:{name}", capacity=_FEED_CAPACITY)
        self._stack.callback(monitor.link_reports.detach, self._links)
        self._next = 0.0
        self._dropped_seen = 0

    def describe(self) -> dict[str, Any]:
        cfg = self.monitor.config
        f = cfg.frame
        return {
            "kind": "live",
            "airspace": cfg.airspace,
            "origin": {"lat0": f.lat0, "lon0": f.lon0, "alt0": f.alt0},
            "period_s": cfg.period_s,
        }

    async def tick(self, period_s: float) -> Tick:
        loop = asyncio.get_running_loop()
        now = loop.time()
        self._next = max(self._next + period_s, now) if self._next else now
        await asyncio.sleep(max(0.0, self._next - now))
        dropped = self._alerts.dropped - self._dropped_seen
        self._dropped_seen = self._alerts.dropped
        return Tick(
            picture=self.monitor.picture.latest,
            alerts=self._alerts.drain(),
            links=self._links.drain(),
            dropped=dropped,
        )

    def control(self, message: dict[str, Any]) -> None:
        return None

    def close(self) -> None:
        self._stack.close()
