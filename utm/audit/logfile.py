"""One MCAP audit file: channels with schemas, metadata, the Foxglove scene, flush and finish.

:class:`LogFile` is single-threaded and knows nothing of queues, threads or
rotation (that is :mod:`utm.audit.recorder`); it writes to any binary
stream, so tests use a ``BytesIO``.

Metadata records (MCAP ``Metadata``, string to string):

- ``utm.recording`` at file start: service and version, airspace and its ENU
  origin, radius formula name/version, the time conventions, the file's
  index in a rotated series and the previous file's name;
- ``utm.registry`` at file start: the registry snapshot (``vehicles``,
  ``links``, ``certificates`` in force), each a JSON document;
- ``utm.recording_end`` just before the summary: messages written to this
  file, drops so far, the next file's name.  A file cut by a crash lacks it.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import IO, Any, Final

import msgspec
import numpy as np
import numpy.typing as npt

import utm
from utm.audit import topics
from utm.audit.channels import RAW_ENCODING, schema_for_kind
from utm.audit.foxglove import RadiusBook, SceneBuilder
from utm.audit.mcapbatch import BatchWriter
from utm.audit.records import CertificateEvent, RecorderStatus
from utm.core import FORMULA_2, FORMULAS
from utm.wire.geodesy import EnuFrame

__all__ = ["META_END", "META_RECORDING", "META_REGISTRY", "PROFILE", "FileInfo", "LogFile"]

log = logging.getLogger(__name__)

PROFILE: Final = ""  # no well-known MCAP profile fits JSON-Schema channels; the empty profile is the spec's default
META_RECORDING: Final = "utm.recording"
META_REGISTRY: Final = "utm.registry"
META_END: Final = "utm.recording_end"
LIBRARY: Final = f"utm {utm.__version__} (python mcap, batched)"

_SCENE_KINDS: Final = frozenset({"state", "batch"})
ZSTD_LEVEL: Final = 1
"""Chunks compress at zstd level 1: on broadcast JSON as small as level 3 (within 1 %) for about 20 % less CPU."""


@dataclass(frozen=True, slots=True)
class FileInfo:
    """Facts written into ``utm.recording``.  Times are ns since the Unix epoch (UTC)."""

    airspace: str
    started_at_ns: int
    frame: EnuFrame | None = None
    file_index: int = 0
    previous_file: str = ""
    flush_interval_s: float = 1.0
    service_version: str = utm.__version__
    extra: Mapping[str, str] = field(default_factory=dict)

    def metadata(self) -> dict[str, str]:
        """The ``utm.recording`` record, all values strings (MCAP metadata is ``map<string, string>``)."""
        origin = (
            {"lat0": self.frame.lat0, "lon0": self.frame.lon0, "alt0": self.frame.alt0}
            if self.frame is not None
            else None
        )
        return {
            "service": "utm",
            "service_version": self.service_version,
            "airspace": self.airspace,
            "enu_origin": json.dumps(origin),
            "scene_frame_id": "enu",
            # the service's default for new certificates; each certificate record names its own formula
            "formula_name": FORMULA_2.name,
            "formula_version": FORMULA_2.version,
            "formulas": json.dumps({f.name: f.version for f in FORMULAS.values()}),
            "tau_dm_meaning": FORMULA_2.tau_dm_meaning,
            "started_at_ns": str(self.started_at_ns),
            "file_index": str(self.file_index),
            "previous_file": self.previous_file,
            "flush_interval_s": repr(self.flush_interval_s),
            "log_time": "receive time at the recorder host, ns since the Unix epoch (UTC)",
            "publish_time": "sender's time stamp (send_time_ns, eval_time_ns, measured_at_ns ...), ns UTC",
            "clock_assumption": "delay = log_time - publish_time assumes sender and recorder clocks are synchronised",
            **dict(self.extra),
        }


class LogFile:
    """Writes one MCAP file: zstd chunks of ``chunk_size`` bytes (uncompressed), every index, a summary.

    ``frame`` enables the Foxglove scene channel at ``scene_period_ns``
    (``None`` disables it).  ``radii`` is shared across rotated files so the
    scene keeps what earlier certificate events said.
    """

    def __init__(
        self,
        stream: IO[bytes],
        info: FileInfo,
        *,
        registry_snapshot: Mapping[str, Any] | None = None,
        chunk_size: int = 1 << 20,
        scene_period_ns: int | None = 100_000_000,
        radii: RadiusBook | None = None,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
    ) -> None:
        self.info = info
        self._stream = stream
        self._writer = BatchWriter(stream, chunk_size=chunk_size, zstd_level=ZSTD_LEVEL)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence = np.zeros(64, np.int64)  # the last sequence number per channel id
        self.written = 0
        self.radii = radii if radii is not None else RadiusBook()
        self._scene: SceneBuilder | None = None
        self._scene_topic = ""
        if info.frame is not None and scene_period_ns:
            self._scene = SceneBuilder(info.frame, self.radii, period_ns=scene_period_ns)
            self._scene_topic = topics.audit_topic(info.airspace, topics.SCENE)
        self._writer.add_metadata(META_RECORDING, info.metadata())
        snap = registry_snapshot if registry_snapshot is not None else {}
        self._writer.add_metadata(META_REGISTRY, _snapshot_metadata(snap))
        for name, values in (metadata or {}).items():
            self._writer.add_metadata(name, dict(values))
        self._finished = False

    # -- writing -----------------------------------------------------------------

    def write(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one message on ``topic`` (a channel is registered the first time a topic is seen)."""
        self.write_batch((topic,), (payload,), (log_time_ns,), (publish_time_ns,))

    def write_batch(
        self,
        topics: Sequence[str],
        payloads: Sequence[bytes],
        log_times_ns: Sequence[int] | npt.NDArray[np.uint64],
        publish_times_ns: Sequence[int] | npt.NDArray[np.uint64],
    ) -> None:
        """Append messages in order: message ``i`` is ``payloads[i]`` on ``topics[i]``, times in ns.

        Sequence numbers count per channel from 1 (wrapping at 2**32); the
        Foxglove scene, when due, follows the batch at its latest log time.
        """
        if not topics:
            return
        channel, log = self._append(topics, payloads, log_times_ns, publish_times_ns)
        scene = self._scene
        if scene is not None:
            scene.observe(channel, payloads)
            now = int(log.max())
            if scene.due(now):
                t0 = time.thread_time_ns()
                self._append((self._scene_topic,), (scene.render(now),), (now,), (now,))
                scene.schedule(now, time.thread_time_ns() - t0)

    def write_certificate(self, event: CertificateEvent, log_time_ns: int) -> None:
        """Record a certificate event and let the scene know the new radii."""
        self.radii.certificate(
            event=event.event,
            certificate_id=event.certificate_id,
            ownship_id=event.ownship_id,
            r_s=event.r_s,
            r_m=event.r_m,
        )
        topic = topics.audit_topic(self.info.airspace, topics.CERTIFICATES)
        self.write(topic, msgspec.json.encode(event), log_time_ns, event.at_ns)

    def write_status(self, status: RecorderStatus) -> None:
        """Record the recorder's heartbeat."""
        topic = topics.audit_topic(self.info.airspace, topics.RECORDER)
        self.write(topic, msgspec.json.encode(status), status.at_ns, status.at_ns)

    def flush(self) -> None:
        """Close the chunk in progress and push it to the stream (the caller fsyncs)."""
        self._writer.flush()

    def tell(self) -> int:
        """Bytes written to the stream so far."""
        return self._stream.tell()

    def finish(self, end_metadata: Mapping[str, str] | None = None) -> None:
        """Write ``utm.recording_end``, the summary and the footer.  Idempotent; does not close the stream."""
        if self._finished:
            return
        self._finished = True
        self._writer.flush()
        meta = {"written": str(self.written), **dict(end_metadata or {})}
        self._writer.add_metadata(META_END, meta)
        self._writer.finish()
        self._stream.flush()

    # -- internals ---------------------------------------------------------------

    def _append(
        self,
        topics: Sequence[str],
        payloads: Sequence[bytes],
        log_times_ns: Sequence[int] | npt.NDArray[np.uint64],
        publish_times_ns: Sequence[int] | npt.NDArray[np.uint64],
    ) -> tuple[npt.NDArray[np.uint16], npt.NDArray[np.uint64]]:
        """Hand a batch to the writer (registering new topics); returns its channel ids and log times."""
        n = len(topics)
        try:
            channel = np.fromiter(map(self._channels.__getitem__, topics), np.uint16, n)
        except KeyError:  # a topic seen for the first time: register, in order of first appearance
            for topic in topics:
                if topic not in self._channels:
                    self._register(topic)
            channel = np.fromiter(map(self._channels.__getitem__, topics), np.uint16, n)
        log, publish = _u64(log_times_ns, n), _u64(publish_times_ns, n)
        self._writer.add_messages(channel, log, publish, self._next_sequences(channel), payloads)
        self.written += n
        return channel, log

    def _next_sequences(self, channel: npt.NDArray[np.uint16]) -> npt.NDArray[np.uint32]:
        """Per-channel sequence numbers for a batch, in order (a per-channel running count, vectorised)."""
        order = np.argsort(channel, kind="stable")
        grouped = channel[order]
        first = np.flatnonzero(np.concatenate(([True], grouped[1:] != grouped[:-1])))
        counts = np.diff(np.append(first, len(grouped)))
        seq = np.empty(len(channel), np.int64)
        seq[order] = self._sequence[grouped] + np.arange(len(grouped)) - np.repeat(first, counts) + 1
        self._sequence[grouped[first]] += counts
        return (seq & 0xFFFFFFFF).astype(np.uint32)

    def _register(self, topic: str) -> int:
        kind = topics.kind_of(topic)
        schema = schema_for_kind(kind)
        if schema is None:
            log.warning("recording %r outside the key space on a raw channel without schema", topic)
            channel_id = self._writer.register_channel(topic, RAW_ENCODING, 0)
        else:
            schema_id = self._schemas.get(schema.name)
            if schema_id is None:
                schema_id = self._writer.register_schema(schema.name, schema.encoding, schema.data)
                self._schemas[schema.name] = schema_id
            channel_id = self._writer.register_channel(topic, schema.message_encoding, schema_id)
        if channel_id >= len(self._sequence):
            self._sequence = np.concatenate([self._sequence, np.zeros(len(self._sequence), np.int64)])
        if self._scene is not None and kind in _SCENE_KINDS:
            self._scene.track(channel_id, kind)
        self._channels[topic] = channel_id
        return channel_id


def _u64(times: Sequence[int] | npt.NDArray[np.uint64], n: int) -> npt.NDArray[np.uint64]:
    return times if isinstance(times, np.ndarray) else np.fromiter(times, np.uint64, n)


def _snapshot_metadata(snapshot: Mapping[str, Any]) -> dict[str, str]:
    out = {name: json.dumps(snapshot.get(name, []), sort_keys=True, default=str) for name in _SNAPSHOT_PARTS}
    for name, value in snapshot.items():
        if name not in out:
            out[name] = value if isinstance(value, str) else json.dumps(value, sort_keys=True, default=str)
    return out


_SNAPSHOT_PARTS: Final = ("vehicles", "links", "certificates")
