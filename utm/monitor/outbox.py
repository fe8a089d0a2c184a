"""The monitor's Zenoh puts (alerts and link reports): declared publishers per key, in order, off the cycle.

An alert key's publisher is Zenoh's advanced publisher (a cache of the last
``alert_cache`` alerts, a liveliness token and a queryable: ``docs/deployment.md``).
Declaring one costs a declaration of each to the router: 0.5 to 1.4 ms here,
about ten times a plain publisher (``bench/bench_alert_publishers.py``).  When
thousands of pairs open in one cycle (a burst of uncertified proximity, a
takeover's re-announcements) the declarations would hold the evaluation for
seconds, and Zenoh 1.10's declaration cost grows with the number of
entities the session has declared already (eclipse-zenoh/zenoh#2044).  So
with :meth:`Outbox.start` a thread of its own declares the publishers of new
keys and puts their samples; the cycle queues those.  A sample on a key
whose publisher exists (and has nothing queued) is put by the cycle at once:
an escalation of an open pair never waits behind a burst of new pairs.  Per
key the order is the cycle's.  Without the thread (``Monitor.start(thread=False)``,
the in-process tests) every put happens at once, in the caller.

Part of that cost is per session: the outbox can spread its publishers over
several sessions (``extra`` buses, one key always on the same one; ``utm monitor``
opens ``UTM_MONITOR_ALERT_SESSIONS``, 4, as a client of routers), which divides the declarations each
one holds.

The guarantee is unchanged: every key is put through its own (cached)
publisher, and an open pair's publisher is never closed, so the last alert
of every open conflict is in a cache for a subscriber that (re)joins.  What
a burst costs is latency: the last of 10,000 new pairs goes out after the
declarations of the others.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import zlib
from collections import Counter, OrderedDict
from collections.abc import Sequence
from typing import NamedTuple

from utm.transport import Bus, Delivery, PayloadPublisher

__all__ = ["Outbox"]

logger = logging.getLogger(__name__)


class _Put(NamedTuple):
    key: str
    payload: bytes
    cache: int
    opens: bool | None
    """The pair is open after this alert (True), closed (False), or unchanged (None: a link event or report)."""


class Outbox:
    """Declared publishers per key, the least recently used closed beyond ``max_publishers`` (never an open
    alert key's), fed in order; puts on the caller's thread until :meth:`start`, then on the outbox's own.

    ``extra`` buses (other sessions of the same identity) share the publishers with ``bus`` by a hash of
    the key."""

    def __init__(
        self, bus: Bus, *, max_publishers: int, attachment: bytes | None = None, extra: Sequence[Bus] = ()
    ) -> None:
        self.buses = (bus, *extra)
        self.max_publishers = max_publishers
        self.attachment = attachment
        self._publishers: OrderedDict[str, PayloadPublisher] = OrderedDict()
        self._open_keys: set[str] = set()
        """Alert keys whose last alert left the pair open: their publishers (and caches) are never evicted."""
        self._queue: queue.SimpleQueue[_Put | None] = queue.SimpleQueue()
        self._queued: Counter[str] = Counter()
        """Samples queued per key: a key with some queued is put through the queue, to keep its order."""
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.declared = 0
        self.declare_s = 0.0
        """Publishers declared so far and the wall time spent declaring them."""
        self.errors = 0

    # -- the cycle's side -----------------------------------------------------------------------

    def alert(self, key: str, payload: bytes, kind: str, cache: int) -> None:
        """Put an alert on its pair's key (through a publisher with ``cache``)."""
        opens = None if kind == "assumption_violated" else kind != "clear"
        self._offer(_Put(key, payload, cache, opens))

    def report(self, key: str, payload: bytes) -> None:
        """Put a link report (plain publisher)."""
        self._offer(_Put(key, payload, 0, None))

    def pending(self) -> int:
        """Samples queued and not yet put."""
        return self._queue.qsize()

    def _offer(self, item: _Put) -> None:
        if self._thread is None:
            self._put(item, self._publisher(item.key, item.cache))
            return
        with self._lock:
            pub = self._publishers.get(item.key)
            if pub is not None and not self._queued[item.key]:
                self._publishers.move_to_end(item.key)
                self._put(item, pub)
                return
            self._queued[item.key] += 1
        self._queue.put(item)

    # -- lifecycle --------------------------------------------------------------------------------

    def start(self) -> None:
        """Put from a thread of the outbox's own from now on."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="utm-monitor-outbox", daemon=True)
            self._thread.start()

    def close(self, timeout: float = 60.0) -> None:
        """Put what is queued, stop the thread, undeclare every publisher."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=timeout)
            self._thread = None
        for pub in self._publishers.values():
            pub.close()
        self._publishers.clear()

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                with self._lock:
                    pub = self._publishers.get(item.key)
                if pub is None:
                    pub = self._declare(item.key, item.cache)  # the slow part, outside the lock
                with self._lock:
                    self._queued[item.key] -= 1
                    if not self._queued[item.key]:
                        del self._queued[item.key]
                    self._keep(item.key, pub)
                    self._put(item, pub)
            except Exception:  # one failed put must not stop every later alert
                self.errors += 1
                logger.exception("putting on %s failed", item.key)

    # -- puts -----------------------------------------------------------------------------------

    def _put(self, item: _Put, pub: PayloadPublisher) -> None:
        if item.opens is True:
            self._open_keys.add(item.key)
        elif item.opens is False:
            self._open_keys.discard(item.key)
        pub.put(item.payload, self.attachment)

    def _publisher(self, key: str, cache: int) -> PayloadPublisher:
        """The key's publisher, declared (and kept) if it has none."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._declare(key, cache)
        self._keep(key, pub)
        return pub

    def _declare(self, key: str, cache: int) -> PayloadPublisher:
        t = time.perf_counter()
        bus = self.buses[zlib.crc32(key.encode()) % len(self.buses)] if len(self.buses) > 1 else self.buses[0]
        pub = bus.publisher(key, Delivery.MONITORED, cache=cache)
        self.declare_s += time.perf_counter() - t
        self.declared += 1
        return pub

    def _keep(self, key: str, pub: PayloadPublisher) -> None:
        """``pub`` as the most recently used; the least recently used beyond ``max_publishers`` closed,
        never an open pair's nor one with samples queued."""
        if self._publishers.get(key) is pub:
            self._publishers.move_to_end(key)
            return
        self._publishers[key] = pub
        excess = len(self._publishers) - self.max_publishers
        for old_key in list(self._publishers) if excess > 0 else ():
            if excess <= 0:
                break
            if old_key in self._open_keys or old_key == key or self._queued[old_key]:
                continue
            self._publishers.pop(old_key).close()
            excess -= 1
