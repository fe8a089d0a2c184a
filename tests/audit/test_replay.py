"""Replay of a recorded live monitor through a fresh one reproduces its alerts exactly; differences are reported."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

from tests.audit.monitor_run import run_recorded_monitor
from utm.audit.replay import replay
from utm.audit.report import report_files
from utm.wire import keys
from utm.wire.tiles import tile_of


def test_replay_reproduces_the_live_alerts_exactly(tmp_path: Path) -> None:
    live, path = run_recorded_monitor(tmp_path)
    kinds = {a.kind for a in live}
    assert {"advisory", "violation", "clear"} <= kinds  # the scenario crosses the radius and leaves it
    result = replay([path])
    assert result.mode == "exact", result.notes
    assert result.ok, (result.missing, result.extra)
    assert result.recorded == result.replayed == result.matched == len(live)
    assert result.cycles == 120


def test_report_agrees_with_the_live_alerts(tmp_path: Path) -> None:
    live, path = run_recorded_monitor(tmp_path)
    r = report_files([path])
    pair = next(p for p in r.pairs if (p.ownship_id, p.obstacle_id) == ("a", "b"))
    mine = [a for a in live if (a.ownship_id, a.obstacle_id) == ("a", "b")]
    assert pair.alerts_by_kind == {k: sum(a.kind == k for a in mine) for k in {a.kind for a in mine}}
    assert pair.first_violation_ns == min(a.eval_time_ns for a in mine if a.kind == "violation")
    assert pair.min_e_o_alerted == min(a.e_o_norm for a in mine if a.e_o_norm is not None)
    # the re-evaluation sees every receive time, the monitor only its cycles: it can only find a smaller minimum
    assert pair.min_e_o is not None and pair.min_e_o <= pair.min_e_o_alerted + 1e-9
    assert pair.r_s_plus_r_o == 4.5 and pair.e_o_below_radius is True
    start = {a.kind: a.eval_time_ns for a in mine}
    assert pair.violation_s > 0 and pair.advisory_s > 0 and start


def test_a_tampered_recording_is_reported(tmp_path: Path) -> None:
    _, path = run_recorded_monitor(tmp_path)
    tampered = tmp_path / "tampered.mcap"
    dropped = _copy_without_first(path, tampered, "violation")
    result = replay([tampered])
    assert not result.ok
    assert [a.alert_id for a in result.extra] == [dropped]
    assert result.missing == []


def _copy_without_first(src: Path, dst: Path, kind: str) -> str:
    """Copy ``src`` leaving out its first alert of ``kind``; returns that alert's id."""
    removed = ""

    def keep(topic: str, data: bytes) -> str | None:
        nonlocal removed
        if not removed and "/alerts/" in topic and json.loads(data)["kind"] == kind:
            removed = json.loads(data)["alert_id"]
            return None
        return topic

    _with_topics(src, dst, keep)
    assert removed
    return removed


def _as_v1_topic(topic: str, data: bytes) -> str:
    """The topic a recording made with key space ``utm/v1`` had: no operator chunk."""
    parts = topic.split("/")
    assert parts[:2] == ["utm", "v2"], topic
    parts[1] = "v1"
    if parts[3] != "audit":
        del parts[4]  # the operator chunk
    return "/".join(parts)


def _as_tiled_topic(topic: str, data: bytes) -> str:
    """The topic a tiled deployment's state has (key space ``utm/v3``): the tile of the state's own position."""
    p = keys.parse_key(topic) if topic.startswith("utm/v2/") and "/audit/" not in topic else None
    if p is None or p.kind != "state":
        return topic
    doc = json.loads(data)
    return keys.state_key_v3(p.airspace, p.operator or "", tile_of(doc["lat"], doc["lon"]), p.ids[0] or "")


def _with_topics(path: Path, out: Path, topic_of: Callable[[str, bytes], str | None]) -> set[str]:
    """Copy the recording ``path`` to ``out``, each message on ``topic_of(topic, data)`` (``None``: left out).

    Returns the topics written.
    """
    with open(path, "rb") as f, open(out, "wb") as dst:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        w = Writer(dst)
        w.start()
        schemas = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels: dict[str, int] = {}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for _, channel, message in reader.iter_messages(log_time_order=False):
            topic = topic_of(channel.topic, message.data)
            if topic is None:
                continue
            if topic not in channels:
                channels[topic] = w.register_channel(topic, channel.message_encoding, schemas.get(channel.schema_id, 0))
            w.add_message(channels[topic], message.log_time, message.data, message.publish_time, message.sequence)
        w.finish()
    return set(channels)


def test_a_recording_made_with_key_space_v1_is_still_read_and_replayed(tmp_path: Path) -> None:
    live, path = run_recorded_monitor(tmp_path)
    old = tmp_path / "v1.mcap"
    _with_topics(path, old, _as_v1_topic)
    with open(old, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        assert {c.topic.split("/")[1] for c in summary.channels.values()} == {"v1"}
    result = replay([old])
    assert result.mode == "exact", result.notes
    assert result.ok, (result.missing, result.extra)
    assert result.recorded == result.replayed == result.matched == len(live)

    def pair_of(file: Path) -> dict[str, int]:
        pair = next(p for p in report_files([file]).pairs if (p.ownship_id, p.obstacle_id) == ("a", "b"))
        return dict(pair.alerts_by_kind)

    assert pair_of(old) == pair_of(path) != {}


def test_a_recording_of_tiled_inputs_is_read_and_replayed_exactly(tmp_path: Path) -> None:
    """The same monitor run with its states on ``utm/v3`` topics: exact replay and report as on ``v2``."""
    live, path = run_recorded_monitor(tmp_path)
    tiled = tmp_path / "v3.mcap"
    topics = _with_topics(path, tiled, _as_tiled_topic)
    assert {t.split("/")[1] for t in topics if "/state/" in t} == {"v3"}
    result = replay([tiled])
    assert result.mode == "exact", result.notes
    assert result.ok and result.recorded == result.replayed == result.matched == len(live), result
    assert report_files([tiled]).to_dict()["pairs"] == report_files([path]).to_dict()["pairs"]
