"""``utm serve`` / ``monitor`` / ``record`` refuse an unauthenticated bus unless told it is a development run."""

from __future__ import annotations

import datetime as dt
import os
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from utm.bus.deployment import BusDir, issue_credential
from utm.errors import DomainError
from utm.registry.db import unit_of_work
from utm.settings import Settings
from utm.transport import require_secure_bus

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def service_cred(bus: BusDir, factory: sessionmaker[Session]) -> Path:
    with unit_of_work(factory) as s:
        return issue_credential(bus, s, role="service").path


def test_an_unauthenticated_bus_is_refused_with_the_reason_and_the_way_out(service_cred: Path) -> None:
    cases = {
        "no bus credential": Settings(zenoh_mode="client", zenoh_connect=["tls/r:7447"]),
        "Zenoh mode 'peer'": Settings(bus_credential=service_cred, zenoh_connect=["tls/r:7447"]),
        "listening on": Settings(
            bus_credential=service_cred,
            zenoh_mode="client",
            zenoh_connect=["tls/r:7447"],
            zenoh_listen=["tls/0.0.0.0:1"],
        ),
        "unencrypted endpoints ['tcp/r:7447']": Settings(
            bus_credential=service_cred, zenoh_mode="client", zenoh_connect=["tcp/r:7447"]
        ),
        "no router to connect to": Settings(bus_credential=service_cred, zenoh_mode="client"),
        "listening on ['tcp/127.0.0.1:7447']": Settings(zenoh_listen=["tcp/127.0.0.1:7447"]),
    }
    for reason, settings in cases.items():
        with pytest.raises(DomainError) as info:
            require_secure_bus(settings, "utm serve")
        assert info.value.field == "bus"
        assert reason in str(info.value) and "UTM_BUS_DEV=1" in str(info.value), str(info.value)
        require_secure_bus(settings.with_overrides(bus_dev=True), "utm serve")  # a development run goes ahead
    require_secure_bus(Settings(), "utm serve")  # no endpoint at all: no bus to refuse (the API alone)
    require_secure_bus(
        Settings(bus_credential=service_cred, zenoh_mode="client", zenoh_connect=["tls/r:7447"]),
        "utm serve",
        ("service",),
    )


def test_a_given_credential_must_be_one_in_force_of_the_right_role(
    tmp_path: Path, bus: BusDir, factory: sessionmaker[Session]
) -> None:
    now = dt.datetime.now(dt.UTC)
    with unit_of_work(factory) as s:
        operator = issue_credential(bus, s, role="operator", operator_id="opA").path
        old = issue_credential(
            bus, s, role="service", not_before=now - dt.timedelta(days=2), not_after=now - dt.timedelta(days=1)
        ).path
    base = {"zenoh_mode": "client", "zenoh_connect": ["tls/r:7447"], "bus_dev": True}  # dev mode checks them too
    for cred, reason in (
        (operator, "utm serve needs a service credential; op.opA."),
        (old, "expired at"),
        (tmp_path, "is not a credential directory"),
    ):
        with pytest.raises(DomainError, match=reason) as info:
            require_secure_bus(Settings(bus_credential=cred, **base), "utm serve", ("service",))
        assert info.value.field == "bus_credential"


@pytest.mark.integration
@pytest.mark.parametrize("command", [["serve", "--port", "0"], ["monitor", "--for", "1"], ["record", "--for", "1"]])
def test_the_commands_refuse_a_plain_bus_before_opening_anything(tmp_path: Path, command: list[str]) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("UTM_")} | {"UTM_DATA_DIR": str(tmp_path)}
    env["UTM_ZENOH_LISTEN"] = '["tcp/127.0.0.1:7447"]'
    cmd = [sys.executable, "-m", "utm", *command]
    if command[0] == "record":
        cmd += ["--out", str(tmp_path / "rec")]
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert "refuses an unauthenticated bus" in out.stderr and "--dev" in out.stderr
    assert not (tmp_path / "rec").exists() and not (tmp_path / "utm.sqlite3").exists()
