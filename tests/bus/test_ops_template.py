"""ops/zenoh/router-secured.json5 stays true: it loads, it is TLS + mutual TLS only, and its example ACL is
exactly what the generator writes for the same credentials."""

from __future__ import annotations

import json
from pathlib import Path

from utm.bus.acl import Identity, access_control
from utm.transport import load_config_file

ROOT = Path(__file__).resolve().parents[2]


def get(conf: object, key: str) -> object:
    return json.loads(conf.get_json(key))  # type: ignore[attr-defined]


def test_the_secured_router_template_is_what_utm_generates() -> None:
    conf = load_config_file(ROOT / "ops" / "zenoh" / "router-secured.json5")
    assert get(conf, "mode") == "router"
    assert get(conf, "scouting/multicast/enabled") is False
    assert all(str(e).startswith("tls/") for e in get(conf, "listen/endpoints"))  # type: ignore[attr-defined]
    assert get(conf, "transport/link/tls/enable_mtls") is True
    acl = get(conf, "access_control")
    assert isinstance(acl, dict)
    names = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    identities = [Identity(names["operator.acme"][0], "operator", "acme"), Identity(names["service"][0], "service")]
    expected = access_control(identities, simulation=False, routers=names["router"])
    for section in ("rules", "subjects", "policies"):
        assert [{k: v for k, v in item.items() if v is not None} for item in acl[section]] == expected[section]
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
