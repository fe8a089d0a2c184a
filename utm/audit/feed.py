"""The standalone recorder's input: its own Zenoh subscription to everything in the airspace.

One subscriber on ``utm/v1/<airspace>/**`` (states, batches, alerts, link
reports, truth) stamps each sample with the receive time and hands the raw
bytes to the recorder.  The callback runs on a Zenoh thread and does only
that: a bytes copy, a time stamp, a field search for the sender's time
(:func:`utm.audit.stamps.publish_time_ns`), a non-blocking enqueue.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import zenoh

from utm.audit.recorder import RecordSink
from utm.audit.stamps import publish_time_ns
from utm.wire import keys

__all__ = ["ZenohFeed"]

log = logging.getLogger(__name__)


class ZenohFeed:
    """Subscribes ``sink`` to the airspace on an open ``session`` (which the caller owns and closes)."""

    def __init__(
        self, session: zenoh.Session, airspace: str, sink: RecordSink, clock_ns: Callable[[], int] = time.time_ns
    ) -> None:
        self.key_expr = keys.airspace_all(airspace)
        self._session = session
        self._sink = sink
        self._clock_ns = clock_ns
        self._subscriber: Any = None
        self.received = 0

    def start(self) -> None:
        """Declare the subscriber."""
        put = zenoh.SampleKind.PUT
        record = self._sink.record
        clock = self._clock_ns

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != put:
                return
            now = clock()
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            record(key, payload, now, publish_time_ns(key, payload, now))
            self.received += 1

        self._subscriber = self._session.declare_subscriber(self.key_expr, on_sample)
        log.info("recording %s", self.key_expr)

    def close(self) -> None:
        """Undeclare the subscriber (idempotent)."""
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None

    def __enter__(self) -> ZenohFeed:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
