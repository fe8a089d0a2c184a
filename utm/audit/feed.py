"""The standalone recorder's input: its own Zenoh subscription to everything in the airspace.

One subscriber on ``utm/v2/<airspace>/**`` (states, batches, alerts, link
reports, truth) and one on ``utm/v3/<airspace>/**`` (the tiled states and
batches of a deployment with monitor workers, :mod:`utm.wire.tiles`) stamp
each sample with the receive time and hand the raw bytes, on the key they
arrived on, to the recorder.  The callback runs on a Zenoh thread and does only
that: a bytes copy, a time stamp, a non-blocking enqueue.  The sender's
time is read from the payload later, on the recorder's writer thread
(:func:`utm.audit.stamps.publish_time_ns`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import zenoh

from utm.audit.recorder import RecordSink
from utm.wire import keys

__all__ = ["ZenohFeed"]

log = logging.getLogger(__name__)


class ZenohFeed:
    """Subscribes ``sink`` to the airspace on an open ``session`` (which the caller owns and closes).

    ``kinds`` limits the subscription to some key kinds (``("truth",)``
    inside ``utm serve``, where the monitor hands over the rest); ``state``
    and ``batch`` include their tiled ``v3`` keys.
    """

    def __init__(
        self,
        session: zenoh.Session,
        airspace: str,
        sink: RecordSink,
        clock_ns: Callable[[], int] = time.time_ns,
        kinds: tuple[str, ...] | None = None,
    ) -> None:
        if kinds is None:
            self.key_exprs = [keys.airspace_all(airspace), keys.airspace_all_v3(airspace)]
        else:
            bad = [k for k in kinds if k not in keys.KINDS]
            if bad:
                raise keys.InvalidKeyError("kinds", f"{bad} are not key kinds {keys.KINDS}")
            air = keys.check_chunk("airspace", airspace)
            self.key_exprs = [f"{keys.PREFIX}/{keys.VERSION}/{air}/{k}/**" for k in kinds]
            self.key_exprs += [f"{keys.PREFIX}/{keys.V3}/{air}/{k}/**" for k in kinds if k in keys.TILED_KINDS]
        self._session = session
        self._sink = sink
        self._clock_ns = clock_ns
        self._subscribers: list[Any] = []
        self.received = 0

    def start(self) -> None:
        """Declare the subscribers."""
        put = zenoh.SampleKind.PUT
        record = self._sink.record
        clock = self._clock_ns

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != put:
                return
            now = clock()
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            record(key, payload, now, None)  # the writer thread reads the sender's stamp
            self.received += 1

        for key_expr in self.key_exprs:
            self._subscribers.append(self._session.declare_subscriber(key_expr, on_sample))
        log.info("recording %s", ", ".join(self.key_exprs))

    def close(self) -> None:
        """Undeclare the subscribers (idempotent)."""
        while self._subscribers:
            self._subscribers.pop().undeclare()

    def __enter__(self) -> ZenohFeed:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
