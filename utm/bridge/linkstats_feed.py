"""The link statistics a bridge measured, written into the registry (``utm bridge ... --registry URL``)::

    meter = LinkMeter()
    with LinkStatsFeed.open(url, source="utm bridge adsb", meter=meter):
        with StatePublisher(bus, airspace=..., operator_id=..., link_meter=meter) as pub:
            ...

A reporter thread writes the meter's reports every ``every_s`` seconds (and
once at :meth:`LinkStatsFeed.close`) with
:func:`utm.bridge.linkstats.record_measured`, for registered vehicles only
(an ADS-B aircraft is registered by :mod:`utm.bridge.adsb_registry`).  A
registry that fails (locked, gone, not migrated) never stops the bridge: the
error is logged and counted in :attr:`LinkStatsFeed.failures`, and the next
write tries again.  The feed does not change the registry's schema.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from types import TracebackType
from typing import Self

from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from utm.bridge.linkstats import LinkMeter, record_measured
from utm.errors import UtmError
from utm.registry.db import create_engine_for, session_factory, unit_of_work

__all__ = ["LinkStatsFeed"]

logger = logging.getLogger(__name__)


class LinkStatsFeed:
    """Measured links into the registry (module docstring).  ``sessions`` is the registry's session factory."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        source: str,
        meter: LinkMeter,
        every_s: float = 10.0,
    ) -> None:
        if not every_s > 0:
            raise ValueError("every_s must be > 0")
        self.sessions = sessions
        self.source = source
        self.meter = meter
        self.every_s = every_s
        self.failures = 0
        self.links_written = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()  # one writer at a time: the reporter or close()
        self._thread: threading.Thread | None = None
        self._dispose: Callable[[], None] | None = None
        self._closed = False

    @classmethod
    def open(cls, url: str, *, source: str, meter: LinkMeter, every_s: float = 10.0) -> LinkStatsFeed:
        """A feed on the registry at ``url`` (SQLite file or PostgreSQL), its reporter thread started."""
        engine = create_engine_for(url)
        feed = cls(session_factory(engine), source=source, meter=meter, every_s=every_s)
        feed._dispose = engine.dispose
        feed.start()
        return feed

    def start(self) -> None:
        """Start the reporter thread; idempotent."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="utm-bridge-registry", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.flush_links()

    def flush_links(self, now_ns: int | None = None) -> int:
        """Write the meter's reports now (registered vehicles only); returns the rows written (0 on failure)."""
        reports = self.meter.reports(now_ns)
        if not reports:
            return 0
        try:
            with self._lock, unit_of_work(self.sessions) as s:
                n = record_measured(s, reports, source=self.source)
        except (UtmError, SQLAlchemyError) as exc:
            logger.warning("measured links not recorded: %s", exc)
            self.failures += 1
            return 0
        self.links_written += n
        return n

    def close(self) -> None:
        """Stop the reporter, write the last reports, release the engine; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.flush_links()
        if self._dispose is not None:
            self._dispose()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
