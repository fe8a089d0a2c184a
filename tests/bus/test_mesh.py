"""Routers of a mesh and open conflicts across reconnects, all real: ``utm router --bus`` processes, mutual TLS,
the generated ACL, the alert publisher in its own process (the monitor's publishing call), subscribers here.

- the issue's case: an ``assumption_violated`` alert put while the router restarts (killed, started again on
  the same port) reaches a subscriber with history once both are back; a plain subscriber never gets it;
  a subscriber that joins afterwards gets every pair's last alert;
- two routers linked over mutual TLS forward alerts from a publisher on one to a subscriber on the other
  (the ACL's ``router`` subject), and a subscriber whose router is killed fails over to the other and gets
  the alert put meanwhile;
- another operator's credential cannot read the owner's alerts out of the publishers' caches;
- key space v3 (tiled inputs of monitor workers) crosses the mesh: an operator's tiled state, a worker's
  liveliness token.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import msgspec
import pytest
from sqlalchemy.orm import Session, sessionmaker

from tests.bus.mesh import AlertPublisher, MeshRouter, mesh
from tests.bus.secured import issue
from tests.transport.loopback import free_port
from utm.bus.deployment import BusDir, Credential
from utm.settings import Settings
from utm.transport import Subscription, ZenohBus, build_config, open_session, tls_from_settings
from utm.wire import Alert, keys

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ALERTS = keys.alerts_for_operator("zrh", "opA")


@pytest.fixture
def registry_url(sqlite_registry_url: str) -> str:
    return sqlite_registry_url


def client(endpoints: list[str], credential: Credential) -> object:
    tls = tls_from_settings(Settings(bus_credential=credential.path))
    return build_config(mode="client", connect=endpoints, tls=tls)


class Alerts:
    """The alert ids a subscription received, in order."""

    def __init__(self, sub: Subscription) -> None:
        self.sub = sub
        self.ids: list[str] = []

    def pump(self, until: Callable[[], bool], timeout: float = 30.0) -> bool:
        import time

        deadline = time.monotonic() + timeout
        while not until():
            if time.monotonic() >= deadline:
                return False
            got = self.sub.get(0.05)
            if got is not None:
                self.ids.append(msgspec.json.decode(got.payload, type=Alert).alert_id)
        return True

    def wait(self, alert_id: str, timeout: float = 30.0) -> bool:
        return self.pump(lambda: alert_id in self.ids, timeout)


def until_flowing(pub: AlertPublisher, plain: Alerts) -> None:
    """Put warm-up alerts until the plain subscriber gets one: the publisher then knows of the subscription
    (a Zenoh publisher sends nothing to a subscriber whose declaration has not reached it yet)."""
    for _ in range(60):
        if plain.wait(pub.put("advisory", "uav-1", "uav-0"), timeout=0.5):
            return
    raise AssertionError("the plain subscriber never got a warm-up alert")


def test_an_alert_put_while_the_router_restarts_reaches_a_subscriber_with_history(
    tmp_path: Path, bus: BusDir, registry_url: str, factory: sessionmaker[Session]
) -> None:
    service = issue(bus, factory, "service")
    owner = issue(bus, factory, "operator", "opA")
    other = issue(bus, factory, "operator", "opB")
    router = MeshRouter(bus, registry_url, tmp_path, free_port())
    with mesh([router]):
        pub = AlertPublisher([router.endpoint], service)
        try:
            with open_session(client([router.endpoint], owner)) as session:  # type: ignore[arg-type]
                zb = ZenohBus(session)
                recovering = Alerts(zb.subscribe(ALERTS, history=True))
                plain = Alerts(zb.subscribe(ALERTS))
                until_flowing(pub, plain)
                first = pub.put("advisory", "uav-1", "uav-2")
                assert recovering.wait(first) and plain.wait(first)

                router.kill()
                lost = pub.put("assumption_violated", "uav-1", "uav-3")  # no router: the live sample goes nowhere
                router.start()
                assert recovering.wait(lost), recovering.ids
                # The plain subscriber is back too (it gets the next alert) but never got the one put meanwhile.
                after = pub.put("violation", "uav-1", "uav-4")
                assert plain.wait(after) and recovering.wait(after)
                assert lost not in plain.ids
                assert recovering.ids.count(first) == 1 and recovering.ids.count(lost) == 1
                # A subscriber that joins now gets the open conflicts from the caches: every pair's last alert.
                late = Alerts(zb.subscribe(ALERTS, history=True))
                assert late.pump(lambda: {first, lost, after} <= set(late.ids), timeout=30), late.ids

            # Another operator's credential: the router denies it the owner's caches.
            with open_session(client([router.endpoint], other)) as session:  # type: ignore[arg-type]
                replies = list(session.get(f"{ALERTS}/@adv/**", timeout=2.0))
                assert [r for r in replies if r.ok is not None] == []
        finally:
            pub.close()


def tiled_inputs_cross_the_mesh(r1: MeshRouter, r2: MeshRouter, service: Credential, owner: Credential) -> None:
    """Key space v3 through the mesh: an operator's tiled state put at R1 reaches a worker (service) at R2,
    and a worker's liveliness token declared at R1 is seen at R2."""
    import time

    tokens: list[str] = []
    with (
        open_session(client([r2.endpoint], service)) as watcher,  # type: ignore[arg-type]
        open_session(client([r1.endpoint], service)) as worker,  # type: ignore[arg-type]
        open_session(client([r1.endpoint], owner)) as flyer,  # type: ignore[arg-type]
    ):
        watcher.liveliness().declare_subscriber(
            keys.workers_all("zrh"), lambda s: tokens.append(str(s.key_expr)), history=True
        )
        states = ZenohBus(watcher).subscribe(keys.states_v3_all("zrh"))
        token = worker.liveliness().declare_token(keys.worker_token("zrh", "w1"))
        pub = ZenohBus(flyer).publisher(keys.state_key_v3("zrh", "opA", "88283082b9fffff", "uav-1"))
        deadline = time.monotonic() + 30
        got = None
        while got is None and time.monotonic() < deadline:
            pub.put(b"{}")
            got = states.get(0.1)
        assert got is not None, "a v3 state did not cross the mesh"
        while keys.worker_token("zrh", "w1") not in tokens and time.monotonic() < deadline:
            time.sleep(0.02)
        assert keys.worker_token("zrh", "w1") in tokens, tokens
        token.undeclare()  # type: ignore[no-untyped-call]
        states.close()
        pub.close()


def test_two_routers_forward_alerts_and_a_subscriber_fails_over(
    tmp_path: Path, bus: BusDir, registry_url: str, factory: sessionmaker[Session]
) -> None:
    service = issue(bus, factory, "service")
    owner = issue(bus, factory, "operator", "opA")
    p1, p2 = free_port(), free_port()
    r1 = MeshRouter(bus, registry_url, tmp_path, p1, peers=[f"tls/127.0.0.1:{p2}"])
    r2 = MeshRouter(bus, registry_url, tmp_path, p2, peers=[f"tls/127.0.0.1:{p1}"])
    with mesh([r1, r2]):
        pub = AlertPublisher([r1.endpoint], service)  # the publisher reaches R1 only
        try:
            with open_session(client([r2.endpoint, r1.endpoint], owner)) as session:  # type: ignore[arg-type]
                assert [str(z) for z in session.info.routers_zid()] == [r2.status()["zid"]]
                alerts = Alerts(ZenohBus(session).subscribe(ALERTS, history=True))
                crossed = pub.put("violation", "uav-1", "uav-2")
                assert alerts.wait(crossed), "R1 -> R2 did not forward (mesh link or the ACL's router subject)"
                tiled_inputs_cross_the_mesh(r1, r2, service, owner)

                r2.kill()
                during = pub.put("assumption_violated", "uav-1", "uav-3")
                assert alerts.wait(during), alerts.ids  # failed over to R1, and got it from the cache
                assert [str(z) for z in session.info.routers_zid()] == [r1.status()["zid"]]
                live = pub.put("violation", "uav-1", "uav-4")
                assert alerts.wait(live)
                assert alerts.ids.count(crossed) == 1 and alerts.ids.count(during) == 1
        finally:
            pub.close()
