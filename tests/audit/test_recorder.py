"""The threaded recorder on real files: nothing lost at rest, drops counted, rotation, stop."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.audit.conftest import AIRSPACE, FRAME, T0, state
from tests.scrape import sample, types
from utm.audit import Recorder, RecorderConfig
from utm.audit.records import CertificateEvent
from utm.errors import DomainError
from utm.wire import Rejection, encode, keys


def _messages(path: Path, topic_part: str = "/state/") -> list[tuple[str, bytes, int, int]]:
    with open(path, "rb") as f:
        return [
            (c.topic, m.data, m.log_time, m.publish_time)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
            if topic_part in c.topic
        ]


def _meta(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def _feed(rec: Recorder, n: int, vehicles: int = 5) -> list[tuple[str, bytes, int, int]]:
    sent = []
    for i in range(n):
        vid = f"v{i % vehicles}"
        s = state(vid, i // vehicles, T0 + i * 1_000_000)
        item = (keys.state_key(AIRSPACE, "op", vid), encode(s), T0 + i * 1_000_000 + 2_000_000, s.send_time_ns)
        assert rec.record(*item)
        sent.append(item)
    return sent


def test_everything_recorded_in_order_with_no_drops(tmp_path: Path) -> None:
    rec = Recorder(RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE, frame=FRAME, flush_interval_s=0.05))
    with rec:
        sent = _feed(rec, 1500)
    stats = rec.stats()
    assert (stats.written, stats.dropped, stats.queued, stats.failed) == (1500, 0, 0, None)
    [path] = stats.files
    assert sorted(_messages(path), key=lambda m: m[2]) == sent
    assert _meta(path)["utm.recording_end"]["dropped_total"] == "0"


def _held_writer(tmp_path: Path, queue_max: int) -> tuple[Recorder, Callable[[], None]]:
    """A started recorder whose writer thread is held inside its heartbeat (it reads the clock there).

    Returns the recorder and the function that lets the writer go on.
    """
    hold, inside, blocking = threading.Event(), threading.Event(), threading.Event()

    def clock() -> int:
        if blocking.is_set() and threading.current_thread().name == "utm-audit-writer":
            inside.set()
            hold.wait(10)
        return time.time_ns()

    def release() -> None:
        blocking.clear()
        hold.set()

    cfg = RecorderConfig(
        out_dir=tmp_path, airspace=AIRSPACE, flush_interval_s=0.01, queue_max=queue_max, scene_rate_hz=0
    )
    rec = Recorder(cfg, clock_ns=clock)
    rec.start()
    blocking.set()
    assert inside.wait(5)
    return rec, release


def test_full_queue_drops_and_counts_without_blocking(tmp_path: Path) -> None:
    rec, release = _held_writer(tmp_path, queue_max=10)  # producers push while the writer is held
    t = time.perf_counter()
    accepted = [rec.record(keys.state_key(AIRSPACE, "op", "a"), b"{}", T0 + i, T0 + i) for i in range(100)]
    assert time.perf_counter() - t < 0.5  # never waited for the writer
    assert accepted == [True] * 10 + [False] * 90
    release()
    stats = rec.stop()
    assert (stats.written, stats.dropped) == (10, 90)
    [path] = stats.files
    assert len(_messages(path)) == 10
    assert _meta(path)["utm.recording_end"]["dropped_total"] == "90"
    heartbeats = [json.loads(m[1]) for m in _messages(path, "/audit/recorder")]
    assert heartbeats[-1]["dropped"] == 90


def test_record_after_stop_is_a_counted_drop(tmp_path: Path) -> None:
    rec = Recorder(RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE))
    rec.start()
    rec.stop()
    assert rec.record(keys.state_key(AIRSPACE, "op", "a"), b"{}", T0, T0) is False
    assert rec.stats().dropped == 1


def test_rotation_by_size_chains_files_and_loses_nothing(tmp_path: Path) -> None:
    cfg = RecorderConfig(
        out_dir=tmp_path,
        airspace=AIRSPACE,
        flush_interval_s=0.02,
        chunk_size=4096,
        rotate_bytes=10_000,
        scene_rate_hz=0,
    )
    snapshots = []
    with Recorder(cfg, snapshot=lambda: snapshots.append(1) or {"vehicles": [{"id": "v0"}]}) as rec:
        sent = []
        for _ in range(10):
            sent += _feed(rec, 150)
            time.sleep(0.03)
    files = rec.stats().files
    assert len(files) >= 3 and len(snapshots) == len(files)
    got = [m for f in files for m in _messages(f)]
    assert sorted(got, key=lambda m: m[2]) == sorted(sent, key=lambda m: m[2])
    metas = [_meta(f) for f in files]
    for i, meta in enumerate(metas):
        assert meta["utm.recording"]["file_index"] == str(i)
        assert json.loads(meta["utm.registry"]["vehicles"]) == [{"id": "v0"}]
        assert meta["utm.recording"]["previous_file"] == ("" if i == 0 else files[i - 1].name)
        assert meta["utm.recording_end"]["next_file"] == ("" if i == len(files) - 1 else files[i + 1].name)


def test_rotation_by_time(tmp_path: Path) -> None:
    cfg = RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE, flush_interval_s=0.02, rotate_interval_s=0.1)
    with Recorder(cfg) as rec:
        for _ in range(5):
            _feed(rec, 10)
            time.sleep(0.06)
    assert len(rec.stats().files) >= 2


def test_certificates_in_force_carry_into_the_next_file_without_a_registry(tmp_path: Path) -> None:
    cfg = RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE, flush_interval_s=0.02, rotate_interval_s=0.05)
    with Recorder(cfg) as rec:
        rec.record_certificate(CertificateEvent("issued", "c1", "a", "b", 3.0, 4.0, T0))
        rec.record_certificate(CertificateEvent("issued", "c2", "b", "a", 3.0, 4.0, T0))
        rec.record_certificate(CertificateEvent("revoked", "c2", "b", "a", 3.0, 4.0, T0 + 1))
        time.sleep(0.2)
    last = rec.stats().files[-1]
    certs = json.loads(_meta(last)["utm.registry"]["certificates"])
    assert [c["certificate_id"] for c in certs] == ["c1"]


def test_rejections_are_recorded_with_what_and_why(tmp_path: Path) -> None:
    with Recorder(RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE)) as rec:
        rej = Rejection(
            key=keys.state_key(AIRSPACE, "op", "a"),
            reason_kind="malformed",
            detail="truncated",
            received_at_ns=T0,
            payload_size=7,
        )
        rec.record_rejection(rej, T0 + 1)
    [(_topic, data, log_ns, pub_ns)] = _messages(rec.stats().files[0], "/audit/rejections")
    assert json.loads(data)["reason_kind"] == "malformed" and (log_ns, pub_ns) == (T0 + 1, T0)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("airspace", {"airspace": "a/b"}),
        ("flush_interval_s", {"flush_interval_s": 0.0}),
        ("rotate_bytes", {"rotate_bytes": 10}),
        ("queue_max", {"queue_max": 0}),
    ],
)
def test_bad_configuration_is_refused_by_name(tmp_path: Path, field: str, kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {"out_dir": tmp_path, "airspace": AIRSPACE, **kwargs}
    with pytest.raises(DomainError) as err:
        RecorderConfig(**args)  # type: ignore[arg-type]
    assert err.value.field == field
    assert list(tmp_path.iterdir()) == []


def test_a_failing_disk_stops_recording_but_never_the_producer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from utm.audit.logfile import LogFile

    rec = Recorder(RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE, scene_rate_hz=0))
    rec.start()

    def disk_full(self: LogFile, *args: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(LogFile, "write", disk_full)
    rec.record(keys.state_key(AIRSPACE, "op", "a"), b"{}", T0, T0)
    deadline = time.monotonic() + 5
    while rec.stats().failed is None and time.monotonic() < deadline:
        time.sleep(0.01)
    stats = rec.stats()
    assert stats.failed is not None and "No space left" in stats.failed
    t = time.perf_counter()
    assert not any(rec.record(keys.state_key(AIRSPACE, "op", "a"), b"{}", T0, T0) for _ in range(1000))
    assert time.perf_counter() - t < 0.5
    assert rec.stats().dropped == 1000
    text = rec.metrics_text()
    assert sample(text, "utm_audit_failed") == 1 and sample(text, "utm_audit_dropped_total") == 1000
    rec.stop()


def test_metrics_text_counts(tmp_path: Path) -> None:
    with Recorder(RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE)) as rec:
        _feed(rec, 10)
    text = rec.metrics_text()
    assert sample(text, "utm_audit_written_total") == 10 and sample(text, "utm_audit_dropped_total") == 0
    assert types(text) == {
        "utm_audit_written": "counter",
        "utm_audit_dropped": "counter",
        "utm_audit_queued": "gauge",
        "utm_audit_files": "counter",
        "utm_audit_failed": "gauge",
    }


def test_received_batches_and_single_messages_keep_queue_order(tmp_path: Path) -> None:
    from utm.transport import Received

    rec = Recorder(RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE, frame=FRAME, flush_interval_s=0.05))
    expected: list[tuple[str, bytes, int, int]] = []
    with rec:
        for cycle in range(20):
            rows, send = [], []
            for v in range(7):
                s = state(f"v{v}", cycle, T0 + cycle * 100_000_000 + v)
                rows.append(
                    Received(keys.state_key(AIRSPACE, "op", s.vehicle_id), encode(s), s.send_time_ns + 3_000_000)
                )
                send.append(None if v == 3 else s.send_time_ns)  # None: the writer reads it from the payload
            assert rec.record_received(rows, send) == 7
            expected += [
                (k, p, r, rows_s)
                for (k, p, r, _), rows_s in zip(rows, [T0 + cycle * 100_000_000 + v for v in range(7)], strict=True)
            ]
            marker = (
                keys.state_key(AIRSPACE, "op", "solo"),
                encode(state("solo", cycle, T0 + cycle)),
                T0 + cycle + 1,
                T0 + cycle,
            )
            assert rec.record(*marker)
            expected.append(marker)
    stats = rec.stats()
    assert (stats.written, stats.dropped, stats.queued, stats.failed) == (160, 0, 0, None)
    [path] = stats.files
    assert _messages(path) == expected  # file order is queue order
    with open(path, "rb") as f:
        seqs: dict[str, list[int]] = {}
        for _, c, m in make_reader(f).iter_messages(log_time_order=False):
            seqs.setdefault(c.topic, []).append(m.sequence)
    assert all(s == list(range(1, len(s) + 1)) for s in seqs.values())  # per channel, from 1


def test_a_received_batch_that_does_not_fit_is_cut_and_the_rest_counted(tmp_path: Path) -> None:
    from utm.transport import Received

    rec, release = _held_writer(tmp_path, queue_max=10)
    rows = [Received(keys.state_key(AIRSPACE, "op", "a"), b"{}", T0 + i) for i in range(8)]
    assert rec.record_received(rows, [T0 + i for i in range(8)]) == 8
    assert rec.record(keys.state_key(AIRSPACE, "op", "b"), b"{}", T0, T0)
    assert rec.record_received(rows, [T0] * 8) == 1  # one place left
    assert rec.record(keys.state_key(AIRSPACE, "op", "b"), b"{}", T0, T0) is False
    assert rec.stats().queued == 10
    with pytest.raises(ValueError, match="one send time per sample"):
        rec.record_received(rows, [T0])
    release()
    stats = rec.stop()
    assert (stats.written, stats.dropped) == (10, 8)
    [path] = stats.files
    assert [m[2] for m in _messages(path, "/state/op/a")] == [T0 + i for i in range(8)] + [T0]


def test_what_a_source_holds_when_stop_is_called_is_written(tmp_path: Path) -> None:
    # The writer polls its sources, then is still writing when the monitor hands over its last
    # alert and stop() is called: that alert must still reach the file.
    handed_over: list[tuple[str, bytes, int, int | None]] = []
    armed, polled, go = threading.Event(), threading.Event(), threading.Event()

    def source() -> list[tuple[str, bytes, int, int | None]]:
        out = list(handed_over)
        handed_over.clear()
        if armed.is_set() and not polled.is_set():
            polled.set()
            go.wait(5)  # the writer thread is inside a drain, after its poll
        return out

    rec = Recorder(RecorderConfig(out_dir=tmp_path, airspace=AIRSPACE, scene_rate_hz=0, drain_interval_s=0.001))
    rec.add_source(source)
    rec.start()
    armed.set()
    assert polled.wait(5)
    handed_over.append((keys.alert_key(AIRSPACE, "op", "a", "b"), b"{}", T0, T0))  # the monitor's last output
    stopper = threading.Thread(target=rec.stop)
    stopper.start()
    time.sleep(0.05)  # stop() has set its flag and waits for the writer
    go.set()
    stopper.join(10)
    [path] = rec.stats().files
    assert len(_messages(path, "/alerts/")) == 1
