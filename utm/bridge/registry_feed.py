"""What a bridge writes into the registry: provisional crewed aircraft and the link statistics it measured.

One small object for every ``utm bridge ... --registry URL``::

    meter = LinkMeter()
    with RegistryFeed.open(url, operator_id="adsb", source="utm bridge adsb", meter=meter) as feed:
        with StatePublisher(bus, airspace=..., operator_id="adsb", link_meter=meter) as pub:
            ...
            feed.crewed("icao-4b1a2c", emitter_category="A7", observed_speed_mps=41.0)   # ADS-B only

- :meth:`RegistryFeed.crewed` calls :func:`utm.registry.provisional.register_crewed`
  only when an aircraft is new or its bounds would grow (a cache of what it
  wrote), so a busy feed does not write once per message.
- A reporter thread writes the meter's reports every ``every_s`` seconds
  (and once at :meth:`RegistryFeed.close`) with
  :func:`utm.bridge.linkstats.record_measured`, for registered vehicles only.
- A registry that fails (locked, gone, refusing) never stops the bridge: the
  error is logged and counted in :attr:`RegistryFeed.failures`, and the
  next write tries again.

The registry must already be migrated (``utm db upgrade``); the feed does
not change its schema.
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
from utm.registry.provisional import CrewedRegistration, crewed_obstacle_params, register_crewed

__all__ = ["RegistryFeed"]

logger = logging.getLogger(__name__)


class RegistryFeed:
    """A bridge's registry writes (module docstring).  ``sessions`` is the registry's session factory."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        operator_id: str,
        source: str,
        meter: LinkMeter | None = None,
        every_s: float = 10.0,
    ) -> None:
        if not every_s > 0:
            raise ValueError("every_s must be > 0")
        self.sessions = sessions
        self.operator_id = operator_id
        self.source = source
        self.meter = meter
        self.every_s = every_s
        self.failures = 0
        self.links_written = 0
        self.registered: dict[str, tuple[float, float]] = {}
        """Vehicle id -> the (r_o, v_o) the registry holds for it, as far as this feed knows."""
        self._stop = threading.Event()
        self._lock = threading.Lock()  # one registry writer at a time: the bridge loop or the reporter
        self._thread: threading.Thread | None = None
        self._dispose: Callable[[], None] | None = None
        self._closed = False

    @classmethod
    def open(
        cls, url: str, *, operator_id: str, source: str, meter: LinkMeter | None = None, every_s: float = 10.0
    ) -> RegistryFeed:
        """A feed on the registry at ``url`` (SQLite file or PostgreSQL), its reporter thread started."""
        engine = create_engine_for(url)
        feed = cls(session_factory(engine), operator_id=operator_id, source=source, meter=meter, every_s=every_s)
        feed._dispose = engine.dispose
        feed.start()
        return feed

    def start(self) -> None:
        """Start the reporter thread (only with a meter); idempotent."""
        if self.meter is None or self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="utm-bridge-registry", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.flush_links()

    def crewed(
        self, vehicle_id: str, *, emitter_category: str | int | None, observed_speed_mps: float | None
    ) -> CrewedRegistration | None:
        """Register ``vehicle_id`` provisionally if new, or raise its bounds; ``None`` when nothing was written.

        Bad input (a malformed category, a bad speed) is logged and counted,
        not raised: one aircraft's odd data must not stop the bridge.
        """
        try:
            params = crewed_obstacle_params(emitter_category, observed_speed_mps)
        except UtmError as exc:
            logger.warning("crewed aircraft %s not registered: %s", vehicle_id, exc)
            self.failures += 1
            return None
        known = self.registered.get(vehicle_id)
        if known is not None and params.r_o <= known[0] and params.v_o <= known[1]:
            return None  # the registry already holds bounds at least this large
        try:
            with self._lock, unit_of_work(self.sessions) as s:
                reg = register_crewed(
                    s,
                    vehicle_id=vehicle_id,
                    operator_id=self.operator_id,
                    emitter_category=emitter_category,
                    observed_speed_mps=observed_speed_mps,
                )
        except (UtmError, SQLAlchemyError) as exc:
            logger.warning("crewed aircraft %s not registered: %s", vehicle_id, exc)
            self.failures += 1
            return None
        if reg.action in ("operator_registered", "deleted"):
            self.registered[vehicle_id] = (float("inf"), float("inf"))  # not ours: never write again
        else:
            self.registered[vehicle_id] = (reg.r_o or 0.0, reg.v_o or 0.0)
        return reg

    def flush_links(self, now_ns: int | None = None) -> int:
        """Write the meter's reports now (registered vehicles only); returns the rows written (0 on failure)."""
        if self.meter is None:
            return 0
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
