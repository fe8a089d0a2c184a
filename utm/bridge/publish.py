"""The shared publisher of every bridge: ``VehicleState``s of one operator in, ``utm/v2`` or tiled ``utm/v3`` keys out.

A bridge (``utm bridge adsb``, ``utm bridge mavlink``, ...) decodes its
source into :class:`~utm.wire.VehicleState` and hands each one to a
:class:`StatePublisher`; the publisher owns the key space, the per-vehicle
sequence numbers, batching, and the counters of what was published and
what was dropped, by reason.  Usage (the ``mavlink`` bridge calls exactly
this)::

    from utm.bridge.publish import StatePublisher
    from utm.transport.bus import ZenohBus          # or InMemoryBus() in unit tests

    with open_session(conf) as session:
        with StatePublisher(ZenohBus(session), airspace="zurich", operator_id="op-1") as pub:
            for msg in source:
                state = decode_somehow(msg)          # the bridge's own decoder
                if state is None:
                    pub.drop("crc")                  # count every refusal, by reason
                    continue
                pub.publish(state, assign_seq=True)  # or set seq yourself
        print(pub.summary().text())

Interface (stable; reconcile changes with the other bridges):

- ``StatePublisher(bus, *, airspace, operator_id, fleet=None, max_batch=256, validate=True, tiled=False,
  wait_subscribers_s=0.0)``:
  ``bus`` is any :class:`utm.transport.bus.Bus` (``ZenohBus`` or
  ``InMemoryBus``).  With ``fleet=None`` each state goes on
  ``utm/v2/<airspace>/state/<operator>/<vehicle_id>``; with a ``fleet`` the
  states are collected and put as one :class:`~utm.wire.StateBatch` on
  ``utm/v2/<airspace>/batch/<operator>/<fleet>`` every ``max_batch`` states
  or at :meth:`StatePublisher.flush` (call it once per source tick) and at
  :meth:`StatePublisher.close`.  With ``tiled`` the same go on key space v3,
  which monitor workers (``utm monitor --worker``) read: each state on
  ``utm/v3/<airspace>/state/<operator>/<region>/<tile>/<vehicle_id>``, the
  tile from the state's own position (:func:`utm.wire.tiles.tile_of`), and a
  flush puts one batch per tile on ``utm/v3/<airspace>/batch/<operator>/<region>/<tile>/<fleet>``.
  ``wait_subscribers_s`` holds the first put until a subscriber matches its
  key, up to that many s (a recording replayed at once is otherwise lost to
  subscribers that are not there yet; with tiles, the key is known only then).
- :meth:`StatePublisher.next_seq` -> the next ``seq`` of a vehicle (0, 1, 2 ...),
  so a receiver measures loss only where the *source* lost messages.
- :meth:`StatePublisher.publish` ``(state, *, assign_seq=False)`` -> the state
  put (or queued in a batch; with ``assign_seq`` its ``seq`` is the publisher's
  :meth:`~StatePublisher.next_seq`, taken only once the state is valid), or
  ``None`` if dropped; it never raises on a bad state.  Its own drop
  reasons: ``invalid_id`` (vehicle id is not a key chunk) and ``invalid_state``
  (the state fails the wire schema, e.g. altitude out of range, NaN).
- :meth:`StatePublisher.drop` counts a drop the *bridge* decided
  (``crc``, ``cpr_unmatched``, ``no_position``, ``implausible_jump``,
  ``time_backwards``, ``altitude_datum``...): reasons are lower-case
  identifiers, so they can be Prometheus label values.
- :meth:`StatePublisher.count` counts something that is neither published
  nor dropped (``messages`` read, ``ignored_tc`` ...), for the summary.
- :meth:`StatePublisher.summary` -> :class:`BridgeSummary` (published,
  dropped by reason, other counters, vehicles seen, wall time, rate).
- ``link_meter=`` a :class:`~utm.bridge.linkstats.LinkMeter`: every state
  published is fed to it; ``publish(state, received_ns=T)`` says that
  ``state.send_time_ns`` is the *source's* time stamp and ``T`` the bridge's
  receive time (of the same clock domain: a recording's receive stamp, or
  ``time.time_ns()`` live), so the meter measures the source's delay;
  without ``received_ns`` the send time is taken as the bridge's own receive
  time and no delay is measured (marked ``receive_time``).

Delivery is :attr:`~utm.transport.bus.Delivery.MONITORED` (blocking,
reliable): states feed the monitor, and a sample dropped by our own
transport would be charged to the source's measured loss.  Declared
publishers are kept per key, the least recently used closed beyond
``max_publishers`` (a tiled vehicle's key changes with every tile it
crosses; an ADS-B receiver sees thousands of aircraft a day).
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from types import TracebackType
from typing import Final, Self

import msgspec

from utm.bridge.linkstats import LinkMeter
from utm.transport.bus import Bus, Delivery, PayloadPublisher, wait_for_subscribers
from utm.wire import StateBatch, VehicleState, WireDecodeError, encode, keys
from utm.wire.keys import InvalidKeyError
from utm.wire.tiles import tile_of

__all__ = [
    "INVALID_ID",
    "INVALID_STATE",
    "BridgeSummary",
    "StatePublisher",
]

logger = logging.getLogger(__name__)

INVALID_ID: Final = "invalid_id"
"""Drop reason: the vehicle id is not a safe key chunk."""
INVALID_STATE: Final = "invalid_state"
"""Drop reason: the state does not satisfy the wire schema (bounds, NaN, ...)."""

_REASON = re.compile(r"^[a-z][a-z0-9_]{0,63}$")


@dataclass(frozen=True)
class BridgeSummary:
    """What a bridge did: published states, drops by reason, other counters."""

    published: int
    dropped: dict[str, int]
    counters: dict[str, int]
    vehicles: int
    puts: int
    elapsed_s: float

    @property
    def dropped_total(self) -> int:
        """All drops, every reason."""
        return sum(self.dropped.values())

    def text(self) -> str:
        """A few human-readable lines for the end of a run."""
        rate = self.published / self.elapsed_s if self.elapsed_s > 0 else 0.0
        lines = [
            f"published {self.published} states of {self.vehicles} vehicles in {self.puts} puts "
            f"({self.elapsed_s:.2f} s, {rate:.0f} states/s)",
            f"dropped {self.dropped_total}"
            + (": " + ", ".join(f"{k}={v}" for k, v in sorted(self.dropped.items())) if self.dropped else ""),
        ]
        if self.counters:
            lines.append("counted: " + ", ".join(f"{k}={v}" for k, v in sorted(self.counters.items())))
        if self.counters.get("messages") and self.elapsed_s > 0:
            lines.append(f"read {self.counters['messages'] / self.elapsed_s:.0f} messages/s")
        return "\n".join(lines)


@dataclass
class _Counts:
    published: int = 0
    puts: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    counters: Counter[str] = field(default_factory=Counter)


class StatePublisher:
    """Put ``VehicleState``s of one operator on the ``utm/v2`` (or tiled ``utm/v3``) key space, counting every drop.

    See the module docstring for the interface.  Not thread-safe: one
    bridge loop calls it; only :meth:`summary` may be called from any thread
    (the Prometheus exporter, :mod:`utm.bridge.metrics`, does at each scrape).
    """

    def __init__(
        self,
        bus: Bus,
        *,
        airspace: str,
        operator_id: str,
        fleet: str | None = None,
        max_batch: int = 256,
        validate: bool = True,
        link_meter: LinkMeter | None = None,
        tiled: bool = False,
        wait_subscribers_s: float = 0.0,
        max_publishers: int = 1024,
    ) -> None:
        keys.check_chunk("airspace", airspace)
        keys.check_chunk("operator_id", operator_id)
        if fleet is not None:
            keys.check_chunk("fleet", fleet)
        if max_batch < 1:
            raise ValueError("max_batch must be >= 1")
        if max_publishers < 1:
            raise ValueError("max_publishers must be >= 1")
        if not wait_subscribers_s >= 0:
            raise ValueError("wait_subscribers_s must be >= 0")
        self.bus = bus
        self.airspace = airspace
        self.operator_id = operator_id
        self.fleet = fleet
        self.max_batch = max_batch
        self.validate = validate
        self.link_meter = link_meter
        self.tiled = tiled
        self.max_publishers = max_publishers
        self._wait_s = wait_subscribers_s
        """Seconds the first put may still wait for a subscriber (then 0)."""
        self._publishers: OrderedDict[str, PayloadPublisher] = OrderedDict()
        self._seq: dict[str, int] = {}
        self._pending: list[tuple[str, VehicleState]] = []
        """States of the next batch, with their tiles ("" without ``tiled``)."""
        self._vehicles: set[str] = set()
        self._counts = _Counts()
        self._counts_lock = threading.Lock()  # a new reason key must not land while summary() copies
        self._t0 = time.monotonic()
        self._closed = False

    # -- sequence numbers ---------------------------------------------------------------
    def next_seq(self, vehicle_id: str) -> int:
        """The next ``seq`` of ``vehicle_id``: 0 for the first state, then +1 per call."""
        seq = self._seq.get(vehicle_id, 0)
        self._seq[vehicle_id] = seq + 1
        return seq

    # -- counters -----------------------------------------------------------------------
    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` inputs the bridge refused for ``reason`` (a lower-case identifier)."""
        if _REASON.fullmatch(reason) is None:
            raise ValueError(f"drop reason {reason!r} must match {_REASON.pattern}")
        with self._counts_lock:
            self._counts.dropped[reason] += n

    def count(self, name: str, n: int = 1) -> None:
        """Count ``n`` of something neither published nor dropped (messages read, ignored types...)."""
        if _REASON.fullmatch(name) is None:
            raise ValueError(f"counter name {name!r} must match {_REASON.pattern}")
        with self._counts_lock:
            self._counts.counters[name] += n

    @property
    def published(self) -> int:
        """States put (or queued in a batch) so far."""
        return self._counts.published

    @property
    def dropped(self) -> dict[str, int]:
        """Drops so far, by reason."""
        with self._counts_lock:
            return dict(self._counts.dropped)

    # -- publishing ---------------------------------------------------------------------
    def _put(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.bus.publisher(key, Delivery.MONITORED)
            if len(self._publishers) > self.max_publishers:
                self._publishers.popitem(last=False)[1].close()
        else:
            self._publishers.move_to_end(key)
        if self._wait_s > 0:
            wait_for_subscribers(pub, self._wait_s)
            self._wait_s = 0.0
        pub.put(payload)
        self._counts.puts += 1

    def publish(
        self, state: VehicleState, *, assign_seq: bool = False, received_ns: int | None = None
    ) -> VehicleState | None:
        """Put ``state`` (or queue it in the batch); return what was put, or ``None`` after a counted drop.

        With ``assign_seq`` the state's ``seq`` is replaced by :meth:`next_seq`
        *after* validation, so a refused state leaves no gap in the sequence.
        ``received_ns`` (only where ``send_time_ns`` is a source time stamp)
        feeds the link meter's delay (module docstring).
        """
        if self._closed:
            raise RuntimeError("publisher is closed")
        try:
            keys.check_chunk("vehicle_id", state.vehicle_id)
        except InvalidKeyError:
            self.drop(INVALID_ID)
            return None
        if assign_seq:  # the next seq, taken (below) only once the state is valid
            state = msgspec.structs.replace(state, seq=self._seq.get(state.vehicle_id, 0))
        try:
            payload = encode(state, validate=self.validate)
            tile = tile_of(state.lat, state.lon) if self.tiled else ""
        except (WireDecodeError, msgspec.EncodeError, ValueError) as exc:  # ValueError: h3, a position off the globe
            logger.debug("state of %s refused: %s", state.vehicle_id, exc)
            self.drop(INVALID_STATE)
            return None
        if assign_seq:
            self._seq[state.vehicle_id] = state.seq + 1
        self._vehicles.add(state.vehicle_id)
        self._counts.published += 1
        if self.link_meter is not None:
            self.link_meter.observe_state(state.vehicle_id, state.send_time_ns, received_ns=received_ns)
        if self.fleet is None:
            air, op, vid = self.airspace, self.operator_id, state.vehicle_id
            self._put(keys.state_key_v3(air, op, tile, vid) if self.tiled else keys.state_key(air, op, vid), payload)
        else:
            self._pending.append((tile, state))
            if len(self._pending) >= self.max_batch:
                self.flush()
        return state

    def flush(self) -> None:
        """Put the pending batch, if any (no-op without a ``fleet``)."""
        if self.fleet is None or not self._pending:
            return
        by_tile: dict[str, list[VehicleState]] = {}
        for tile, state in self._pending:
            by_tile.setdefault(tile, []).append(state)
        self._pending = []
        air, op, fleet = self.airspace, self.operator_id, self.fleet
        for tile, members in by_tile.items():  # members were validated one by one
            key = keys.batch_key_v3(air, op, tile, fleet) if self.tiled else keys.batch_key(air, op, fleet)
            self._put(key, encode(StateBatch(fleet=fleet, states=members), validate=False))

    def close(self) -> None:
        """Flush and undeclare the publishers; idempotent."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            for pub in self._publishers.values():
                pub.close()
            self._publishers.clear()

    def summary(self) -> BridgeSummary:
        """Counters so far (usable before and after :meth:`close`)."""
        c = self._counts
        with self._counts_lock:
            dropped, counters = dict(c.dropped), dict(c.counters)
        return BridgeSummary(
            published=c.published,
            dropped=dropped,
            counters=counters,
            vehicles=len(self._vehicles),
            puts=c.puts,
            elapsed_s=time.monotonic() - self._t0,
        )

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
