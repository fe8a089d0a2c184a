"""Replay on the page: ``GET /v1/recordings`` and ``WS /v1/replay`` over a real recording of the paper's case C."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pytest
from starlette.websockets import WebSocketDisconnect

from tests.audit.paper_cases import record_paper_case
from tests.web.conftest import of_type, receive_until, started
from utm.web.protocol import decode_header
from utm.wire import Alert

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Alert]]:
    """Case C flown by sim_agents under the real monitor service, recorded with the monitor tap (14 s)."""
    alerts, path, _ = record_paper_case(tmp_path_factory.mktemp("rec"), "paper_one_obstacle", "C", duration_s=14.0)
    return path, alerts


def _closed(messages: list[Any]) -> bool:
    return isinstance(messages[-1], dict) and messages[-1].get("type") == "closed"


def test_recordings_list_needs_a_read_all_key(tmp_path: Path, recording: tuple[Path, list[Alert]]) -> None:
    path, _ = recording
    (tmp_path / "recordings").mkdir()
    shutil.copy(path, tmp_path / "recordings" / path.name)
    (tmp_path / "recordings" / "cut.mcap").write_bytes(path.read_bytes()[:5000])
    with started(tmp_path, with_monitor=False) as page:
        assert page.client.get("/v1/recordings").status_code == 401
        assert page.client.get("/v1/recordings", headers={"Authorization": "Bearer utm_nope"}).status_code == 401
        for role in ("operator_a", "operator_b"):
            r = page.client.get("/v1/recordings", headers=page.auth(role))
            assert r.status_code == 403 and r.headers["content-type"] == "application/problem+json"
        for role in ("admin", "authority", "auditor"):
            r = page.client.get("/v1/recordings", headers=page.auth(role))
            assert r.status_code == 200, r.text
        items = {i["name"]: i for i in r.json()}
    good = items[f"recordings/{path.name}"]
    assert good["finished"] and good["airspace"] == "paper" and good["messages"] > 1000
    assert not items["recordings/cut.mcap"]["finished"] and "recover" in items["recordings/cut.mcap"]["detail"]


def test_replay_streams_tracks_conflicts_and_the_recorded_alerts(
    tmp_path: Path, recording: tuple[Path, list[Alert]]
) -> None:
    path, live_alerts = recording
    shutil.copy(path, tmp_path / path.name)
    with (
        started(tmp_path, with_monitor=False) as page,
        page.client.websocket_connect(f"/v1/replay?recording={path.name}&speed=20") as ws,
    ):
        ws.send_json({"type": "auth", "key": page.secrets["auditor"]})
        got = receive_until(ws, _closed, max_messages=2000)
    hello = got[0]
    assert hello["type"] == "hello" and hello["source"]["kind"] == "replay" and hello["source"]["exact_cycles"]
    assert sorted(of_type(got, "ids")[0]["ids"]) == ["obstacle", "uav"]
    frames = [decode_header(m) for m in got if isinstance(m, bytes)]
    assert len(frames) >= 5 and all(f["flags"] == 1 for f in frames)  # marked as replay
    assert frames[0]["n"] == 0 and all(f["n"] == 2 for f in frames[1:])  # nothing received at the very start
    assert [f["seq"] for f in frames] == list(range(len(frames)))
    replayed = [a for m in of_type(got, "alerts") for a in m["items"]]
    assert [a["alert_id"] for a in replayed] == [a.alert_id for a in live_alerts]  # what the service decided
    kinds = {c[2] for s in of_type(got, "status") for c in s["conflicts"]}
    assert "violation" in kinds  # the fresh engine reaches the recorded conflict
    assert of_type(got, "end") and got[-1]["code"] == 1000


@pytest.mark.parametrize(
    ("role", "name", "code"),
    [
        ("operator_a", "REC", 4403),
        ("auditor", "missing.mcap", 4404),
        ("auditor", "../outside.mcap", 4404),
        ("auditor", "utm.sqlite3", 4404),
        ("auditor", "cut.mcap", 4400),
        (None, "REC", 4401),
    ],
)
def test_replay_refusals(
    tmp_path: Path, recording: tuple[Path, list[Alert]], role: str | None, name: str, code: int
) -> None:
    path, _ = recording
    shutil.copy(path, tmp_path / path.name)
    shutil.copy(path, tmp_path.parent / "outside.mcap")
    (tmp_path / "cut.mcap").write_bytes(path.read_bytes()[:5000])  # no summary: not replayable as is
    url = f"/v1/replay?recording={name.replace('REC', path.name)}"
    with started(tmp_path, with_monitor=False) as page, page.client.websocket_connect(url) as ws:
        ws.send_json({"type": "auth", "key": page.secrets[role] if role else "utm_wrong"})
        got = receive_until(ws, _closed)
    assert got[-1]["code"] == code and not any(isinstance(m, bytes) for m in got)


def test_replay_speed_is_bounded(tmp_path: Path, recording: tuple[Path, list[Alert]]) -> None:
    path, _ = recording
    shutil.copy(path, tmp_path / path.name)
    with (
        started(tmp_path, with_monitor=False) as page,
        pytest.raises(WebSocketDisconnect),
        page.client.websocket_connect(f"/v1/replay?recording={path.name}&speed=1000") as ws,
    ):
        ws.receive()
