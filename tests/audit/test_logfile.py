"""One MCAP file written to memory and read back with the ``mcap`` readers."""

from __future__ import annotations

import io
import itertools
import json
import types
from pathlib import Path

import jsonschema
import msgspec
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader

from tests.audit.conftest import AIRSPACE, FRAME, T0, alert, state, write_states
from utm.audit import LogFile, foxglove
from utm.audit import logfile as logfile_module
from utm.audit.channels import SCHEMA_FILE_OF_KIND
from utm.audit.foxglove import RadiusBook, SceneBuilder
from utm.audit.records import CertificateEvent
from utm.core import FORMULA2_NAME, FORMULA2_VERSION, FORMULA_NAME, FORMULA_VERSION
from utm.wire import encode, keys

SCHEMAS_DIR = Path(__file__).resolve().parents[2] / "schemas"


def _finish(buf: io.BytesIO, log: LogFile) -> io.BytesIO:
    log.finish()
    buf.seek(0)
    return buf


def test_round_trip_keeps_raw_bytes_and_both_times(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    payload = b'{"vehicle_id":"a", "seq":1}  '  # not canonical JSON: must come back byte for byte
    topic = keys.state_key(AIRSPACE, "op", "a")
    log.write(topic, payload, T0 + 7, T0 + 3)
    reader = make_reader(_finish(buf, log))
    [(schema, channel, message)] = [m for m in reader.iter_messages() if m[1].topic == topic]
    assert message.data == payload
    assert (message.log_time, message.publish_time) == (T0 + 7, T0 + 3)
    assert channel.message_encoding == "json"
    assert schema is not None and schema.encoding == "jsonschema" and schema.name == "utm.v1.VehicleState"


def test_every_channel_registers_the_checked_in_schema_file(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    write_states(log, 3)
    log.write(keys.alert_key(AIRSPACE, "op", "a", "b"), encode(alert("advisory", T0, 5.0, 4.0)), T0, T0)
    event = CertificateEvent("issued", "cert-1", "a", "b", r_s=3.0, r_s_plus_r_o=4.0, at_ns=T0, r_m=1.0)
    log.write_certificate(event, T0)
    summary = make_reader(_finish(buf, log)).get_summary()
    assert summary is not None
    kinds = {
        "state/op/a": "state",
        "alerts/op/a/b": "alerts",
        "audit/certificates": "audit/certificates",
        "audit/scene": "audit/scene",
    }
    topics = {c.topic: c for c in summary.channels.values()}
    for suffix, kind in kinds.items():
        channel = topics[f"utm/v2/{AIRSPACE}/{suffix}"]
        schema = summary.schemas[channel.schema_id]
        on_disk = (SCHEMAS_DIR / SCHEMA_FILE_OF_KIND[kind]).read_bytes()
        assert schema.data == on_disk, f"{suffix}: registered schema differs from schemas/{SCHEMA_FILE_OF_KIND[kind]}"
        jsonschema.Draft202012Validator.check_schema(json.loads(schema.data))


def test_messages_validate_against_their_registered_schema(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    write_states(log, 5)
    log.write(keys.alert_key(AIRSPACE, "op", "a", "b"), encode(alert("violation", T0, 3.0, 4.0)), T0, T0)
    checked = 0
    for schema, channel, message in make_reader(_finish(buf, log)).iter_messages():
        assert schema is not None, channel.topic
        jsonschema.validate(json.loads(message.data), json.loads(schema.data))
        checked += 1
    assert checked > 10


def test_metadata_records_service_airspace_formula_and_registry(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    write_states(log, 2)
    meta = {m.name: m.metadata for m in make_reader(_finish(buf, log)).iter_metadata()}
    rec = meta["utm.recording"]
    assert rec["airspace"] == AIRSPACE
    assert json.loads(rec["enu_origin"]) == {"lat0": 47.4, "lon0": 8.5, "alt0": 400.0}
    assert (rec["formula_name"], rec["formula_version"]) == (FORMULA2_NAME, FORMULA2_VERSION)
    assert json.loads(rec["formulas"]) == {FORMULA_NAME: FORMULA_VERSION, FORMULA2_NAME: FORMULA2_VERSION}
    assert rec["service_version"]
    reg = meta["utm.registry"]
    assert json.loads(reg["vehicles"]) == [{"id": "a", "r_m": 1.0}]
    assert json.loads(reg["certificates"]) == [{"id": "cert-1"}]
    assert meta["utm.recording_end"]["written"] == str(log.written)


def test_time_range_read_uses_the_chunk_index(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    write_states(log, 400)  # 40 s of two vehicles, many 4 KiB chunks
    reader = make_reader(_finish(buf, log))
    summary = reader.get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 10
    start, end = T0 + 10_000_000_000, T0 + 12_000_000_000
    got = [
        m
        for _, c, m in reader.iter_messages(
            topics=[keys.state_key(AIRSPACE, "op", "a")], starting_at=start, ending_before=end
        )
    ]
    assert [m.log_time for m in got] == [T0 + i * 100_000_000 + 5_000_000 for i in range(100, 120)]
    touching = [c for c in summary.chunk_indexes if c.message_end_time >= start and c.message_start_time < end]
    assert len(touching) < len(summary.chunk_indexes) / 5


def test_topic_outside_the_key_space_is_kept_raw_without_schema(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    log.write(f"utm/v2/{AIRSPACE}/bogus/x", b"\x00\xff", T0, T0)
    [(schema, channel, message)] = list(make_reader(_finish(buf, log)).iter_messages())
    assert schema is None and channel.schema_id == 0
    assert channel.message_encoding == "application/octet-stream" and message.data == b"\x00\xff"


def test_scene_has_a_safety_sphere_per_certified_vehicle_at_bounded_rate(
    memory_log: tuple[io.BytesIO, LogFile], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The scene also stretches its interval when rendering costs more than 1 % of the writer thread's CPU
    # (SceneBuilder.schedule); on a loaded machine that cut this count to 8. The rate by log time is what is
    # tested here, so rendering is made to cost nothing.
    monkeypatch.setattr(logfile_module, "time", types.SimpleNamespace(thread_time_ns=lambda: 0))
    buf, log = memory_log
    log.write_certificate(CertificateEvent("issued", "c1", "a", "b", r_s=3.0, r_s_plus_r_o=4.0, at_ns=T0, r_m=0.5), T0)
    write_states(log, 50, period_ns=20_000_000)  # 50 Hz of broadcasts for 1 s
    scenes = [
        (m.log_time, json.loads(m.data))
        for _, c, m in make_reader(_finish(buf, log)).iter_messages(topics=[f"utm/v2/{AIRSPACE}/audit/scene"])
    ]
    assert 9 <= len(scenes) <= 11  # 10 Hz, not 50 Hz
    assert all(b - a >= 100_000_000 for (a, _), (b, _) in itertools.pairwise(scenes))
    entities = {e["id"]: e for e in scenes[-1][1]["entities"]}
    assert set(entities) == {"a", "b"}
    a_sizes = sorted(s["size"]["x"] for s in entities["a"]["spheres"])
    assert a_sizes == [1.0, 6.0]  # body 2 r_m, safety 2 r_s
    assert entities["a"]["frame_id"] == "enu"
    assert len(entities["b"]["spheres"]) == 1  # no certificate as ownship: one uncertified marker
    pos = entities["b"]["spheres"][0]["pose"]["position"]
    # a's broadcast of tick k triggers the scene, before b's of the same tick is written: b shows tick k - 1
    k = (scenes[-1][0] - T0 - 5_000_000) // 20_000_000
    assert abs(pos["x"] - (10.0 + (k - 1) * 0.1)) < 1e-3 and abs(pos["z"] - 20.0) < 1e-3


def test_non_seeking_reader_reads_a_finished_file_front_to_back(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    write_states(log, 20)
    data = _finish(buf, log).getvalue()
    n = sum(1 for _ in NonSeekingReader(io.BytesIO(data)).iter_messages())
    assert n == log.written


def test_certificate_event_round_trips_as_its_type(memory_log: tuple[io.BytesIO, LogFile]) -> None:
    buf, log = memory_log
    ev = CertificateEvent("revoked", "c9", "a", "b", 3.0, 4.0, T0, reason="operator request", inputs={"T_s": 0.1})
    log.write_certificate(ev, T0 + 1)
    [(_, _, m)] = list(make_reader(_finish(buf, log)).iter_messages(topics=[f"utm/v2/{AIRSPACE}/audit/certificates"]))
    assert msgspec.json.decode(m.data, type=CertificateEvent) == ev


def test_scene_shows_each_vehicles_last_state_across_folds_and_keeps_no_untracked_payload(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Batches are folded into the latest payloads every _FOLD messages and at render: the last one wins."""
    monkeypatch.setattr(foxglove, "_FOLD", 1500)
    scene = SceneBuilder(FRAME, RadiusBook())
    scene.track(1, "state")
    scene.track(2, "state")
    total = 3 * foxglove._FOLD + 7  # crosses the fold threshold three times, the rest folds at render
    per_batch = 700  # folds fall inside batches and between them
    sent = 0
    while sent < total:
        n = min(per_batch, total - sent)
        ids = np.array([1 + (sent + i) % 2 if (sent + i) % 5 else 3 for i in range(n)], np.uint16)
        payloads = [
            encode(state("a" if c == 1 else "b", sent + i, T0 + sent + i, east_m=float(sent + i)))
            if c != 3
            else b"not a state"
            for i, c in enumerate(ids.tolist())
        ]
        scene.observe(ids, payloads)
        sent += n
    last = {c: max(i for i in range(total) if (1 + i % 2 if i % 5 else 3) == c) for c in (1, 2)}
    entities = {e["id"]: e for e in json.loads(scene.render(T0 + total))["entities"]}
    assert set(entities) == {"a", "b"}  # channel 3 is not tracked: its payloads are not shown (nor kept)
    for channel, vid in ((1, "a"), (2, "b")):
        x = entities[vid]["spheres"][0]["pose"]["position"]["x"]
        assert abs(x - last[channel]) < 1e-3


def test_scene_entities_outlive_a_stretched_scene_period() -> None:
    """A fleet whose scene costs 50 ms of CPU gets one scene every 5 s (1 % duty): entities must last past it."""
    scene = SceneBuilder(FRAME, RadiusBook())
    scene.track(1, "state")
    scene.observe(np.array([1], np.uint16), [encode(state("a", 0, T0))])
    first = json.loads(scene.render(T0))["entities"][0]["lifetime"]
    assert first == {"sec": 1, "nsec": 0}  # 10 periods of 100 ms
    scene.schedule(T0, spent_ns=50_000_000)
    assert not scene.due(T0 + 4_999_999_999) and scene.due(T0 + 5_000_000_000)
    later = json.loads(scene.render(T0 + 5_000_000_000))["entities"][0]["lifetime"]
    assert later["sec"] + later["nsec"] / 1e9 >= 2 * 5.0  # lasts well past the next scene
