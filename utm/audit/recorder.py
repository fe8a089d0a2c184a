"""The audit recorder: a bounded queue in front of a writer thread that owns the MCAP files.

Producers (Zenoh callbacks, the monitor's hooks) call :meth:`Recorder.record`,
which never blocks: it appends to an in-memory queue or, when the queue
holds ``queue_max`` items (the disk is slower than the traffic), counts a
drop and returns ``False``.  Drops are reported by :meth:`Recorder.stats`,
in every heartbeat (``audit/recorder`` channel) and in each file's
``utm.recording_end`` metadata.

The writer thread wakes every ``drain_interval_s`` (or sooner when a batch
is waiting), takes everything queued as one batch into the current
:class:`LogFile` (which packs it with :class:`~utm.audit.mcapbatch.BatchWriter`),
and every ``flush_interval_s`` closes the chunk in progress, writes it and
``fsync``\\s the file: a ``kill -9`` loses at most that interval (plus what
was still queued).  ``utm audit recover`` makes a cut file whole again.
Files rotate when they pass ``rotate_bytes`` or ``rotate_interval_s``; each
new file starts with the metadata and a fresh registry snapshot.
"""

from __future__ import annotations

import collections
import datetime as dt
import logging
import operator
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Final, NamedTuple, Protocol

import msgspec
import numpy as np
import numpy.typing as npt
from prometheus_client.registry import Collector

from utm.audit import topics
from utm.audit.foxglove import RadiusBook
from utm.audit.logfile import FileInfo, LogFile
from utm.audit.metrics import RecorderCollector, recorder_metrics_text
from utm.audit.records import CertificateEvent, RecorderStatus
from utm.audit.stamps import publish_time_ns, publish_times_ns
from utm.errors import DomainError
from utm.wire import Alert, LinkReport, Rejection, encode, keys
from utm.wire.geodesy import EnuFrame

__all__ = ["RecordSink", "Recorder", "RecorderConfig", "RecorderStats"]

log = logging.getLogger(__name__)

_DRAIN_BATCH: Final = 65_536  # messages per batch at most (a batch is packed with numpy: bigger is cheaper)

Item = tuple[str, bytes, int, int | None]
"""``(topic, payload, log_time_ns, publish_time_ns)``; a ``None`` publish time is read from the payload."""
Source = Callable[[], Iterable[Item]]
"""A poll function the writer thread drains (see :meth:`Recorder.add_source`)."""
_KEY, _PAYLOAD, _RECEIVED, _PUBLISHED = map(operator.itemgetter, range(4))
ReceivedRow = tuple[str, bytes, int] | tuple[str, bytes, int, bytes | None]
"""``(key, payload, received_at_ns)``, as :class:`utm.transport.Received` (whose attachment is not recorded)."""


class _Batch(NamedTuple):
    """Received samples queued as one item: ``(key, payload, received_at_ns)`` rows and their send times."""

    received: Sequence[ReceivedRow]
    send_ns: Sequence[int | None]


class RecordSink(Protocol):
    """The recorder's input, as the monitor and the Zenoh feed see it.

    ``record(topic, payload_bytes, log_time_ns, publish_time_ns) -> bool``:
    ``topic`` is the key expression it arrived on, ``payload_bytes`` exactly
    as received, ``log_time_ns`` the receive time and ``publish_time_ns``
    the sender's time stamp (ns since the Unix epoch, UTC), or ``None`` to
    have the writer thread read it from the payload
    (:func:`utm.audit.stamps.publish_time_ns`).  Returns ``False`` when the
    message had to be dropped.  Never blocks.
    """

    def record(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None) -> bool: ...


@dataclass(frozen=True, slots=True)
class RecorderConfig:
    """Where and how to record.  Sizes in bytes, intervals in seconds.

    ``frame`` is the airspace's ENU frame (written in the metadata and used
    by the Foxglove scene, at ``scene_rate_hz``; 0 disables the scene).
    ``drain_interval_s`` is how long the writer thread sleeps between batches
    when less than a full batch is waiting (it bounds nothing a crash can
    lose: that is ``flush_interval_s``).
    """

    out_dir: Path
    airspace: str
    frame: EnuFrame | None = None
    flush_interval_s: float = 1.0
    drain_interval_s: float = 0.05
    chunk_size: int = 1 << 20
    rotate_bytes: int = 512 << 20
    rotate_interval_s: float = 3600.0
    queue_max: int = 1_000_000
    scene_rate_hz: float = 10.0
    file_prefix: str = "utm"
    fsync: bool = True

    def __post_init__(self) -> None:
        keys.check_chunk("airspace", self.airspace)
        keys.check_chunk("file_prefix", self.file_prefix)
        for name, value in (
            ("flush_interval_s", self.flush_interval_s),
            ("drain_interval_s", self.drain_interval_s),
            ("rotate_interval_s", self.rotate_interval_s),
        ):
            if not value > 0:
                raise DomainError(name, f"must be > 0 s, got {value!r}")
        for name, ivalue in (("chunk_size", self.chunk_size), ("rotate_bytes", self.rotate_bytes)):
            if ivalue < 1024:
                raise DomainError(name, f"must be >= 1024 bytes, got {ivalue!r}")
        if self.queue_max < 1:
            raise DomainError("queue_max", f"must be >= 1, got {self.queue_max!r}")
        if self.scene_rate_hz < 0:
            raise DomainError("scene_rate_hz", f"must be >= 0, got {self.scene_rate_hz!r}")


@dataclass(frozen=True, slots=True)
class RecorderStats:
    """Counters since start of what producers handed over: ``written`` to a chunk, ``dropped``, ``queued``.

    The recorder's own heartbeats and Foxglove scenes are in the files but not in these counts.
    """

    written: int
    dropped: int
    queued: int
    files: tuple[Path, ...]
    failed: str | None


class Recorder:
    """Records everything handed to :meth:`record` into rotating MCAP files under ``config.out_dir``.

    ``snapshot`` returns the registry snapshot (``{"vehicles": [...],
    "links": [...], "certificates": [...]}``) written at each file start; it
    is called on the writer thread.  Without it, the certificates in force
    are the ones seen as certificate events so far.  ``clock_ns`` is the
    recorder's wall clock (ns UTC), used for heartbeats and file names.
    ``metadata`` adds named metadata records to every file (e.g. the
    monitor's configuration).  Use as a context manager, or call
    :meth:`start` and :meth:`stop`.
    """

    def __init__(
        self,
        config: RecorderConfig,
        *,
        snapshot: Callable[[], Mapping[str, Any]] | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        extra_metadata: Mapping[str, str] | None = None,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
    ) -> None:
        self.config = config
        self._snapshot = snapshot
        self._clock_ns = clock_ns
        self._extra = dict(extra_metadata or {})
        self._metadata = {name: dict(values) for name, values in (metadata or {}).items()}
        self._sources: list[Source] = []
        self._queue: collections.deque[Item | _Batch] = collections.deque()
        self._queue_max = config.queue_max
        self._batch_lock = threading.Lock()
        self._batched = 0  # messages inside queued _Batch items (len(queue) counts each batch as one) ...
        self._batch_items = 0  # ... and how many such items are queued
        self._accepting = False
        self._drop_lock = threading.Lock()
        self._dropped = 0
        self._written = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._files: list[Path] = []
        self._failed: str | None = None
        self._radii = RadiusBook()
        self._in_force: dict[str, dict[str, Any]] = {}
        self._cert_topic = topics.audit_topic(config.airspace, topics.CERTIFICATES)
        self._rejection_topic = topics.audit_topic(config.airspace, topics.REJECTIONS)
        self._file: LogFile | None = None
        self._stream: IO[bytes] | None = None
        self._thread_cpu_s = 0.0

    # -- producer side (any thread, never blocks) ----------------------------------

    def record(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None) -> bool:
        """Queue one message; ``False`` (and a counted drop) if the queue is full or the recorder stopped."""
        if not self._accepting or len(self._queue) - self._batch_items + self._batched >= self._queue_max:
            with self._drop_lock:
                self._dropped += 1
            return False
        self._queue.append((topic, payload, log_time_ns, publish_time_ns))
        return True

    def record_received(self, received: Sequence[ReceivedRow], send_ns: Sequence[int | None]) -> int:
        """Queue received samples as one item: ``(key, payload, received_at_ns)`` rows and their send times.

        Log time is each sample's receive time; a ``None`` send time is read
        from the payload.  This is how the monitor hands over a cycle's
        samples without a tuple per sample.  Returns how many fit; the rest
        are counted drops.
        """
        if len(received) != len(send_ns):
            raise ValueError("record_received: one send time per sample")
        with self._batch_lock:
            room = self._queue_max - (len(self._queue) - self._batch_items + self._batched) if self._accepting else 0
            n = min(len(received), max(0, room))
            if n:
                rows = received if n == len(received) else received[:n]
                self._queue.append(_Batch(rows, send_ns if n == len(send_ns) else send_ns[:n]))
                self._batched += n
                self._batch_items += 1
        if n < len(received):
            with self._drop_lock:
                self._dropped += len(received) - n
        return n

    def record_alert(self, alert: Alert, operator_id: str, log_time_ns: int | None = None) -> bool:
        """Record an alert on its own key (``.../alerts/<operator>/<ownship>/<obstacle>``, ``operator_id`` the
        ownship's); publish time = ``eval_time_ns``."""
        topic = keys.alert_key(self.config.airspace, operator_id, alert.ownship_id, alert.obstacle_id)
        now = self._clock_ns() if log_time_ns is None else log_time_ns
        return self.record(topic, encode(alert, validate=False), now, alert.eval_time_ns)

    def record_link_report(self, report: LinkReport, operator_id: str, log_time_ns: int | None = None) -> bool:
        """Record a measured link report on ``.../links/<operator>/<vehicle_id>``; publish time = ``measured_at_ns``."""
        topic = keys.link_key(self.config.airspace, operator_id, report.vehicle_id)
        now = self._clock_ns() if log_time_ns is None else log_time_ns
        return self.record(topic, encode(report, validate=False), now, report.measured_at_ns)

    def record_rejection(self, rejection: Rejection, log_time_ns: int | None = None) -> bool:
        """Record a refused input (what and why) on ``.../audit/rejections``."""
        now = self._clock_ns() if log_time_ns is None else log_time_ns
        return self.record(self._rejection_topic, encode(rejection, validate=False), now, rejection.received_at_ns)

    def record_certificate(self, event: CertificateEvent, log_time_ns: int | None = None) -> bool:
        """Record a certificate issued/superseded/revoked on ``.../audit/certificates``."""
        now = self._clock_ns() if log_time_ns is None else log_time_ns
        return self.record(self._cert_topic, msgspec.json.encode(event), now, event.at_ns)

    def add_source(self, poll: Source) -> None:
        """Have the writer thread call ``poll()`` on every loop and write what it returns.

        ``poll`` returns ``(topic, payload, log_time_ns, publish_time_ns)``
        tuples; it is how already-bounded queues (the monitor's feeds) are
        drained without another thread.
        """
        self._sources = [*self._sources, poll]  # copy on write: the writer thread may be iterating

    # -- lifecycle -----------------------------------------------------------------

    def start(self) -> None:
        """Open the first file and start the writer thread."""
        if self._thread is not None:
            raise RuntimeError("recorder already started")
        self.config.out_dir.mkdir(parents=True, exist_ok=True)
        self._open(previous="")
        self._accepting = True
        self._thread = threading.Thread(target=self._run, name="utm-audit-writer", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 30.0) -> RecorderStats:
        """Stop accepting, write what is queued, finish the file (summary, footer) and join the thread."""
        self._accepting = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.error("audit writer did not stop within %.1f s", timeout_s)
        return self.stats()

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stats(self) -> RecorderStats:
        """Current counters (safe from any thread)."""
        return RecorderStats(
            written=self._written,
            dropped=self._dropped,
            queued=self._queued(),
            files=tuple(self._files),
            failed=self._failed,
        )

    def _queued(self) -> int:
        with self._batch_lock:
            return len(self._queue) - self._batch_items + self._batched

    def metrics_collector(self) -> Collector:
        """The counters as a prometheus-client collector (``utm serve`` adds it to the service's ``/metrics``)."""
        return RecorderCollector(self)

    def metrics_text(self) -> str:
        """The counters in Prometheus text format, this recorder alone."""
        return recorder_metrics_text(self)

    def now_ns(self) -> int:
        """The recorder's clock (ns since the Unix epoch): log time for what it stamps itself."""
        return self._clock_ns()

    @property
    def writer_cpu_s(self) -> float:
        """CPU time (s) the writer thread has used so far, updated at each flush and at stop."""
        return self._thread_cpu_s

    # -- writer thread ---------------------------------------------------------------

    def _run(self) -> None:
        cfg = self.config
        next_flush = time.monotonic() + cfg.flush_interval_s
        opened = time.monotonic()
        try:
            while True:
                # Read before draining: the last drain then polls the sources after stop() was called,
                # so what the monitor handed over before it stopped is in the file.
                stopping = self._stop.is_set()
                n = self._drain()
                now = time.monotonic()
                if now >= next_flush:
                    self._flush()
                    next_flush = now + cfg.flush_interval_s
                    assert self._file is not None
                    if self._file.tell() >= cfg.rotate_bytes or now - opened >= cfg.rotate_interval_s:
                        self._rotate()
                        opened = time.monotonic()
                if stopping and not self._queue:
                    break
                if n < _DRAIN_BATCH:
                    self._stop.wait(min(cfg.drain_interval_s, max(0.0, next_flush - now)))
            self._close(next_file="")
        except Exception as exc:  # the monitor must keep running; the failure is reported, not raised
            self._accepting = False
            self._failed = f"{type(exc).__name__}: {exc}"
            log.exception("audit recorder failed; recording stopped")
            self._abandon()
        finally:
            self._thread_cpu_s = time.thread_time()

    def _drain(self) -> int:
        """Write up to about ``_DRAIN_BATCH`` queued messages, in queue order; returns how many."""
        q = self._queue
        for poll in self._sources:
            q.extend(poll())
        n = 0
        singles: list[Item] = []
        while q and n < _DRAIN_BATCH:
            item = q.popleft()
            if isinstance(item, _Batch):
                if singles:
                    self._write(singles, list(map(_PUBLISHED, singles)))
                    singles = []
                self._write(item.received, item.send_ns)
                with self._batch_lock:
                    self._batched -= len(item.received)
                    self._batch_items -= 1
                n += len(item.received)
            else:
                singles.append(item)
                n += 1
        if singles:
            self._write(singles, list(map(_PUBLISHED, singles)))
        assert self._file is not None
        if n and self._file.tell() >= self.config.rotate_bytes:
            self._flush()
            self._rotate()
        return n

    def _write(self, rows: Sequence[Item] | Sequence[ReceivedRow], publish: Sequence[int | None]) -> None:
        """Write ``(topic, payload, log_time_ns, ...)`` rows with their publish times as one batch."""
        topics_ = list(map(_KEY, rows))
        payloads = list(map(_PAYLOAD, rows))
        log_ns = np.fromiter(map(_RECEIVED, rows), np.uint64, len(rows))
        if self._cert_topic in topics_:
            for topic, payload in zip(topics_, payloads, strict=True):
                if topic == self._cert_topic:
                    self._apply_certificate(payload)
        assert self._file is not None
        self._file.write_batch(topics_, payloads, log_ns, _publish_times(topics_, payloads, log_ns, publish))
        self._written += len(rows)

    def _apply_certificate(self, payload: bytes) -> None:
        try:
            event = msgspec.json.decode(payload, type=CertificateEvent)
        except msgspec.ValidationError:
            log.warning("certificate event that does not match its schema recorded as is")
            return
        self._radii.certificate(
            event=event.event,
            certificate_id=event.certificate_id,
            ownship_id=event.ownship_id,
            r_s=event.r_s,
            r_m=event.r_m,
        )
        if event.event == "issued":
            self._in_force[event.certificate_id] = msgspec.to_builtins(event)
        else:
            self._in_force.pop(event.certificate_id, None)

    def _flush(self) -> None:
        assert self._file is not None and self._stream is not None
        self._file.write_status(self._status())
        self._file.flush()
        self._stream.flush()
        if self.config.fsync:
            os.fsync(self._stream.fileno())
        self._thread_cpu_s = time.thread_time()

    def _status(self) -> RecorderStatus:
        return RecorderStatus(
            at_ns=self._clock_ns(),
            file_index=len(self._files) - 1,
            written=self._written,
            dropped=self._dropped,
            queued=self._queued(),
            flush_interval_s=self.config.flush_interval_s,
        )

    def _file_name(self, index: int) -> Path:
        stamp = dt.datetime.fromtimestamp(self._clock_ns() / 1e9, tz=dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")
        return self.config.out_dir / f"{self.config.file_prefix}-{self.config.airspace}-{stamp}-{index:04d}.mcap"

    def _open(self, previous: str, path: Path | None = None) -> None:
        cfg = self.config
        index = len(self._files)
        path = path if path is not None else self._file_name(index)
        snapshot = self._take_snapshot()
        stream = open(path, "xb")  # noqa: SIM115 - closed in _close/_abandon, across calls
        info = FileInfo(
            airspace=cfg.airspace,
            started_at_ns=self._clock_ns(),
            frame=cfg.frame,
            file_index=index,
            previous_file=previous,
            flush_interval_s=cfg.flush_interval_s,
            extra=self._extra,
        )
        scene_period = int(1e9 / cfg.scene_rate_hz) if cfg.scene_rate_hz > 0 else None
        self._file = LogFile(
            stream,
            info,
            registry_snapshot=snapshot,
            chunk_size=cfg.chunk_size,
            scene_period_ns=scene_period,
            radii=self._radii,
            metadata=self._metadata,
        )
        self._stream = stream
        self._files.append(path)
        log.info("recording to %s", path)

    def _take_snapshot(self) -> Mapping[str, Any]:
        if self._snapshot is None:
            return {"certificates": list(self._in_force.values()), "source": "certificate events seen by the recorder"}
        try:
            return self._snapshot()
        except Exception as exc:  # a registry outage must not stop recording; say so in the file
            log.exception("registry snapshot failed")
            return {"error": f"{type(exc).__name__}: {exc}"}

    def _rotate(self) -> None:
        old = self._files[-1]
        nxt = self._file_name(len(self._files))
        self._close(next_file=nxt.name)
        self._open(previous=old.name, path=nxt)

    def _close(self, next_file: str) -> None:
        assert self._file is not None and self._stream is not None
        self._file.write_status(self._status())
        self._file.finish({"dropped_total": str(self._dropped), "next_file": next_file})
        if self.config.fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()
        self._file = None
        self._stream = None

    def _abandon(self) -> None:
        if self._stream is not None:
            try:
                self._stream.close()
            except OSError:
                log.exception("closing the failed audit file")
            self._stream = None
            self._file = None


def _publish_times(
    topics_: list[str], payloads: list[bytes], log_ns: npt.NDArray[np.uint64], given: Sequence[int | None]
) -> npt.NDArray[np.uint64]:
    """The publish times as given; where one is ``None`` (or not a time), the sender's stamp read from the payload."""
    n = len(topics_)
    try:
        return np.fromiter(given, np.uint64, n)
    except (TypeError, OverflowError):
        pass
    if given.count(None) == n:  # as `utm record` hands them over: read them all, a batch at a time
        return publish_times_ns(topics_, payloads, log_ns)
    return np.fromiter(
        (
            pt if isinstance(pt, int) and 0 <= pt < 2**63 else publish_time_ns(t, p, lt)
            for t, p, lt, pt in zip(topics_, payloads, log_ns.tolist(), given, strict=True)
        ),
        np.uint64,
        n,
    )
