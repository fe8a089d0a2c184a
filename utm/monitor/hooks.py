"""Fan-out of the monitor's outputs to other components without ever slowing the monitor.

Each consumer (REST/WebSocket stream, MCAP recorder) gets its own bounded
:class:`Feed`.  The monitor offers every item to every feed without
blocking; a full feed refuses the item and counts it in ``dropped``, which
the metrics endpoint exposes, so a slow consumer is visible instead of
stalling the evaluation cycle.
"""

from __future__ import annotations

import collections
import threading
from typing import Generic, TypeVar

__all__ = ["FanOut", "Feed"]

T = TypeVar("T")


class Feed(Generic[T]):
    """A bounded, thread-safe queue with a drop counter."""

    def __init__(self, name: str, capacity: int = 10_000) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.name = name
        self.capacity = capacity
        self.dropped = 0
        self._items: collections.deque[T] = collections.deque()
        self._cond = threading.Condition()

    def offer(self, item: T) -> bool:
        with self._cond:
            if len(self._items) >= self.capacity:
                self.dropped += 1
                return False
            self._items.append(item)
            self._cond.notify()
            return True

    def offer_many(self, items: list[T]) -> int:
        """Append as many of ``items`` as fit, in order, under one lock; the rest count as dropped.  How many fit."""
        with self._cond:
            room = max(0, self.capacity - len(self._items))
            taken = items if len(items) <= room else items[:room]
            self._items.extend(taken)
            self.dropped += len(items) - len(taken)
            if taken:
                self._cond.notify()
            return len(taken)

    def drain(self, max_items: int | None = None, timeout: float | None = None) -> list[T]:
        """Items waiting now (waiting up to ``timeout`` s for the first one)."""
        with self._cond:
            if not self._items and timeout:
                self._cond.wait(timeout)
            if max_items is None or max_items >= len(self._items):
                items, self._items = self._items, collections.deque()
                return list(items)
            return [self._items.popleft() for _ in range(max_items)]

    def __len__(self) -> int:
        return len(self._items)


class FanOut(Generic[T]):
    """The set of feeds of one output kind; consumers attach and detach at any time."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._feeds: list[Feed[T]] = []
        self._lock = threading.Lock()

    def attach(self, name: str, capacity: int = 10_000) -> Feed[T]:
        feed: Feed[T] = Feed(name, capacity)
        with self._lock:
            self._feeds = [*self._feeds, feed]
        return feed

    def detach(self, feed: Feed[T]) -> None:
        with self._lock:
            self._feeds = [f for f in self._feeds if f is not feed]

    def publish(self, items: list[T]) -> None:
        for feed in self._feeds:  # a copy-on-write list: safe without the lock
            feed.offer_many(items)

    @property
    def feeds(self) -> list[Feed[T]]:
        return list(self._feeds)
