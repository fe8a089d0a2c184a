"""RoutingProbe: a session that routes passes; a closed one, one whose Zenoh panics, one that is silent fail."""

from __future__ import annotations

from typing import Any

import pytest

from utm.transport import build_config, open_session
from utm.transport.probe import RoutingProbe


class PanicException(BaseException):
    """What PyO3 raises when Rust panics under a call: a BaseException, not an Exception (same name)."""


class FakeSession:
    """A session whose put does what ``put`` says (a panic, nothing at all); enough for RoutingProbe."""

    def __init__(self, put: Any) -> None:
        self.put = put

    def zid(self) -> str:
        return "f00d"

    def declare_subscriber(self, key: str, callback: Any) -> object:
        return object()


def _router() -> Any:
    return open_session(build_config(mode="router", listen=["tcp/127.0.0.1:0"]))


def test_a_routing_session_passes_every_check() -> None:
    with _router() as session:
        probe = RoutingProbe(session, timeout_s=5.0)
        assert [probe.check() for _ in range(20)] == [None] * 20


def test_a_closed_session_fails() -> None:
    with _router() as session:
        probe = RoutingProbe(session, timeout_s=1.0)
        assert probe.check() is None
        session.close()
        reason = probe.check()
    assert reason is not None and "put failed" in reason and "closed" in reason


def test_a_panic_under_the_put_fails_and_an_interrupt_propagates() -> None:
    def panic(key: str, payload: bytes) -> None:
        raise PanicException("called `Result::unwrap()` on an `Err` value: PoisonError { .. }")

    reason = RoutingProbe(FakeSession(panic)).check()  # type: ignore[arg-type]
    assert reason is not None and "Zenoh panicked" in reason and "PoisonError" in reason

    def interrupted(key: str, payload: bytes) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        RoutingProbe(FakeSession(interrupted)).check()  # type: ignore[arg-type]


def test_a_put_that_never_comes_back_fails_after_the_timeout() -> None:
    reason = RoutingProbe(FakeSession(lambda key, payload: None), timeout_s=0.2).check()  # type: ignore[arg-type]
    assert reason is not None and "did not come back within 0.2 s" in reason
