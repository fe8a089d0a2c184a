"""BatchWriter writes the same bytes as mcap.writer.Writer for the same calls, and readers accept them."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from utm.audit.mcapbatch import BatchWriter

Message = tuple[int, int, int, int, bytes]  # channel index (0-based among registered), log, publish, sequence, data

_u64 = st.integers(0, 2**64 - 1)
_message = st.tuples(st.integers(0, 7), _u64, _u64, st.integers(0, 2**32 - 1), st.binary(max_size=300))
_step = st.one_of(
    st.tuples(st.just("channel"), st.text(max_size=12), st.booleans()),
    st.tuples(st.just("metadata"), st.text(max_size=8), st.dictionaries(st.text(max_size=5), st.text(max_size=20))),
    st.tuples(st.just("messages"), st.lists(_message, max_size=60)),
    st.tuples(
        st.just("flush"),
    ),
)


def _write_both(steps: list[tuple], chunk_size: int) -> tuple[bytes, bytes]:
    ref_out, out = io.BytesIO(), io.BytesIO()
    ref = Writer(ref_out, chunk_size=chunk_size, compression=CompressionType.ZSTD, index_types=IndexType.ALL)
    new = BatchWriter(out, chunk_size=chunk_size)
    ref.start(profile="p", library="lib")
    new.start(profile="p", library="lib")
    assert ref.register_schema("s", "jsonschema", b"{}") == new.register_schema("s", "jsonschema", b"{}")
    channels: list[int] = []
    for step in steps:
        if step[0] == "channel":
            _, topic, with_schema = step
            sid = 1 if with_schema else 0
            a = ref.register_channel(f"t/{len(channels)}/{topic}", "json", sid, {"k": topic})
            b = new.register_channel(f"t/{len(channels)}/{topic}", "json", sid, {"k": topic})
            assert a == b
            channels.append(a)
        elif step[0] == "metadata":
            ref.add_metadata(step[1], step[2])
            new.add_metadata(step[1], step[2])
        elif step[0] == "messages":
            batch = [m for m in step[1] if m[0] < len(channels)]
            for c, log, pub, seq, data in batch:
                ref.add_message(channels[c], log, data, pub, seq)
            new.add_messages(
                np.array([channels[m[0]] for m in batch], np.uint16),
                np.array([m[1] for m in batch], np.uint64),
                np.array([m[2] for m in batch], np.uint64),
                np.array([m[3] for m in batch], np.uint32),
                [m[4] for m in batch],
            )
        else:
            ref.flush()  # type: ignore[no-untyped-call]
            new.flush()
    ref.finish()  # type: ignore[no-untyped-call]
    new.finish()
    return ref_out.getvalue(), out.getvalue()


@settings(max_examples=150, deadline=None)
@given(steps=st.lists(_step, max_size=25), chunk_size=st.sampled_from([1, 64, 300, 1024, 1 << 20]))
def test_same_bytes_as_the_mcap_package_writer(steps: list[tuple], chunk_size: int) -> None:
    ref, new = _write_both(steps, chunk_size)
    assert new == ref


def test_a_large_batch_across_many_chunks_reads_back_in_order() -> None:
    rng = np.random.default_rng(7)
    n = 20_000
    steps: list[tuple] = [("channel", f"c{i}", True) for i in range(8)]
    msgs = [
        (int(rng.integers(0, 8)), 10**18 + i, 10**18 + i - 5, i, rng.bytes(int(rng.integers(0, 200)))) for i in range(n)
    ]
    steps.append(("messages", msgs))
    ref, new = _write_both(steps, 4096)
    assert new == ref
    reader = make_reader(io.BytesIO(new))
    stats = reader.get_summary().statistics  # type: ignore[union-attr]
    assert stats is not None and stats.message_count == n and stats.chunk_count > 100
    got = [(m.log_time, m.data) for _, _, m in reader.iter_messages(log_time_order=True)]
    assert got == [(m[1], m[4]) for m in msgs]


def test_bad_calls_are_refused_and_write_nothing() -> None:
    out = io.BytesIO()
    w = BatchWriter(out)
    w.start()
    w.register_channel("a", "json", 0)
    before = out.getvalue()
    with pytest.raises(ValueError, match="unknown channel"):
        w.add_message(2, 1, b"x", 1)
    with pytest.raises(ValueError, match="same length"):
        w.add_messages(
            np.array([1, 1], np.uint16),
            np.array([1], np.uint64),
            np.array([1], np.uint64),
            np.array([0], np.uint32),
            [b""],
        )
    w.flush()
    assert out.getvalue() == before
