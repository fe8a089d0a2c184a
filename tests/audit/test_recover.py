"""Cut-off files become valid indexed files again; a killed recorder loses at most its flush interval."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import SeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from tests.audit.conftest import AIRSPACE, T0, write_states
from utm.audit import FileInfo, LogFile
from utm.audit.recover import recover
from utm.errors import DomainError

REPO = Path(__file__).resolve().parents[2]


def _recorded(tmp_path: Path, ticks: int = 300) -> tuple[Path, list[tuple[int, bytes]]]:
    buf = io.BytesIO()
    log = LogFile(buf, FileInfo(airspace=AIRSPACE, started_at_ns=T0), chunk_size=2048, scene_period_ns=None)
    write_states(log, ticks)
    log.finish()
    path = tmp_path / "full.mcap"
    path.write_bytes(buf.getvalue())
    buf.seek(0)
    return path, [(m.log_time, m.data) for _, _, m in make_reader(buf).iter_messages(log_time_order=False)]


def _chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset of each chunk, messages in it and all chunks before it), read front to back."""
    out, count = [], 0
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                count += sum(isinstance(r, Message) for r in breakup_chunk(record))
                out.append((f.tell(), count))
    return out


def test_a_complete_file_is_copied_whole(tmp_path: Path) -> None:
    path, messages = _recorded(tmp_path)
    result = recover(path, tmp_path / "copy.mcap")
    assert result.complete and result.messages == len(messages)
    with open(tmp_path / "copy.mcap", "rb") as f:
        reader = make_reader(f)
        assert [(m.log_time, m.data) for _, _, m in reader.iter_messages(log_time_order=False)] == messages
        names = [m.name for m in reader.iter_metadata()]
    assert names[:2] == ["utm.recording", "utm.registry"] and names[-1] == "utm.recovered"


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8, 0.97])
def test_cut_file_recovers_every_completed_chunk(tmp_path: Path, fraction: float) -> None:
    path, messages = _recorded(tmp_path)
    data = path.read_bytes()
    ends = _chunk_ends(path)
    cut_at = int(ends[-1][0] * fraction)  # inside the data section (the summary repeats the schemas: it is large)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at])
    with pytest.raises((McapError, ValueError)), open(cut, "rb") as f:  # a plain seeking reader cannot open it
        SeekingReader(f).get_summary()
    result = recover(cut, tmp_path / "fixed.mcap")
    whole = [n for end, n in ends if end <= cut_at]
    expected = whole[-1] if whole else 0
    assert not result.complete
    assert result.messages == expected
    with open(tmp_path / "fixed.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        got = [(m.log_time, m.data) for _, _, m in reader.iter_messages(log_time_order=False)]
    assert got == messages[:expected]
    assert result.last_log_time_ns == max(t for t, _ in got)


def test_garbage_is_refused_and_leaves_no_output(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(DomainError):
        recover(bad, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    path, _ = _recorded(tmp_path, ticks=5)
    (tmp_path / "out.mcap").write_bytes(b"keep me")
    with pytest.raises(DomainError):
        recover(path, tmp_path / "out.mcap")
    assert (tmp_path / "out.mcap").read_bytes() == b"keep me"
    with pytest.raises(DomainError):
        recover(path, path)


@pytest.mark.integration
def test_kill_9_mid_run_loses_at_most_the_flush_interval(tmp_path: Path) -> None:
    flush_s, rate_hz = 0.5, 500.0
    child = subprocess.Popen(
        [sys.executable, "-m", "tests.audit.record_child", str(tmp_path), str(flush_s), str(rate_hz), "20"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        time.sleep(2.3)
        killed_at = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
        if child.stdout is not None:
            child.stdout.close()
    [cut] = list(tmp_path.glob("*.mcap"))
    result = recover(cut, tmp_path / "recovered.mcap")
    assert not result.complete
    with open(tmp_path / "recovered.mcap", "rb") as f:
        reader = make_reader(f)
        seqs = [json.loads(m.data)["seq"] for _, c, m in reader.iter_messages() if "/state/" in c.topic]
    assert seqs == list(range(len(seqs)))  # a prefix: nothing missing before the last flush
    assert result.last_log_time_ns is not None
    lost_s = (killed_at - result.last_log_time_ns) / 1e9
    # The last fsync'd chunk ends at most one flush interval before the kill
    # (plus 0.5 s of scheduling slack on a shared 2-core machine).
    assert lost_s <= flush_s + 0.5, f"lost {lost_s:.3f} s of messages, flush interval {flush_s} s"
    assert len(seqs) >= 0.7 * rate_hz * (2.3 - flush_s)
