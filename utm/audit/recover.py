"""Rewrite a cut-off MCAP file (no summary, no footer: the recorder was killed) into a valid indexed one.

A seeking reader cannot open such a file, because it starts from the
footer.  The ``mcap`` package's stream reader (the engine of its
``NonSeekingReader``) reads records front to back; a chunk is only yielded
once it has been read whole (and, here, its CRC checked), so every message
of every completed chunk comes back and the torn tail is dropped.  Schemas,
channels, metadata and attachments are copied; a ``utm.recovered`` metadata
record says what was done.
"""

from __future__ import annotations

import logging
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

from utm.errors import DomainError

__all__ = ["META_RECOVERED", "RecoveryResult", "recover"]

log = logging.getLogger(__name__)

META_RECOVERED = "utm.recovered"


@dataclass(frozen=True, slots=True)
class RecoveryResult:
    """What :func:`recover` got back.  Times in ns since the Unix epoch; ``None`` without messages.

    ``complete`` is true when the source had its data-end record (it was not
    cut); ``stopped`` says why reading ended otherwise.
    """

    messages: int
    channels: int
    metadata: int
    first_log_time_ns: int | None
    last_log_time_ns: int | None
    complete: bool
    stopped: str


def recover(src: Path, dst: Path, *, chunk_size: int = 1 << 20) -> RecoveryResult:
    """Copy every readable record of ``src`` into a new, finished MCAP file ``dst`` (which must not exist)."""
    if src.resolve() == dst.resolve():
        raise DomainError("dst", "must differ from the file being recovered")
    if dst.exists():
        raise DomainError("dst", f"{dst} exists; refusing to overwrite")
    size = src.stat().st_size
    try:
        return _recover(src, dst, size, chunk_size)
    except BaseException:
        dst.unlink(missing_ok=True)  # bad input changes nothing
        raise


def _recover(src: Path, dst: Path, size: int, chunk_size: int) -> RecoveryResult:
    with open(src, "rb") as inp, open(dst, "xb") as out:
        reader = StreamReader(inp, validate_crcs=True, record_size_limit=max(size, 1))
        writer: Writer | None = None
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        messages = n_meta = 0
        first = last = None
        complete = False
        stopped = "end of file"
        records = reader.records
        try:
            for record in records:
                if isinstance(record, Header):
                    writer = Writer(
                        out, chunk_size=chunk_size, compression=CompressionType.ZSTD, index_types=IndexType.ALL
                    )
                    writer.start(profile=record.profile, library=record.library)
                    continue
                if writer is None:
                    raise DomainError("src", "no MCAP header record at the start")
                if isinstance(record, Schema):
                    if record.id not in schema_ids:
                        schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    if record.id not in channel_ids:
                        channel_ids[record.id] = writer.register_channel(
                            record.topic,
                            record.message_encoding,
                            schema_ids.get(record.schema_id, 0),
                            dict(record.metadata),
                        )
                elif isinstance(record, Message):
                    cid = channel_ids.get(record.channel_id)
                    if cid is None:
                        log.warning("message on unknown channel %d skipped", record.channel_id)
                        continue
                    writer.add_message(cid, record.log_time, record.data, record.publish_time, record.sequence)
                    messages += 1
                    first = record.log_time if first is None else min(first, record.log_time)
                    last = record.log_time if last is None else max(last, record.log_time)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                    n_meta += 1
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        record.create_time, record.log_time, record.name, record.media_type, record.data
                    )
                elif isinstance(record, DataEnd):
                    complete = True
                    stopped = "data end record"
                    break
                elif isinstance(record, Footer):
                    break
        except (McapError, EOFError, ValueError, struct.error, zstandard.ZstdError) as exc:
            # A torn record at the tail: everything before it is whole and already copied.
            stopped = f"{type(exc).__name__} at byte {inp.tell()} of {size}: {exc}".rstrip(": ")
        if writer is None:
            raise DomainError("src", f"{src} is not an MCAP file (no header)")
        writer.add_metadata(
            META_RECOVERED,
            {
                "source": src.name,
                "messages": str(messages),
                "first_log_time_ns": "" if first is None else str(first),
                "last_log_time_ns": "" if last is None else str(last),
                "complete": str(complete).lower(),
                "stopped": stopped,
                "recovered_at_ns": str(time.time_ns()),
            },
        )
        writer.finish()  # type: ignore[no-untyped-call]
    return RecoveryResult(
        messages=messages,
        channels=len(channel_ids),
        metadata=n_meta,
        first_log_time_ns=first,
        last_log_time_ns=last,
        complete=complete,
        stopped=stopped,
    )
