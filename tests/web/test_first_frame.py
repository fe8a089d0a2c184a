"""The page's WebSockets before authentication: a binary first frame, a client that leaves without a key.

Regressions of issue 13: a binary first frame raised ``KeyError: 'text'`` and dropped the socket with
1006; a client that disconnected before sending its key left a traceback in the log (anyone could fill
the log without a key).
"""

from __future__ import annotations

import logging

import pytest

from tests.web.conftest import Page, receive_until

PATHS = ["/v1/live", "/v1/replay?recording=none.mcap"]


def _closed(messages: list[object]) -> bool:
    last = messages[-1]
    return isinstance(last, dict) and last.get("type") == "closed"


@pytest.mark.parametrize("path", PATHS)
def test_a_binary_first_frame_is_a_policy_violation(page: Page, path: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    with page.client.websocket_connect(path) as ws:
        ws.send_bytes(b'{"type": "auth", "key": "x"}')
        got = receive_until(ws, _closed)
    assert got[0]["type"] == "error" and "text frame" in got[0]["detail"]
    assert got[-1]["code"] == 1008
    assert [r for r in caplog.records if r.levelno > logging.DEBUG] == []


@pytest.mark.parametrize("path", PATHS)
def test_leaving_before_the_key_logs_nothing_above_debug(
    page: Page, path: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG)
    for _ in range(3):
        with page.client.websocket_connect(path):
            pass  # closes without a word; an exception in the app would be raised here
    assert [r for r in caplog.records if r.levelno > logging.DEBUG] == []
    assert any("left before authenticating" in r.getMessage() for r in caplog.records)
    # the service is unharmed: the next client authenticates as usual
    with page.client.websocket_connect("/v1/live") as ws:
        ws.send_json({"type": "auth", "key": page.secrets["auditor"]})
        assert ws.receive_json()["type"] == "hello"


def test_a_binary_message_after_the_key_is_ignored(page: Page) -> None:
    with page.client.websocket_connect("/v1/live") as ws:
        ws.send_json({"type": "auth", "key": page.secrets["auditor"]})
        assert ws.receive_json()["type"] == "hello"
        ws.send_bytes(b"\x00\x01")
        ws.send_json({"type": "rate", "hz": 2})
        page.fly({"uav-1": 0.0, "balloon-1": 80.0})
        got = receive_until(ws, lambda m: any(isinstance(x, bytes) for x in m))
    assert isinstance(got[-1], bytes)  # still streaming frames
