"""zenoh.Config built in one place: peer by default, multicast scouting off, explicit endpoints."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from utm.errors import DomainError
from utm.settings import Settings
from utm.transport import build_config, config_from_settings, load_config_file

ROOT = Path(__file__).resolve().parents[2]


def get(conf: object, key: str) -> object:
    return json.loads(conf.get_json(key))  # type: ignore[attr-defined]


def test_default_is_peer_without_multicast_scouting() -> None:
    conf = build_config(listen=["tcp/127.0.0.1:7447"])
    assert get(conf, "mode") == "peer"
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7447"]


def test_client_connects_to_routers() -> None:
    conf = build_config(mode="client", connect=["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"])
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]


def test_nothing_listens_unless_asked() -> None:
    conf = build_config(connect=["tcp/127.0.0.1:7447"])
    assert get(conf, "listen/endpoints") == []


def test_router_without_listen_is_refused() -> None:
    with pytest.raises(DomainError) as info:
        build_config(mode="router")
    assert info.value.field == "zenoh_listen"


def test_client_without_router_is_refused() -> None:
    with pytest.raises(DomainError) as info:
        build_config(mode="client")
    assert info.value.field == "zenoh_connect"


@pytest.mark.parametrize("endpoint", ["127.0.0.1:7447", "tcp:127.0.0.1", "http/x", "", "tcp/ 1"])
def test_bad_endpoints_are_refused_naming_the_field(endpoint: str) -> None:
    with pytest.raises(DomainError) as info:
        build_config(listen=[endpoint])
    assert info.value.field == "zenoh_listen"


def test_bad_mode_is_refused() -> None:
    with pytest.raises(DomainError):
        build_config(mode="broker")  # type: ignore[arg-type]


def test_from_settings_and_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UTM_ZENOH_MODE", "client")
    monkeypatch.setenv("UTM_ZENOH_CONNECT", '["tcp/127.0.0.1:7448"]')
    monkeypatch.setenv("UTM_AIRSPACE", "zrh")
    settings = Settings()
    assert settings.airspace == "zrh"
    conf = config_from_settings(settings)
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7448"]


def test_airspace_must_be_a_key_chunk(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UTM_AIRSPACE", "a/b")
    with pytest.raises(ValueError, match="airspace"):
        Settings()


def test_the_ops_router_file_loads() -> None:
    conf = load_config_file(ROOT / "ops" / "zenoh" / "router.json5")
    assert get(conf, "mode") == "router"
    assert get(conf, "scouting/multicast/enabled") is False
    assert get(conf, "listen/endpoints") == ["tcp/0.0.0.0:7447"]


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(DomainError):
        load_config_file(tmp_path / "nope.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ", encoding="utf-8")
    with pytest.raises(DomainError):
        load_config_file(bad)
