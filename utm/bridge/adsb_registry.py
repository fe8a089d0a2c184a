"""Provisional registration of the crewed aircraft an ADS-B bridge sees (``utm bridge adsb --registry URL``).

A crewed aircraft is a non-cooperative obstacle of the paper; nobody declares it, so the bridge
registers it itself with :func:`utm.registry.provisional.register_crewed` (engineer D's: ``r_o`` and
``v_o`` from the emitter category and the observed ground speed, idempotent, bounds only grow once
the category is known,
``docs/uncertainty.md``).  The bridge calls it for an aircraft's first published state, and again
only when what it knows grows: its emitter category arrives (identification message, OpenSky
``category``), or it is seen more than 5 % faster than at its last registration.  A refusal (a line
obstacle, an id an operator registered) is counted, never fatal: the states are still published
(the monitor flags an unregistered vehicle ``uncertified``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from utm.bridge.publish import StatePublisher
from utm.wire import VehicleState

__all__ = ["CrewedRegistrar"]

logger = logging.getLogger(__name__)

SPEED_STEP = 1.05
"""Re-register when the observed speed exceeds the last registered one by this factor."""


@dataclass
class _Seen:
    category: str | int | None
    speed: float


class CrewedRegistrar:
    """Feeds :func:`register_crewed` from published states; one short transaction per call."""

    def __init__(self, database_url: str, *, operator_id: str, publisher: StatePublisher | None = None) -> None:
        from utm.registry.db import create_engine_for, session_factory

        self.operator_id = operator_id
        self.publisher = publisher
        self._engine = create_engine_for(database_url)
        self._sessions = session_factory(self._engine)
        self._seen: dict[str, _Seen] = {}
        self.actions: dict[str, str] = {}
        """The last action per vehicle id (``created``, ``raised``, ``unchanged``, ...)."""

    def __call__(self, state: VehicleState, category: str | int | None) -> None:
        speed = math.hypot(state.v_east, state.v_north)
        seen = self._seen.get(state.vehicle_id)
        if seen is not None and category == seen.category and speed <= seen.speed * SPEED_STEP:
            return
        self._seen[state.vehicle_id] = _Seen(category, max(speed, seen.speed if seen else 0.0))
        self.register(state.vehicle_id, category, self._seen[state.vehicle_id].speed)

    def register(self, vehicle_id: str, category: str | int | None, speed: float | None) -> str | None:
        """One :func:`register_crewed` call; returns its action, or ``None`` if refused (counted)."""
        from sqlalchemy.exc import SQLAlchemyError

        from utm.errors import DomainError, NotFoundError
        from utm.registry.db import unit_of_work
        from utm.registry.provisional import register_crewed

        try:
            with unit_of_work(self._sessions) as session:
                reg = register_crewed(
                    session,
                    vehicle_id=vehicle_id,
                    operator_id=self.operator_id,
                    emitter_category=category,
                    observed_speed_mps=speed,
                )
        except (DomainError, NotFoundError) as exc:
            logger.warning("provisional registration of %s refused: %s", vehicle_id, exc)
            self._count("registration_refused")
            return None
        except SQLAlchemyError as exc:  # the registry is down: the bridge goes on, the monitor flags uncertified
            logger.warning("provisional registration of %s failed: %s", vehicle_id, exc)
            self._count("registration_failed")
            return None
        self.actions[vehicle_id] = reg.action
        self._count(f"registration_{reg.action}")
        return str(reg.action)

    def _count(self, name: str) -> None:
        if self.publisher is not None:
            self.publisher.count(name)

    def close(self) -> None:
        self._engine.dispose()
