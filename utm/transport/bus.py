"""Publish and subscribe wire payloads: a small interface, a Zenoh implementation and an in-memory twin.

Delivery policy (congestion control) is chosen by what a key feeds:

- :attr:`Delivery.MONITORED` -> ``CongestionControl.BLOCK``, reliable.  State,
  batch, alert and link keys feed the monitor and the audit recorder.  A
  sample dropped by our own transport would be indistinguishable from link
  loss: it would be charged to the broadcaster's measured ``theta`` and
  missing from the flight record.  Blocking the publisher instead keeps the
  loss the monitor measures equal to the loss of the real link.
- :attr:`Delivery.DISPLAY` -> ``CongestionControl.DROP``.  Acceptable only
  where a late sample is worthless and no decision depends on it: live
  display fan-out and the simulation's truth keys when published for
  visualisation.  Blocking a simulator for a slow viewer would distort the
  very timing (``T_s``, ``tau_d``) being tested.  A run whose truth must be
  audited (minimum true distance) publishes truth as MONITORED instead.

Open conflicts survive a reconnect (issue 15): alert keys are published with
an **advanced publisher** (``zenoh.ext``) that keeps its last ``cache``
samples and announces itself with a liveliness token; a subscriber declared
with ``history=True`` is an advanced subscriber that queries every publisher
it discovers, again each time a publisher's token reappears after a router
restart or a failover (sequence numbers drop what it already has).
So an alert put while the subscriber's router was away still reaches it once
both are connected again (``docs/deployment.md``).  Plain subscribers receive
the same samples as before.

Receiving never blocks Zenoh: the subscriber callback only stamps the
receive time, copies the payload and offers it to a bounded queue
(:class:`SampleQueue`).  When the consumer falls behind, the newest samples
are refused and *counted* (``dropped``), so overload is visible rather than
silently stalling every subscriber of the session (which is what a full
``zenoh.handlers.FifoChannel`` would do to Zenoh's thread).
"""

from __future__ import annotations

import enum
import logging
import queue
import time
from collections.abc import Callable
from types import TracebackType
from typing import Final, NamedTuple, Protocol, Self

import zenoh
import zenoh.ext

__all__ = [
    "DEFAULT_CAPACITY",
    "Bus",
    "Delivery",
    "InMemoryBus",
    "PayloadPublisher",
    "Received",
    "SampleQueue",
    "Subscription",
    "ZenohBus",
    "ZenohPublisher",
    "delivery_for_kind",
    "wait_for_subscribers",
]

logger = logging.getLogger(__name__)

DEFAULT_CAPACITY: Final = 65_536
"""Samples a subscription buffers before it refuses (and counts) new ones."""


class Delivery(enum.Enum):
    """What a publisher's samples feed; decides congestion control (see module docstring)."""

    MONITORED = "monitored"
    DISPLAY = "display"


def delivery_for_kind(kind: str) -> Delivery:
    """Default delivery per key kind of :mod:`utm.wire.keys`: everything MONITORED except ``truth``."""
    return Delivery.DISPLAY if kind == "truth" else Delivery.MONITORED


class Received(NamedTuple):
    """One received sample: its key, its payload bytes, and the receive time (ns since the Unix epoch, UTC).

    ``attachment``: the publisher's Zenoh attachment, if any (a monitor worker puts its id on its alerts).
    """

    key: str
    payload: bytes
    received_at_ns: int
    attachment: bytes | None = None


class SampleQueue:
    """A bounded hand-off from a transport thread to one consumer; never blocks the producer."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self._queue: queue.Queue[Received] = queue.Queue(maxsize=capacity)
        self.capacity = capacity
        self.dropped = 0
        """Samples refused because the queue was full (read by the consumer's metrics)."""

    def offer(self, item: Received) -> bool:
        """Enqueue ``item`` or count it as dropped; returns whether it was taken."""
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1
            if self.dropped in (1, 10, 100) or self.dropped % 1000 == 0:
                logger.warning("subscriber queue full (capacity %d): %d samples dropped", self.capacity, self.dropped)
            return False
        return True

    def get(self, timeout: float | None = None) -> Received | None:
        """The next sample, waiting up to ``timeout`` s (``None``: forever); ``None`` on timeout."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain(self, max_items: int | None = None) -> list[Received]:
        """Every sample waiting now (at most ``max_items``), without waiting."""
        out: list[Received] = []
        while max_items is None or len(out) < max_items:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                break
        return out

    def __len__(self) -> int:
        return self._queue.qsize()


class PayloadPublisher(Protocol):
    """Puts encoded payloads on one key."""

    key: str

    def put(self, payload: bytes, attachment: bytes | None = None) -> None: ...

    def has_subscribers(self) -> bool: ...

    def close(self) -> None: ...


def wait_for_subscribers(publisher: PayloadPublisher, timeout: float) -> bool:
    """Wait up to ``timeout`` s until some subscriber matches ``publisher``; returns whether one did.

    Samples put before a subscriber is known are not delivered to it, so a
    run that must be seen from its first sample (tests, recorded scenarios)
    waits here first.
    """
    deadline = time.monotonic() + timeout
    while not publisher.has_subscribers():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


class Subscription:
    """A live subscription: read it like a :class:`SampleQueue`; close it (or use ``with``) to undeclare."""

    def __init__(self, key_expr: str, samples: SampleQueue, undeclare: Callable[[], None]) -> None:
        self.key_expr = key_expr
        self.samples = samples
        self._undeclare: Callable[[], None] | None = undeclare

    @property
    def dropped(self) -> int:
        return self.samples.dropped

    def get(self, timeout: float | None = None) -> Received | None:
        return self.samples.get(timeout)

    def drain(self, max_items: int | None = None) -> list[Received]:
        return self.samples.drain(max_items)

    def close(self) -> None:
        if self._undeclare is not None:
            undeclare, self._undeclare = self._undeclare, None
            undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class Bus(Protocol):
    """The transport interface the simulator, monitor and recorder use."""

    def publisher(self, key: str, delivery: Delivery = Delivery.MONITORED, *, cache: int = 0) -> PayloadPublisher:
        """A publisher on ``key``; with ``cache`` > 0 it keeps its last ``cache`` samples for late joiners."""
        ...

    def subscribe(
        self,
        key_expr: str,
        *,
        capacity: int = DEFAULT_CAPACITY,
        history: bool = False,
        samples: SampleQueue | None = None,
    ) -> Subscription:
        """Subscribe to ``key_expr``; with ``history`` also get the cached samples of every publisher found.

        ``samples`` shares one hand-off between many subscriptions (``capacity`` is then unused).
        """
        ...


_CONGESTION: Final = {Delivery.MONITORED: zenoh.CongestionControl.BLOCK, Delivery.DISPLAY: zenoh.CongestionControl.DROP}


class ZenohPublisher:
    """:class:`PayloadPublisher` on a declared Zenoh publisher (JSON encoding, congestion control per delivery)."""

    def __init__(self, session: zenoh.Session, key: str, delivery: Delivery, cache: int = 0) -> None:
        if cache < 0:
            raise ValueError("cache must be >= 0")
        self.key = key
        self.delivery = delivery
        self.cache = cache
        self._pub: zenoh.Publisher | zenoh.ext.AdvancedPublisher
        if cache:
            # Zenoh's own publication cache: a queryable and a liveliness token under <key>/@adv/pub/...;
            # sequence numbers let advanced subscribers detect and recover a gap.
            self._pub = zenoh.ext.declare_advanced_publisher(
                session,
                key,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=_CONGESTION[delivery],
                reliability=zenoh.Reliability.RELIABLE,
                cache=zenoh.ext.CacheConfig(cache),
                sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=None),
                publisher_detection=True,
            )
        else:
            self._pub = session.declare_publisher(
                key,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=_CONGESTION[delivery],
                reliability=zenoh.Reliability.RELIABLE,
            )

    @property
    def congestion_control(self) -> zenoh.CongestionControl:
        return self._pub.congestion_control

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self._pub.put(payload, attachment=attachment)

    def has_subscribers(self) -> bool:
        if isinstance(self._pub, zenoh.ext.AdvancedPublisher):
            # No matching status in zenoh.ext 1.10's Python API; nor is one needed: a subscriber that joins
            # later gets what was put from the cache.
            return True
        # The 1.x stubs say ``bool``; at run time it is a MatchingStatus whose ``.matching`` is the bool.
        status: object = self._pub.matching_status
        return bool(getattr(status, "matching", status))

    def close(self) -> None:
        self._pub.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh stubs


class ZenohBus:
    """:class:`Bus` over an open Zenoh session (which the caller owns and closes)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session

    def publisher(self, key: str, delivery: Delivery = Delivery.MONITORED, *, cache: int = 0) -> PayloadPublisher:
        return ZenohPublisher(self.session, key, delivery, cache)

    def subscribe(
        self,
        key_expr: str,
        *,
        capacity: int = DEFAULT_CAPACITY,
        history: bool = False,
        samples: SampleQueue | None = None,
    ) -> Subscription:
        hand_off = samples if samples is not None else SampleQueue(capacity)
        put = zenoh.SampleKind.PUT

        def on_sample(sample: zenoh.Sample) -> None:
            # Runs on a Zenoh-owned thread: stamp, copy, hand over; nothing that can block.
            if sample.kind == put:
                att = sample.attachment
                hand_off.offer(
                    Received(
                        str(sample.key_expr),
                        sample.payload.to_bytes(),
                        time.time_ns(),
                        None if att is None else att.to_bytes(),
                    )
                )

        if not history:
            subscriber = self.session.declare_subscriber(key_expr, on_sample)
            return Subscription(key_expr, hand_off, subscriber.undeclare)
        # Zenoh's advanced subscriber: the cached samples of every publisher it discovers (at declaration and
        # whenever a publisher's liveliness token appears again: after a router restart, a failover, a mesh
        # link's return).  The publishers' sequence numbers let Zenoh drop samples it already delivered.  No
        # periodic recovery (heartbeats or polling per publisher): on reliable links a sample is lost only with
        # the link, and the link's return brings the token back.
        advanced = zenoh.ext.declare_advanced_subscriber(
            self.session,
            key_expr,
            on_sample,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
        )
        return Subscription(key_expr, hand_off, advanced.undeclare)


class _MemoryPublisher:
    def __init__(self, bus: InMemoryBus, key: str) -> None:
        self.key = key
        self._bus = bus
        self._key_expr = zenoh.KeyExpr(key)

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self._bus._deliver(self._key_expr, self.key, bytes(payload), attachment)

    def has_subscribers(self) -> bool:
        return self._bus._matches(self._key_expr)

    def close(self) -> None:
        pass


class InMemoryBus:
    """In-process :class:`Bus` for unit tests: synchronous delivery, Zenoh's own key-expression matching."""

    def __init__(self, clock_ns: Callable[[], int] = time.time_ns) -> None:
        self._subs: list[tuple[zenoh.KeyExpr, SampleQueue]] = []
        self._clock_ns = clock_ns
        self._routes: dict[str, list[SampleQueue]] = {}  # key -> matching queues, until the subscriptions change

    def publisher(self, key: str, delivery: Delivery = Delivery.MONITORED, *, cache: int = 0) -> PayloadPublisher:
        return _MemoryPublisher(self, key)  # in-process delivery is never interrupted: nothing to cache

    def subscribe(
        self,
        key_expr: str,
        *,
        capacity: int = DEFAULT_CAPACITY,
        history: bool = False,
        samples: SampleQueue | None = None,
    ) -> Subscription:
        entry = (zenoh.KeyExpr(key_expr), samples if samples is not None else SampleQueue(capacity))
        self._subs.append(entry)
        self._routes.clear()

        def undeclare() -> None:
            self._subs.remove(entry)
            self._routes.clear()

        return Subscription(key_expr, entry[1], undeclare)

    def _matches(self, key_expr: zenoh.KeyExpr) -> bool:
        return any(pattern.intersects(key_expr) for pattern, _ in self._subs)

    def _deliver(self, key_expr: zenoh.KeyExpr, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        now = self._clock_ns()
        route = self._routes.get(key)
        if route is None:
            route = self._routes[key] = [q for pattern, q in self._subs if pattern.intersects(key_expr)]
        for samples in route:
            samples.offer(Received(key, payload, now, attachment))
