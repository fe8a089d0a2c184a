"""The generated ACL covers key space v3 (monitor workers) with the same per-operator rules."""

from __future__ import annotations

from tests.bus.test_acl import IDENTITIES, _allowed, put, reads
from utm.bus.acl import Identity, access_control
from utm.wire import keys
from utm.wire.tiles import tile_of


def test_tiled_inputs_are_granted_per_operator_and_workers_may_see_each_other() -> None:
    acl = access_control(IDENTITIES, simulation=True)
    t = tile_of(47.37, 8.54)
    own = keys.state_key_v3("zrh", "opA", t, "uav-1")
    assert put(acl, "op.opA.1", own)
    assert put(acl, "op.opA.2", keys.batch_key_v3("zrh", "opA", t, "fleet-1"))
    assert not put(acl, "op.opA.1", keys.state_key_v3("zrh", "opB", t, "uav-9"))
    assert not put(acl, "op.opB.3", own)
    assert put(acl, "sim.opA.5", own)
    assert not put(acl, "service.4", own)
    # the workers' subscriptions and tokens: the service's only
    for sub in (
        keys.inputs_in_region("zrh", keys.parse_key(own).tile and own.split("/")[5]),
        keys.inputs_in_tile("zrh", t),
    ):
        assert reads(acl, "service.4", sub)
        assert not reads(acl, "op.opA.1", sub)
    assert reads(acl, "auditor.6", own)
    # the recorder's subscription to everything tiled (utm record, docs/audit.md), for both reading roles
    with_recorder = access_control([*IDENTITIES, Identity("rec.7", "recorder")], simulation=True)
    for cn in ("auditor.6", "rec.7"):
        assert reads(with_recorder, cn, keys.airspace_all_v3("zrh")), cn
        assert reads(with_recorder, cn, keys.airspace_all("zrh")), cn
    token = keys.worker_token("zrh", "w1")
    for message in ("liveliness_token", "declare_liveliness_subscriber", "liveliness_query"):
        assert _allowed(acl, "service.4", message, "ingress", token), message
        assert not _allowed(acl, "op.opA.1", message, "ingress", token), message
    assert _allowed(acl, "service.4", "liveliness_token", "egress", token)
    # an operator's v3 publisher is told of the workers' subscriptions (else Zenoh sends nothing)
    assert _allowed(acl, "op.opA.1", "declare_subscriber", "egress", keys.inputs_in_tile("zrh", t))
    # without simulation, the simulator puts nothing on v3 either
    assert not put(access_control(IDENTITIES, simulation=False), "sim.opA.5", own)
