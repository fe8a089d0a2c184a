"""Reading a recording: one or several (rotated) MCAP files as one log-time-ordered stream.

Files must have a summary (finished, or rewritten by ``utm audit
recover``); a cut file is refused with a message that says so.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader

from utm.audit import topics
from utm.errors import DomainError
from utm.wire.geodesy import EnuFrame

__all__ = ["Recorded", "RecordingInfo", "iter_recording", "read_info"]


@dataclass(frozen=True, slots=True)
class Recorded:
    """One recorded message: topic, its kind (:func:`utm.audit.topics.kind_of`), raw bytes, both times (ns)."""

    topic: str
    kind: str | None
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass(frozen=True)
class RecordingInfo:
    """Metadata of a recording: the first file's ``utm.recording`` and every file's registry snapshot."""

    files: tuple[Path, ...]
    airspace: str
    frame: EnuFrame | None
    formula: str
    recording: dict[str, str]
    registry: tuple[dict[str, Any], ...]
    extra: dict[str, dict[str, str]]
    start_ns: int | None
    end_ns: int | None
    messages: int


def _open(path: Path, stack: ExitStack) -> SeekingReader:
    f = stack.enter_context(open(path, "rb"))  # noqa: SIM115 - closed by the caller's ExitStack
    reader = SeekingReader(f)
    try:
        summary = reader.get_summary()
    except (McapError, ValueError, EOFError) as exc:
        raise DomainError("file", f"{path}: not a finished MCAP file ({exc}); run `utm audit recover` first") from None
    if summary is None:
        raise DomainError("file", f"{path}: MCAP file without summary; run `utm audit recover` first")
    return reader


def read_info(files: Sequence[Path]) -> RecordingInfo:
    """The recording's metadata and message statistics; raises :class:`DomainError` for unusable files."""
    if not files:
        raise DomainError("files", "no MCAP file given")
    recording: dict[str, str] = {}
    registry: list[dict[str, Any]] = []
    extra: dict[str, dict[str, str]] = {}
    start = end = None
    count = 0
    with ExitStack() as stack:
        for path in files:
            reader = _open(path, stack)
            summary = reader.get_summary()
            assert summary is not None
            if summary.statistics is not None and summary.statistics.message_count:
                s, e = summary.statistics.message_start_time, summary.statistics.message_end_time
                start = s if start is None else min(start, s)
                end = e if end is None else max(end, e)
                count += summary.statistics.message_count
            for meta in reader.iter_metadata():
                data = dict(meta.metadata)
                if meta.name == "utm.recording" and not recording:
                    recording = data
                elif meta.name == "utm.registry":
                    registry.append({k: _maybe_json(v) for k, v in data.items()})
                elif meta.name not in extra:
                    extra[meta.name] = data
    origin = _maybe_json(recording.get("enu_origin", "null"))
    frame = EnuFrame(origin["lat0"], origin["lon0"], origin["alt0"]) if isinstance(origin, dict) else None
    return RecordingInfo(
        files=tuple(files),
        airspace=recording.get("airspace", ""),
        frame=frame,
        formula=f"{recording.get('formula_name', '?')} {recording.get('formula_version', '?')}",
        recording=recording,
        registry=tuple(registry),
        extra=extra,
        start_ns=start,
        end_ns=end,
        messages=count,
    )


def iter_recording(
    files: Sequence[Path], *, start_ns: int | None = None, end_ns: int | None = None
) -> Iterator[Recorded]:
    """Every message of ``files`` merged in log-time order, optionally within ``[start_ns, end_ns)``."""
    with ExitStack() as stack:
        streams = []
        for path in files:
            reader = _open(path, stack)
            streams.append(
                (
                    Recorded(c.topic, topics.kind_of(c.topic), m.data, m.log_time, m.publish_time)
                    for _, c, m in reader.iter_messages(starting_at=start_ns, ending_before=end_ns)
                )
            )
        yield from heapq.merge(*streams, key=lambda r: r.log_time_ns)


def _maybe_json(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text
