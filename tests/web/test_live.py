"""The live WebSocket: key as the first message, binary frames of every track, status, alerts, per-role views."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from tests.web.conftest import Page, of_type, receive_until, started
from utm.web.protocol import FLAG_OWN, HEADER, decode_header


def _frame_columns(data: bytes) -> dict[str, Any]:
    h = decode_header(data)
    n = h["n"]
    off = HEADER.size

    def take(dtype: str, count: int) -> np.ndarray:
        nonlocal off
        arr = np.frombuffer(data, dtype=dtype, count=count, offset=off)
        off += arr.nbytes
        return arr

    cols = {
        "rows": take("<u4", n),
        "pos": take("<f4", 3 * n).reshape(n, 3),
        "vel": take("<f4", 3 * n).reshape(n, 3),
        "radius": take("<f4", n),
        "r_s": take("<f4", n),
        "age": take("<f4", n),
        "flags": take("u1", n),
    }
    assert len(data) == off + (-n % 4), "frame length matches its header"
    return h | cols


def _connect(page: Page, role: str) -> Any:
    ws = page.client.websocket_connect("/v1/live")
    ws.__enter__()
    ws.send_json({"type": "auth", "key": page.secrets[role]})
    return ws


def _has_violation(messages: list[Any]) -> bool:
    return any(
        m.get("type") == "alerts" and any(a["kind"] == "violation" for a in m["items"])
        for m in messages
        if isinstance(m, dict)
    ) and any(isinstance(m, bytes) for m in messages)


@pytest.mark.parametrize(
    "first",
    [
        None,
        {"type": "auth", "key": "utm_not-a-key"},
        {"type": "auth"},
        {"type": "auth", "key": 12},
        {"type": "watch", "own": 0, "obs": 1},
        "not json",
    ],
)
def test_no_valid_key_no_data_4401(page: Page, first: object) -> None:
    with page.client.websocket_connect("/v1/live") as ws:
        if first is None:
            ws.send_text('{"type": "auth", "key": ""}')
        elif isinstance(first, str):
            ws.send_text(first)
        else:
            ws.send_json(first)
        got = receive_until(ws, lambda m: m[-1].get("type") == "closed" if isinstance(m[-1], dict) else False)
    assert got[0]["type"] == "error" and got[0]["error"] == "unauthenticated"
    assert got[-1]["code"] == 4401
    assert not any(isinstance(m, bytes) for m in got)
    assert page.monitor is not None and page.monitor.picture.viewers == 0


def test_cross_origin_page_is_refused(page: Page) -> None:
    headers = {"origin": "http://evil.example", "host": "testserver"}
    with pytest.raises(WebSocketDisconnect) as refused, page.client.websocket_connect("/v1/live", headers=headers):
        pass  # refused during the handshake: never accepted
    assert refused.value.code == 4403


def test_auditor_sees_tracks_radii_conflict_and_violation_alert(page: Page) -> None:
    ws = _connect(page, "auditor")
    try:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["role"] == "auditor" and hello["own"] is None
        assert hello["source"]["kind"] == "live" and hello["source"]["airspace"] == "web-test"
        page.fly({"uav-1": 0.0, "balloon-1": 12.0})
        got = receive_until(ws, _has_violation)
    finally:
        ws.__exit__(None, None, None)
    [ids] = of_type(got, "ids")
    assert ids["from"] == 0 and sorted(ids["ids"]) == ["balloon-1", "uav-1"]
    frame = _frame_columns(next(m for m in got if isinstance(m, bytes)))
    assert frame["n"] == 2 and frame["n_ids"] == 2 and frame["flags"].tolist().count(0) == 0
    row = {vid: k for k, vid in enumerate(ids["ids"])}
    by_row = {int(r): k for k, r in enumerate(frame["rows"])}
    uav, balloon = by_row[row["uav-1"]], by_row[row["balloon-1"]]
    assert frame["pos"][balloon, 0] == pytest.approx(12.0, abs=0.01)
    assert frame["radius"][uav] == 5.0 and frame["radius"][balloon] == 10.0
    assert frame["r_s"][uav] == pytest.approx(page.cert_r_s, abs=1e-3)  # the certificate's, case B with T_s = 0.1 s
    assert np.isnan(frame["r_s"][balloon])  # an obstacle is never an ownship
    assert not frame["flags"][uav] & FLAG_OWN
    status = of_type(got, "status")[-1]
    [[own, obs, kind, e, radius, r_s, cert, _since]] = status["conflicts"]
    assert (own, obs, kind) == (row["uav-1"], row["balloon-1"], "violation")
    assert e == pytest.approx(12.0, abs=0.01) and radius == pytest.approx(r_s + 10.0) and cert
    alert = next(a for m in of_type(got, "alerts") for a in m["items"] if a["kind"] == "violation")
    assert alert["certificate_id"] == cert and alert["e_o_norm"] < alert["radius"]


def test_watched_pair_gets_e_o_and_radius(page: Page) -> None:
    ws = _connect(page, "authority")
    try:
        ws.receive_json()
        page.fly({"uav-1": 0.0, "balloon-1": 80.0})
        got = receive_until(ws, lambda m: bool(of_type(m, "status")))
        ids = of_type(got, "ids")[0]["ids"]
        ws.send_json({"type": "watch", "own": ids.index("uav-1"), "obs": ids.index("balloon-1")})
        for k in range(1, 30):
            page.fly({"uav-1": 0.0, "balloon-1": 80.0 - k}, seq=k)
            got = receive_until(ws, lambda m: bool(of_type(m, "status")))
            watch = of_type(got, "status")[-1]["watch"]
            if watch is not None:
                break
    finally:
        ws.__exit__(None, None, None)
    assert watch["kind"] == "clear" and watch["e_o"] == pytest.approx(80.0 - k, abs=0.01)
    # the page's monitor judges with the fixed r_s + r_o (conftest), r_o = 10 m
    assert watch["radius"] == pytest.approx(page.cert_r_s + 10.0, abs=1e-3) and watch["certificate_id"]


def test_operator_sees_all_tracks_but_only_its_pairs(tmp_path: Path) -> None:
    with started(tmp_path) as page:
        views = {}
        for role in ("operator_a", "operator_b"):
            ws = _connect(page, role)
            try:
                views[role] = [ws.receive_json()]
                page.fly({"uav-1": 0.0, "balloon-1": 12.0})
                views[role] += receive_until(ws, lambda m: bool(of_type(m, "status")))
            finally:
                ws.__exit__(None, None, None)
    a, b = views["operator_a"], views["operator_b"]
    assert a[0]["own"] == ["balloon-1", "uav-1"] and b[0]["own"] == []
    fa = _frame_columns(next(m for m in a if isinstance(m, bytes)))
    fb = _frame_columns(next(m for m in b if isinstance(m, bytes)))
    assert fa["n"] == fb["n"] == 2
    assert all(f & FLAG_OWN for f in fa["flags"]) and not any(f & FLAG_OWN for f in fb["flags"])
    assert np.isfinite(fa["r_s"]).sum() == 1 and np.isnan(fb["r_s"]).all()  # radii only of its own pairs
    assert len(of_type(a, "status")[-1]["conflicts"]) == 1
    assert of_type(b, "status")[-1]["conflicts"] == []
    assert not [x for m in of_type(b, "alerts") for x in m["items"]]


def test_no_monitor_in_this_service_4503(tmp_path: Path) -> None:
    with started(tmp_path, with_monitor=False) as page, page.client.websocket_connect("/v1/live") as ws:
        ws.send_json({"type": "auth", "key": page.secrets["auditor"]})
        got = receive_until(ws, lambda m: isinstance(m[-1], dict) and m[-1].get("type") == "closed")
    assert got[-1]["code"] == 4503 and got[0]["error"] == "unavailable"


def test_viewer_detaches_on_disconnect(page: Page) -> None:
    assert page.monitor is not None
    ws = _connect(page, "auditor")
    ws.receive_json()
    assert page.monitor.picture.viewers == 1 and len(page.monitor.alerts.feeds) == 1
    ws.__exit__(None, None, None)
    for _ in range(100):
        if page.monitor.picture.viewers == 0:
            break
        page.fly({"uav-1": 0.0})
    assert page.monitor.picture.viewers == 0 and page.monitor.alerts.feeds == []
    assert struct.calcsize("<4sHHdIIII") == HEADER.size == 32


def test_revoked_key_stops_the_stream(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from utm.registry import keys
    from utm.registry.db import unit_of_work
    from utm.web import session

    monkeypatch.setattr(session, "AUTH_RECHECK_S", 0.05)  # re-check the key every 50 ms
    with started(tmp_path, principal_cache_ttl=0) as page:
        ws = _connect(page, "auditor")
        try:
            assert ws.receive_json()["type"] == "hello"
            services = page.client.app.state.services  # type: ignore[attr-defined]
            with unit_of_work(services.sessions) as s:
                found = keys.authenticate(s, secret=page.secrets["auditor"])
                assert found is not None
                keys.revoke_key(s, key_id=found.key_id)
            got = []
            for k in range(100):
                page.fly({"uav-1": 0.0, "balloon-1": 80.0}, seq=k)
                got += receive_until(ws, lambda m: bool(m))
                if isinstance(got[-1], dict) and got[-1].get("type") == "closed":
                    break
        finally:
            ws.__exit__(None, None, None)
    assert got[-1]["code"] == 4401 and of_type(got, "error")[-1]["error"] == "unauthenticated"
