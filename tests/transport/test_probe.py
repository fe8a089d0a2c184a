"""RoutingProbe: routers that route pass, alone and meshed, beside a router that runs no probe; a closed
session, a panic under the query, a router that does not hear itself, and a linked router that answered and
stops (after ``misses`` checks) fail."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from types import SimpleNamespace
from typing import Any

import pytest

from utm.loopback import free_port
from utm.transport import build_config, open_session
from utm.transport.probe import RoutingProbe


class PanicException(BaseException):
    """What PyO3 raises when Rust panics under a call: a BaseException, not an Exception (same name)."""


class FakeSession:
    """A router session whose query does what ``get`` says; linked to the routers ``linked`` names."""

    def __init__(self, get: Any, linked: tuple[str, ...] = ()) -> None:
        self.get = get
        self.info = SimpleNamespace(routers_zid=lambda: list(linked))

    def zid(self) -> str:
        return "f00d"

    def declare_queryable(self, key: str, callback: Any) -> object:
        return object()


def _replies(*zids: str) -> Any:
    return lambda *a, **kw: [SimpleNamespace(ok=SimpleNamespace(key_expr=f"@utm/probe/{z}")) for z in zids]


@contextmanager
def _mesh(n: int) -> Iterator[list[Any]]:
    """``n`` routers on loopback, each linked to the first."""
    ports = [free_port() for _ in range(n)]
    with ExitStack() as stack:
        sessions = []
        for k, port in enumerate(ports):
            connect = [f"tcp/127.0.0.1:{ports[0]}"] if k else []
            conf = build_config(mode="router", listen=[f"tcp/127.0.0.1:{port}"], connect=connect)
            sessions.append(stack.enter_context(open_session(conf)))
        until = time.monotonic() + 10
        while len(list(sessions[0].info.routers_zid())) < n - 1 and time.monotonic() < until:
            time.sleep(0.05)
        yield sessions


def test_a_router_alone_and_two_meshed_routers_pass_every_check() -> None:
    with _mesh(1) as (alone,):
        probe = RoutingProbe(alone)
        assert [probe.check() for _ in range(10)] == [None] * 10
    with _mesh(2) as (a, b):
        pa, pb = RoutingProbe(a, misses=1), RoutingProbe(b, misses=1)
        until = time.monotonic() + 10
        while not (len(pa.answered) == len(pb.answered) == 2) and time.monotonic() < until:
            assert pa.check() is None and pb.check() is None
        assert pa.answered == pb.answered == {str(a.zid()), str(b.zid())}  # each hears both
        assert [pa.check() for _ in range(10)] + [pb.check() for _ in range(10)] == [None] * 20


def test_a_linked_router_that_stops_answering_fails_after_misses_checks() -> None:
    with _mesh(2) as (a, b):
        probe, peer = RoutingProbe(a, misses=3), RoutingProbe(b)
        until = time.monotonic() + 10
        while str(b.zid()) not in probe.answered and time.monotonic() < until:  # b's queryable on its way
            assert probe.check() is None
        assert str(b.zid()) in probe.answered  # b answered: from now on it is expected to
        peer.close()  # b stays linked but its answers no longer arrive (as its declarations did not, once)
        reasons = [probe.check() for _ in range(3)]
    assert reasons[:2] == [None, None]
    assert reasons[2] is not None and str(b.zid()) in reasons[2] and "3 checks in a row" in reasons[2]


def test_a_linked_router_that_never_answered_is_not_expected_to() -> None:
    with _mesh(2) as (a, plain):  # a router without the probe (a zenohd, an older utm router): linked, silent
        probe = RoutingProbe(a, misses=1)
        assert str(plain.zid()) in {str(z) for z in a.info.routers_zid()}, "the routers did not link"
        assert [probe.check() for _ in range(3)] == [None] * 3


def test_a_closed_session_fails() -> None:
    with _mesh(1) as (session,):
        probe = RoutingProbe(session, timeout_s=1.0)
        assert probe.check() is None
        session.close()
        reason = probe.check()
    assert reason is not None and "query failed" in reason and "closed" in reason


def test_a_panic_under_the_query_fails_and_an_interrupt_propagates() -> None:
    def panic(*args: Any, **kwargs: Any) -> None:
        raise PanicException("called `Result::unwrap()` on an `Err` value: PoisonError { .. }")

    reason = RoutingProbe(FakeSession(panic)).check()  # type: ignore[arg-type]
    assert reason is not None and "Zenoh panicked" in reason and "PoisonError" in reason

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        RoutingProbe(FakeSession(interrupted)).check()  # type: ignore[arg-type]


def test_a_router_that_does_not_hear_itself_fails_at_once_and_a_late_peer_is_forgiven() -> None:
    assert "did not answer" in (RoutingProbe(FakeSession(_replies("beef"))).check() or "")  # type: ignore[arg-type]
    answers = iter([_replies("f00d", "beef"), *[_replies("f00d")] * 2, _replies("f00d", "beef"), _replies("f00d")])
    session = FakeSession(lambda *a, **kw: next(answers)(), linked=("beef",))
    probe = RoutingProbe(session, misses=3)  # type: ignore[arg-type]
    assert [probe.check() for _ in range(5)] == [None] * 5  # two misses, an answer, a miss: never 3 in a row
