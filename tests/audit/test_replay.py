"""Replay of a recorded live monitor through a fresh one reproduces its alerts exactly; differences are reported."""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

from tests.audit.monitor_run import run_recorded_monitor
from utm.audit.replay import replay
from utm.audit.report import report_files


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
    import json

    removed = ""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        w = Writer(out)
        w.start()
        schemas = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {
            cid: w.register_channel(c.topic, c.message_encoding, schemas.get(c.schema_id, 0))
            for cid, c in summary.channels.items()
        }
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for _, channel, message in reader.iter_messages(log_time_order=False):
            if not removed and "/alerts/" in channel.topic and json.loads(message.data)["kind"] == kind:
                removed = json.loads(message.data)["alert_id"]
                continue
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
        w.finish()
    assert removed
    return removed


def _as_v1_topic(topic: str) -> str:
    """The topic a recording made with key space ``utm/v1`` had: no operator chunk."""
    parts = topic.split("/")
    assert parts[:2] == ["utm", "v2"], topic
    parts[1] = "v1"
    if parts[3] != "audit":
        del parts[4]  # the operator chunk
    return "/".join(parts)


def test_a_recording_made_with_key_space_v1_is_still_read_and_replayed(tmp_path: Path) -> None:
    live, path = run_recorded_monitor(tmp_path)
    old = tmp_path / "v1.mcap"
    with open(path, "rb") as f, open(old, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        w = Writer(out)
        w.start()
        schemas = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {
            cid: w.register_channel(_as_v1_topic(c.topic), c.message_encoding, schemas.get(c.schema_id, 0))
            for cid, c in summary.channels.items()
        }
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for _, channel, message in reader.iter_messages(log_time_order=False):
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
        w.finish()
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
