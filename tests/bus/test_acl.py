"""The router ACL generated from the registry: deny by default, per-operator rules, never per vehicle."""

from __future__ import annotations

import datetime as dt

import zenoh
from sqlalchemy.orm import Session, sessionmaker

from tests.registry.data import seed_balloon, seed_uav
from utm.bus.acl import KEY_ROOT, KEY_ROOT_V3, Identity, access_control, fingerprint
from utm.bus.deployment import BusDir, identities_in_force, issue_credential
from utm.registry import bus_credentials, operators, vehicles
from utm.registry.db import unit_of_work
from utm.wire import keys

IDENTITIES = [
    Identity("op.opA.1", "operator", "opA"),
    Identity("op.opA.2", "operator", "opA"),
    Identity("op.opB.3", "operator", "opB"),
    Identity("service.4", "service"),
    Identity("sim.opA.5", "simulator", "opA"),
    Identity("auditor.6", "auditor"),
    Identity("dash.opB.7", "dashboard", "opB"),
]


def _allowed(acl: dict, cn: str, message: str, flow: str, key: str) -> bool:
    """What Zenoh's ACL decides for ``cn``: allowed iff some rule of its policy includes ``key`` (deny default)."""
    assert acl["default_permission"] == "deny"
    subjects = {s["id"] for s in acl["subjects"] if cn in s["cert_common_names"]}
    rules = {r["id"]: r for r in acl["rules"]}
    for policy in acl["policies"]:
        if not subjects & set(policy["subjects"]):
            continue
        for rid in policy["rules"]:
            r = rules[rid]
            applies = message in r["messages"] and flow in r["flows"] and r["permission"] == "allow"
            if applies and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"]):
                return True
    return False


def put(acl: dict, cn: str, key: str) -> bool:
    return _allowed(acl, cn, "put", "ingress", key)


def reads(acl: dict, cn: str, key: str) -> bool:
    return _allowed(acl, cn, "declare_subscriber", "ingress", key) and _allowed(acl, cn, "put", "egress", key)


def test_each_identity_puts_only_its_operators_keys_and_reads_what_its_role_may() -> None:
    acl = access_control(IDENTITIES, simulation=True)
    air = f"{KEY_ROOT}/zrh"
    assert put(acl, "op.opA.1", f"{air}/state/opA/uav-1")
    assert put(acl, "op.opA.2", f"{air}/batch/opA/fleet-1")
    assert not put(acl, "op.opA.1", f"{air}/state/opB/uav-9")
    assert not put(acl, "op.opA.1", f"{air}/alerts/opA/uav-1/uav-2")
    assert not put(acl, "op.opA.1", f"{air}/links/opA/uav-1")
    assert not put(acl, "op.opA.1", f"{air}/truth/opA/uav-1")
    assert reads(acl, "op.opA.1", f"{air}/alerts/opA/uav-1/_")
    assert reads(acl, "op.opA.1", f"{air}/links/opA/uav-1")
    assert not reads(acl, "op.opA.1", f"{air}/alerts/opB/uav-9/_")
    assert not reads(acl, "op.opA.1", f"{air}/state/opB/uav-9")
    assert put(acl, "service.4", f"{air}/alerts/opB/uav-9/uav-1")
    assert put(acl, "service.4", f"{air}/links/opA/uav-1")
    assert not put(acl, "service.4", f"{air}/state/opA/uav-1")
    assert reads(acl, "service.4", f"{KEY_ROOT}/**")
    assert put(acl, "sim.opA.5", f"{air}/truth/opA/uav-1")
    assert put(acl, "sim.opA.5", f"{air}/state/opA/uav-1")
    assert not put(acl, "sim.opA.5", f"{air}/truth/opB/uav-9")
    assert reads(acl, "auditor.6", f"{KEY_ROOT}/**")
    assert not any(put(acl, "auditor.6", f"{air}/{k}") for k in ("state/opA/u", "alerts/opA/u/_", "links/opA/u"))
    assert reads(acl, "dash.opB.7", f"{air}/alerts/opB/uav-9/uav-1")
    assert not reads(acl, "dash.opB.7", f"{air}/alerts/opA/uav-1/_")
    assert not put(acl, "dash.opB.7", f"{air}/state/opB/uav-9")


def test_anyone_else_is_denied_everything() -> None:
    acl = access_control(IDENTITIES, simulation=True)
    for cn in ("op.opC.9", "stranger", ""):
        assert not put(acl, cn, f"{KEY_ROOT}/zrh/state/opA/uav-1")
        assert not reads(acl, cn, f"{KEY_ROOT}/zrh/alerts/opA/uav-1/_")
    assert access_control([], simulation=True)["subjects"] == []


def test_truth_keys_exist_only_in_simulation() -> None:
    acl = access_control(IDENTITIES, simulation=False)
    for ident in IDENTITIES:
        assert not put(acl, ident.common_name, f"{KEY_ROOT}/zrh/truth/opA/uav-1")
    assert not put(acl, "sim.opA.5", f"{KEY_ROOT}/zrh/state/opA/uav-1")


def test_rules_are_per_operator_never_per_vehicle() -> None:
    acl = access_control(IDENTITIES, simulation=True)
    for rule in acl["rules"]:
        for key in rule["key_exprs"]:
            parts = key.split("/")
            # every airspace, in key space v2 or v3 (the workers' tiled inputs keep the operator in place)
            assert parts[:2] in (KEY_ROOT.split("/"), KEY_ROOT_V3.split("/")) and parts[2] in ("*", "**"), key
            if len(parts) > 4:  # utm/v2/*/<kind>/<operator>/<anything but a vehicle>
                assert all(p in ("*", "**", "@adv") for p in parts[5:]), key  # @adv: the caches' keys
    # One subject per (role, operator), naming every credential of it.
    ids = [s["id"] for s in acl["subjects"]]
    assert len(ids) == len(set(ids))
    assert {"id": "operator.opA", "cert_common_names": ["op.opA.1", "op.opA.2"]} in acl["subjects"]


def test_generation_is_deterministic() -> None:
    a = access_control(IDENTITIES, simulation=True)
    b = access_control(list(reversed(IDENTITIES)), simulation=True)
    assert a == b and fingerprint(a) == fingerprint(b)
    assert fingerprint(access_control(IDENTITIES[:-1], simulation=True)) != fingerprint(a)


def test_vehicles_change_nothing_credentials_and_operators_do(bus: BusDir, factory: sessionmaker[Session]) -> None:
    def current() -> str:
        with factory() as s:
            return fingerprint(access_control(identities_in_force(s), simulation=True))

    with unit_of_work(factory) as s:
        cred = issue_credential(bus, s, role="operator", operator_id="opA")
        issue_credential(bus, s, role="operator", operator_id="opB")
    before = current()
    with unit_of_work(factory) as s:  # a new vehicle, a transfer, a deletion: no router change
        seed_uav(s, "uav-new", op="opA", link=False)
        seed_balloon(s, "balloon-1", op="opB", link=False)
    with unit_of_work(factory) as s:
        vehicles.get_vehicle(s, vehicle_id="uav-new").operator_id = "opB"  # a transfer
        vehicles.delete_vehicle(s, vehicle_id="balloon-1")
    assert current() == before
    with unit_of_work(factory) as s:  # a new operator with no credential: nothing to allow yet
        operators.create_operator(s, id="opC", name="C")
    assert current() == before
    with unit_of_work(factory) as s:
        issue_credential(bus, s, role="operator", operator_id="opC")
    after_issue = current()
    assert after_issue != before
    with unit_of_work(factory) as s:
        bus_credentials.revoke_credential(s, cred.serial)
    with factory() as s:
        names = [i.common_name for i in identities_in_force(s)]
    assert cred.common_name not in names and current() != after_issue


def test_expired_and_not_yet_valid_credentials_are_not_in_force(bus: BusDir, factory: sessionmaker[Session]) -> None:
    now = dt.datetime.now(dt.UTC)
    with unit_of_work(factory) as s:
        old = issue_credential(
            bus,
            s,
            role="operator",
            operator_id="opA",
            not_before=now - dt.timedelta(days=2),
            not_after=now - dt.timedelta(days=1),
        )
        later = issue_credential(
            bus,
            s,
            role="operator",
            operator_id="opA",
            not_before=now + dt.timedelta(days=1),
            not_after=now + dt.timedelta(days=2),
        )
        good = issue_credential(bus, s, role="operator", operator_id="opA")
    with factory() as s:
        names = [i.common_name for i in identities_in_force(s)]
    assert names == [good.common_name]
    assert old.common_name not in names and later.common_name not in names


def test_the_keys_the_code_builds_are_the_ones_the_rules_allow() -> None:
    acl = access_control(IDENTITIES, simulation=True)
    a = "zrh"
    assert put(acl, "op.opA.1", keys.state_key(a, "opA", "uav-1"))
    assert put(acl, "op.opA.1", keys.batch_key(a, "opA", "fleet-1"))
    assert not put(acl, "op.opA.1", keys.state_key(a, "opB", "uav-1"))
    assert put(acl, "service.4", keys.alert_key(a, "opB", "uav-9", None))
    assert put(acl, "service.4", keys.link_key(a, "opA", "uav-1"))
    assert put(acl, "sim.opA.5", keys.truth_key(a, "opA", "uav-1"))
    # The service's subscriptions (monitor, recorder, page) and an operator's own.
    for sub in (keys.states_all(a), keys.batches_all(a), keys.airspace_all(a), keys.alerts_all(a)):
        assert reads(acl, "service.4", sub), sub
        assert reads(acl, "auditor.6", sub), sub
        assert not reads(acl, "op.opA.1", sub), sub
    for sub in (keys.alerts_for_operator(a, "opA"), keys.links_for_operator(a, "opA")):
        assert reads(acl, "op.opA.1", sub), sub
    assert reads(acl, "op.opA.1", keys.alerts_for_ownship(a, "opA", "uav-1"))
    assert reads(acl, "dash.opB.7", keys.alerts_for_operator(a, "opB"))
    assert not reads(acl, "op.opA.1", keys.states_for_operator(a, "opB"))


def test_readers_may_query_the_caches_they_may_read_and_only_the_service_answers() -> None:
    acl = access_control(IDENTITIES, simulation=True)
    a = "zrh"
    own = f"{keys.alerts_for_operator(a, 'opA')}/@adv/**"  # what an advanced subscriber of opA's alerts queries
    cache = f"{keys.alert_key(a, 'opA', 'uav-1', 'uav-2')}/@adv/pub/0123abcd/6/_"  # one publisher's cache and token
    for cn in ("op.opA.1", "service.4", "auditor.6"):
        assert _allowed(acl, cn, "query", "ingress", own), cn
        assert _allowed(acl, cn, "declare_liveliness_subscriber", "ingress", own), cn
        assert _allowed(acl, cn, "liveliness_token", "egress", cache), cn
        assert _allowed(acl, cn, "reply", "egress", keys.alert_key(a, "opA", "uav-1", "uav-2")), cn
    for cn in ("op.opB.3", "dash.opB.7", "sim.opA.5"):  # not opA's alerts
        assert not _allowed(acl, cn, "query", "ingress", own), cn
        assert not _allowed(acl, cn, "reply", "egress", keys.alert_key(a, "opA", "uav-1", "uav-2")), cn
    assert _allowed(acl, "dash.opB.7", "query", "ingress", f"{keys.alerts_for_operator(a, 'opB')}/@adv/**")
    # Only the service declares caches and answers from them.
    assert _allowed(acl, "service.4", "declare_queryable", "ingress", cache)
    assert _allowed(acl, "service.4", "liveliness_token", "ingress", cache)
    assert _allowed(acl, "service.4", "reply", "ingress", keys.alert_key(a, "opA", "uav-1", "uav-2"))
    assert _allowed(acl, "service.4", "query", "egress", own)
    for cn in ("op.opA.1", "auditor.6", "sim.opA.5"):
        assert not _allowed(acl, cn, "declare_queryable", "ingress", cache), cn
        assert not _allowed(acl, cn, "reply", "ingress", keys.alert_key(a, "opA", "uav-1", "uav-2")), cn
        assert not _allowed(acl, cn, "liveliness_token", "ingress", cache), cn


def test_the_mesh_routers_forward_everything_and_nobody_else_does() -> None:
    assert all(s["id"] != "router" for s in access_control(IDENTITIES, simulation=True)["subjects"])
    acl = access_control(IDENTITIES, simulation=True, routers=["router.9", "router.8", "router.9"])
    assert {"id": "router", "cert_common_names": ["router.8", "router.9"]} in acl["subjects"]
    cache = f"{keys.alert_key('zrh', 'opA', 'uav-1', 'uav-2')}/@adv/pub/0123abcd/6/_"
    for key in (keys.state_key("zrh", "opB", "uav-1"), keys.alert_key("zrh", "opA", "uav-1", None), cache):
        for message in ("put", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token"):
            for flow in ("ingress", "egress"):
                assert _allowed(acl, "router.9", message, flow, key), (message, flow, key)
        assert not _allowed(acl, "op.opA.1", "put", "egress", keys.state_key("zrh", "opB", "uav-1"))
    assert not _allowed(acl, "router.9", "put", "ingress", "elsewhere/key")  # only utm's key space


def test_router_identities_join_the_mesh_subject_and_get_no_client_subject() -> None:
    routers = [Identity("router.b", "router"), Identity("router.a", "router")]
    acl = access_control([*IDENTITIES, *routers], simulation=True, routers=["router.shared"])
    mesh = [s for s in acl["subjects"] if s["id"] == "router"]
    assert mesh == [{"id": "router", "cert_common_names": ["router.a", "router.b", "router.shared"]}]
    assert [p["subjects"] for p in acl["policies"] if "router" in p["subjects"]] == [["router"]]
    for cn in ("router.a", "router.b", "router.shared"):
        assert _allowed(acl, cn, "put", "ingress", keys.state_key("zrh", "opB", "uav-1")), cn
    assert acl == access_control([*IDENTITIES, *reversed(routers)], simulation=True, routers=["router.shared"])
