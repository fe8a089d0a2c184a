"""A secured router (``utm router --bus``, a separate process) against clients in separate processes.

- an anonymous session, an expired certificate and a certificate from another CA are refused at connect;
- another operator's credential is refused for the owner's state keys: the router drops the put,
  a subscriber with the service identity never sees it; the owner's puts arrive;
- a revoked credential's puts stop reaching subscribers after the router's reload, even on a session
  opened before the revocation.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from tests.bus.secured import Collector, bus_client, client_config, issue, running_router, start_bus_client
from utm.bus.deployment import BusDir, init_bus
from utm.registry import bus_credentials
from utm.registry.db import unit_of_work
from utm.transport import ZenohBus, open_session

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.fixture
def registry_url(sqlite_registry_url: str) -> str:
    """The router processes read a SQLite registry (the PostgreSQL queries are covered by tests/bus/test_acl.py)."""
    return sqlite_registry_url


AIR = "utm/v2/zrh"
OWN = f"{AIR}/state/opA/uav-1"


def test_strangers_are_refused_and_only_the_owner_puts_its_state(
    tmp_path: Path, bus: BusDir, registry_url: str, factory: sessionmaker[Session]
) -> None:
    service = issue(bus, factory, "service")
    owner = issue(bus, factory, "operator", "opA")
    other = issue(bus, factory, "operator", "opB")
    now = dt.datetime.now(dt.UTC)
    expired = issue(
        bus, factory, "operator", "opA", not_before=now - dt.timedelta(days=2), not_after=now - dt.timedelta(hours=1)
    )
    foreign = init_bus(tmp_path / "foreign", hosts=["127.0.0.1"])  # another CA's router credential
    with running_router(bus, registry_url, tmp_path) as router:
        anon = bus_client(router.endpoint, "--put", OWN, ca=bus.ca_cert)
        assert anon.returncode == 3 and "refused" in anon.stdout, anon.stdout + anon.stderr
        plain = bus_client(router.endpoint.replace("tls/", "tcp/"), "--put", OWN)
        assert plain.returncode == 3, plain.stdout + plain.stderr
        late = bus_client(router.endpoint, "--put", OWN, credential=expired)
        assert late.returncode == 3, late.stdout + late.stderr
        stranger = bus_client(router.endpoint, "--credential", str(foreign.router), "--put", OWN, ca=bus.ca_cert)
        assert stranger.returncode == 3, stranger.stdout + stranger.stderr

        with open_session(client_config(router.endpoint, service)) as session:  # type: ignore[arg-type]
            seen = Collector(ZenohBus(session).subscribe("utm/v2/**"))
            # opB's identity forges opA's vehicle, then puts on its own key (allowed): once that sentinel is
            # seen, the router has judged every forged put before it on the same session.
            mine = f"{AIR}/state/opB/uav-9"
            forged = bus_client(router.endpoint, "--put", OWN, "--count", "200", "--then", mine, credential=other)
            assert forged.returncode == 0 and "sent 200" in forged.stdout, forged.stdout + forged.stderr
            assert seen.pump(lambda: seen.count(mine) == 1)
            assert seen.count(OWN) == 0
            # Nor may it put alerts, links or truth, or anything outside its chunk.
            seen.by_key.pop(mine)
            for key in (f"{AIR}/alerts/opA/uav-1/_", f"{AIR}/links/opA/uav-1", f"{AIR}/truth/opB/uav-9"):
                out = bus_client(router.endpoint, "--put", key, "--count", "5", "--then", mine, credential=other)
                assert out.returncode == 0, out.stderr
                assert seen.pump(lambda: seen.count(mine) == 1) and seen.count(key) == 0
                seen.by_key.pop(mine)
            # The owner's flight gets through.
            flown = bus_client(router.endpoint, "--put", OWN, "--count", "100", credential=owner)
            assert flown.returncode == 0, flown.stderr
            assert seen.pump(lambda: seen.count(OWN) == 100)
            assert [int(r.payload) for r in seen.by_key[OWN]] == list(range(100))


def test_a_revoked_credential_stops_reaching_subscribers_after_the_reload(
    tmp_path: Path, bus: BusDir, registry_url: str, factory: sessionmaker[Session]
) -> None:
    service = issue(bus, factory, "service")
    revoked = issue(bus, factory, "operator", "opA")
    kept = issue(bus, factory, "operator", "opA")
    sentinel = f"{AIR}/state/opA/uav-2"
    with (
        running_router(bus, registry_url, tmp_path) as router,
        open_session(
            client_config(router.endpoint, service)  # type: ignore[arg-type]
        ) as session,
    ):
        seen = Collector(ZenohBus(session).subscribe("utm/v2/**"))
        # A session opened before the revocation, putting every 20 ms for a minute.
        live = start_bus_client(router.endpoint, "--put", OWN, "--every", "0.02", "--for", "60", credential=revoked)
        try:
            assert seen.pump(lambda: seen.count(OWN) >= 10), live.stderr
            with unit_of_work(factory) as s:
                bus_credentials.revoke_credential(s, revoked.common_name)
            status = router.wait_generation(2)
            assert revoked.common_name not in status["common_names"]  # type: ignore[operator]
            assert kept.common_name in status["common_names"]  # type: ignore[operator]
            # After the reload: the kept credential's puts arrive (so the service has reconnected) ...
            out = bus_client(router.endpoint, "--then", sentinel, credential=kept)
            assert out.returncode == 0, out.stderr
            assert seen.pump(lambda: seen.count(sentinel) == 1)
            before = seen.count(OWN)
            # ... and from then on nothing of the revoked one's, though its process is still putting.
            out = bus_client(router.endpoint, "--then", sentinel, credential=kept)
            assert seen.pump(lambda: seen.count(sentinel) == 2)
            fresh = bus_client(router.endpoint, "--put", OWN, "--count", "50", credential=revoked)
            out = bus_client(router.endpoint, "--then", sentinel, credential=kept)
            assert seen.pump(lambda: seen.count(sentinel) == 3)
            assert live.poll() is None, "the revoked publisher should still be running"
            assert seen.count(OWN) == before
            assert fresh.returncode == 0  # TLS still accepts the certificate; the ACL denies it everything
        finally:
            live.kill()
            live.communicate()


def test_a_router_refuses_to_run_without_tls(tmp_path: Path, bus: BusDir, registry_url: str) -> None:
    import subprocess
    import sys

    from tests.bus.secured import ROOT

    cmd = [sys.executable, "-m", "utm", "router", "--bus", str(bus.path), "--registry", registry_url]
    out = subprocess.run([*cmd, "--listen", "tcp/127.0.0.1:7447"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "tls/" in out.stderr
