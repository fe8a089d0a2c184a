"""An MCAP writer that takes messages a batch at a time: the ``mcap`` package's file, numpy for the per-message work.

Why it exists: ``mcap.writer.Writer`` spends 7-10 us of pure Python on
each message (a ``Message`` dataclass, five ``struct.pack`` calls into a
``BytesIO``, a tuple per index entry, a dict update for the statistics).
At 100,000 messages/s that is a whole core.  :class:`BatchWriter` writes
the *same bytes* as ``Writer(stream, chunk_size=..., compression=ZSTD,
index_types=IndexType.ALL)`` would for the same calls (checked byte for
byte in ``tests/audit/test_mcapbatch.py``), but packs the Message headers,
the MessageIndex records and the ChunkIndex offsets as numpy arrays, one
batch at a time, so the work per message is a few C loops.  Headers and
index records become bytes objects through ``tolist()`` on raw-bytes
(``V``) views of those arrays, in C; the chunk CRC is ``zlib-ng``'s
CRC-32 (the same polynomial as ``zlib.crc32``, 13x faster with the CPU's
carry-less multiply: 6 ns instead of 76 ns per 330-byte message).

Everything else (Header, Schema, Channel, Metadata, Chunk, Statistics,
SummaryOffset, DataEnd, Footer) is serialised by the ``mcap`` package's
own record classes.  The layout rules copied from ``Writer``:

- Schema and Channel records go into the chunk in progress;
- a chunk is finished after the record that takes it past ``chunk_size``
  (uncompressed bytes), and a chunk without messages is never written;
- after each chunk, one MessageIndex per channel, in the order the
  channels first appear in that chunk; its ChunkIndex goes to the summary;
- the summary: schemas, channels, statistics, chunk indexes, attachment
  indexes (none), metadata indexes, then the summary offsets; CRCs on the
  chunks and the summary, none on the data section (``Writer``'s default).

Times are ns (whatever epoch the caller uses); payloads are written as
given.  Not thread-safe: one writer thread owns it.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Mapping, Sequence
from typing import IO, Final

import numpy as np
import numpy.typing as npt
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC
from zlib_ng import zlib_ng

__all__ = ["BatchWriter"]

U64 = npt.NDArray[np.uint64]

# Message record: opcode, length, channel_id, sequence, log_time, publish_time, then the payload.
_MESSAGE: Final = np.dtype(
    [("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"), ("log", "<u8"), ("publish", "<u8")]
)
_MESSAGE_HEAD: Final = _MESSAGE.itemsize  # 31 bytes
_MESSAGE_BYTES: Final = np.dtype(f"V{_MESSAGE_HEAD}")  # a header as raw bytes: ``tolist()`` gives one bytes each
# MessageIndex record: opcode, length, channel_id, records byte length, then (log_time, offset) pairs.
_INDEX_HEAD: Final = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("records", "<u4")])
_INDEX_ENTRY: Final = np.dtype([("log", "<u8"), ("offset", "<u8")])
_INDEX_HEAD_BYTES: Final = np.dtype(f"V{_INDEX_HEAD.itemsize}")
_INDEX_ENTRY_BYTES: Final = np.dtype(f"V{_INDEX_ENTRY.itemsize}")
# ChunkIndex message_index_offsets entry: channel_id, offset.
_OFFSET_ENTRY: Final = np.dtype([("channel", "<u2"), ("offset", "<u8")])
_CHUNK_INDEX_HEAD: Final = struct.Struct("<BQQQQQI")
_CHUNK_INDEX_TAIL: Final = struct.Struct("<QI")
_SIZES: Final = struct.Struct("<QQ")
_COMPRESSION: Final = b"zstd"


def _record(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    data: bytes = builder.end()  # type: ignore[no-untyped-call]
    return data


class BatchWriter:
    """Writes one MCAP file to ``stream``: zstd chunks of ``chunk_size`` uncompressed bytes, every index, a summary.

    ``zstd_level`` 3 gives Writer's bytes; any level gives a valid file.
    Call :meth:`start` first and :meth:`finish` last (it does not close the
    stream).  :meth:`add_messages` takes a batch as arrays; sequence numbers
    are the caller's (uint32).
    """

    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1 << 20, zstd_level: int = 3) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._zstd = zstandard.ZstdCompressor(level=zstd_level)  # 3: zstandard.compress(), which Writer calls
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts = np.zeros(1, np.int64)  # messages per channel id, for the statistics
        self._count_order: list[int] = []  # channel ids in the order of their first message (Writer's dict order)
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._metadata_count = 0
        self._chunk_count = 0
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._finished = False
        # The chunk in progress, uncompressed: one buffer reused for every chunk (no per-chunk join and allocation).
        self._chunk = io.BytesIO()
        self._chunk_bytes = 0
        self._reset_chunk()

    # -- the calls of mcap.writer.Writer ------------------------------------------------

    def start(self, profile: str = "", library: str = "") -> None:
        """Write the magic and the Header record."""
        self._stream.write(MCAP0_MAGIC)
        self._stream.write(_record(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema (ids count from 1) and return its id."""
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, data=data, encoding=encoding, name=name)
        self._schemas[schema_id] = schema
        self._add_to_chunk(_record(schema))
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str] | None = None
    ) -> int:
        """Add a channel (ids count from 1; ``schema_id`` 0 = no schema) and return its id."""
        channel_id = len(self._channels) + 1
        if channel_id > 0xFFFF:
            raise ValueError("an MCAP file holds at most 65,535 channels")
        channel = Channel(
            id=channel_id,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels[channel_id] = channel
        if channel_id >= len(self._counts):
            self._counts = np.concatenate([self._counts, np.zeros(len(self._counts), np.int64)])
        self._add_to_chunk(_record(channel))
        return channel_id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a Metadata record (outside chunks) and index it."""
        offset = self._stream.tell()
        record = _record(Metadata(name=name, metadata=dict(data)))
        self._stream.write(record)
        self._metadata_count += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """Add one message (the batch path with a batch of one)."""
        self.add_messages(
            np.array([channel_id], np.uint16),
            np.array([log_time], np.uint64),
            np.array([publish_time], np.uint64),
            np.array([sequence], np.uint32),
            (data,),
        )

    def add_messages(
        self,
        channel_ids: npt.NDArray[np.uint16],
        log_times: U64,
        publish_times: U64,
        sequences: npt.NDArray[np.uint32],
        payloads: Sequence[bytes],
    ) -> None:
        """Add ``len(payloads)`` messages, in order: message ``i`` is ``(channel_ids[i], log_times[i], ...)``."""
        n = len(payloads)
        if n == 0:
            return
        if not (len(channel_ids) == len(log_times) == len(publish_times) == len(sequences) == n):
            raise ValueError("add_messages: all columns must have the same length")
        if int(channel_ids.min()) < 1 or int(channel_ids.max()) > len(self._channels):
            raise ValueError("add_messages: unknown channel id")
        lengths = np.fromiter(map(len, payloads), np.int64, n)
        head = np.empty(n, _MESSAGE)
        head["op"] = Opcode.MESSAGE
        head["length"] = lengths + (_MESSAGE_HEAD - 9)
        head["channel"] = channel_ids
        head["sequence"] = sequences
        head["log"] = log_times
        head["publish"] = publish_times
        self._count_messages(channel_ids, log_times)
        ends = np.cumsum(lengths + _MESSAGE_HEAD)  # end of message i, counted from the batch's start
        start = 0
        while start < n:
            base = int(ends[start - 1]) if start else 0
            # Writer finishes the chunk after the first message that takes it past chunk_size.
            first_over = int(np.searchsorted(ends, self._chunk_size - self._chunk_bytes + base, side="right"))
            stop = min(first_over + 1, n)
            self._add_messages_to_chunk(head[start:stop], payloads[start:stop], ends[start:stop] - base)
            if self._chunk_bytes > self._chunk_size:
                self._finish_chunk()
            start = stop

    def flush(self) -> None:
        """Finish the chunk in progress (if it holds a message), then flush the stream (the caller fsyncs)."""
        self._finish_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """Write the last chunk, DataEnd, the summary, the Footer and the closing magic.  Idempotent."""
        if self._finished:
            return
        self._finished = True
        self._finish_chunk()
        self._stream.write(_record(DataEnd(0)))
        summary_start = self._stream.tell()
        parts: list[bytes] = []
        offsets: list[SummaryOffset] = []
        size = 0

        def group(opcode: Opcode, records: list[bytes]) -> None:
            nonlocal size
            length = sum(map(len, records))
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + size, group_length=length))
            parts.extend(records)
            size += length

        group(Opcode.SCHEMA, [_record(s) for s in self._schemas.values()])
        group(Opcode.CHANNEL, [_record(c) for c in self._channels.values()])
        group(Opcode.STATISTICS, [_record(self._statistics())])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, [_record(m) for m in self._metadata_indexes])
        summary_offset_start = summary_start + size
        parts.extend(_record(o) for o in offsets)
        summary = b"".join(parts)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start if summary else 0, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._stream.write(summary)
        self._stream.write(
            _record(
                Footer(
                    summary_start=summary_start if summary else 0,
                    summary_offset_start=summary_offset_start,
                    summary_crc=crc,
                )
            )
        )
        self._stream.write(MCAP0_MAGIC)

    # -- chunks ------------------------------------------------------------------------

    def _reset_chunk(self) -> None:
        if self._chunk_bytes > 4 * self._chunk_size:  # a huge message grew the buffer: do not keep that much
            self._chunk = io.BytesIO()
        self._chunk.seek(0)
        self._chunk_bytes = 0
        self._chunk_messages = 0
        self._chunk_start_time = 0
        self._chunk_end_time = 0
        self._chunk_index: list[tuple[npt.NDArray[np.uint16], U64, npt.NDArray[np.int64]]] = []

    def _add_to_chunk(self, record: bytes) -> None:
        self._chunk.write(record)
        self._chunk_bytes += len(record)
        if self._chunk_bytes > self._chunk_size:
            self._finish_chunk()

    def _add_messages_to_chunk(
        self, head: npt.NDArray[np.void], payloads: Sequence[bytes], ends: npt.NDArray[np.int64]
    ) -> None:
        parts: list[bytes] = [b""] * (2 * len(payloads))
        parts[0::2] = head.view(_MESSAGE_BYTES).tolist()
        parts[1::2] = payloads
        self._chunk.writelines(parts)  # copied now, while the payloads are in cache
        log = head["log"]
        lo, hi = int(log.min()), int(log.max())
        if self._chunk_messages == 0:
            self._chunk_start_time = lo
        else:
            self._chunk_start_time = min(self._chunk_start_time, lo)
        self._chunk_end_time = max(self._chunk_end_time, hi)
        self._chunk_messages += len(payloads)
        offsets = self._chunk_bytes + np.concatenate(([0], ends[:-1]))
        self._chunk_index.append((head["channel"].copy(), log.copy(), offsets))
        self._chunk_bytes += int(ends[-1])

    def _finish_chunk(self) -> None:
        if self._chunk_messages == 0:
            return  # as Writer: a chunk without messages is not written (its records wait for the next)
        with self._chunk.getbuffer() as buffer, buffer[: self._chunk_bytes] as data:
            compressed = self._zstd.compress(data)
            crc = zlib_ng.crc32(data)  # zlib's CRC-32, with the CPU's carry-less multiply
        chunk_start = self._stream.tell()
        chunk = _record(
            Chunk(
                compression=_COMPRESSION.decode(),
                data=compressed,
                message_start_time=self._chunk_start_time,
                message_end_time=self._chunk_end_time,
                uncompressed_crc=crc,
                uncompressed_size=self._chunk_bytes,
            )
        )
        self._stream.write(chunk)
        index_start = self._stream.tell()
        index, offsets = self._message_indexes(index_start)
        self._stream.write(index)
        self._chunk_indexes.append(
            b"".join(
                (
                    _CHUNK_INDEX_HEAD.pack(
                        Opcode.CHUNK_INDEX,
                        8 * 4 + 4 + len(offsets) + 8 + 4 + len(_COMPRESSION) + 16,
                        self._chunk_start_time,
                        self._chunk_end_time,
                        chunk_start,
                        len(chunk),
                        len(offsets),
                    ),
                    offsets,
                    _CHUNK_INDEX_TAIL.pack(len(index), len(_COMPRESSION)),
                    _COMPRESSION,
                    _SIZES.pack(len(compressed), self._chunk_bytes),
                )
            )
        )
        self._chunk_count += 1
        self._reset_chunk()

    def _message_indexes(self, index_start: int) -> tuple[bytes, bytes]:
        """The chunk's MessageIndex records and its ChunkIndex ``message_index_offsets`` entries, as bytes."""
        channels = np.concatenate([c for c, _, _ in self._chunk_index])
        logs = np.concatenate([t for _, t, _ in self._chunk_index])
        offsets = np.concatenate([o for _, _, o in self._chunk_index])
        n = len(channels)
        first = np.full(int(channels.max()) + 1, n)  # each channel's first message in the chunk (n: none)
        np.minimum.at(first, channels, np.arange(n))
        ids = np.flatnonzero(first < n)
        order = ids[np.argsort(first[ids])]  # channels in order of first appearance in the chunk
        rank = np.zeros(len(first), np.uint16)  # 16-bit, so the stable argsort is a radix sort
        rank[order] = np.arange(len(order))
        by_group = np.argsort(rank[channels], kind="stable")
        counts = np.bincount(rank[channels], minlength=len(order))
        entries = np.empty(len(channels), _INDEX_ENTRY)
        entries["log"] = logs[by_group]
        entries["offset"] = offsets[by_group]
        heads = np.empty(len(order), _INDEX_HEAD)
        heads["op"] = Opcode.MESSAGE_INDEX
        heads["length"] = 6 + 16 * counts
        heads["channel"] = order
        heads["records"] = 16 * counts
        # Each group's record is its head and then its entries; views as raw bytes make them bytes objects in C.
        parts: list[bytes] = [b""] * (2 * len(order))
        parts[0::2] = heads.view(_INDEX_HEAD_BYTES).tolist()
        if len(order) == len(channels):  # one message per channel: one entry per group
            parts[1::2] = entries.view(_INDEX_ENTRY_BYTES).tolist()
        else:
            entry_raw, ends = entries.tobytes(), (_INDEX_ENTRY.itemsize * np.cumsum(counts)).tolist()
            parts[1::2] = [entry_raw[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]
        record_starts = np.concatenate(([0], np.cumsum(_INDEX_HEAD.itemsize + _INDEX_ENTRY.itemsize * counts)[:-1]))
        table = np.empty(len(order), _OFFSET_ENTRY)
        table["channel"] = order
        table["offset"] = index_start + record_starts
        return b"".join(parts), table.tobytes()

    # -- statistics --------------------------------------------------------------------

    def _count_messages(self, channel_ids: npt.NDArray[np.uint16], log_times: U64) -> None:
        lo, hi = int(log_times.min()), int(log_times.max())
        self._start_time = lo if self._message_count == 0 else min(self._start_time, lo)
        self._end_time = max(self._end_time, hi)
        self._message_count += len(channel_ids)
        batch = np.bincount(channel_ids, minlength=len(self._counts))
        new = (batch > 0) & (self._counts == 0)
        if new.any():  # channels with their first message: in the order of that message
            ids, first = np.unique(channel_ids, return_index=True)
            is_new = new[ids]
            self._count_order.extend(ids[is_new][np.argsort(first[is_new])].tolist())
        self._counts += batch

    def _statistics(self) -> Statistics:
        return Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts={c: int(self._counts[c]) for c in self._count_order},
            chunk_count=self._chunk_count,
            message_count=self._message_count,
            message_end_time=self._end_time,
            message_start_time=self._start_time,
            metadata_count=self._metadata_count,
            schema_count=len(self._schemas),
        )
