"""Ownership: a state is accepted only on the key of the operator its vehicle belongs to (key space v2)."""

from __future__ import annotations

import dataclasses

import numpy as np

from tests.monitor.helpers import T0, S, obs, uav
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot

P = (0.0, 0.0, 100.0)
V = (1.0, 0.0, 0.0)


def owned(vid: str, operator: str):  # type: ignore[no-untyped-def]
    return dataclasses.replace(uav(vid), operator_id=operator)


def engine(*vehicles) -> MonitorEngine:  # type: ignore[no-untyped-def]
    return MonitorEngine(MonitorConfig(), RegistrySnapshot(tuple(vehicles)))


def test_a_registered_vehicle_on_another_operators_key_is_refused_and_changes_nothing() -> None:
    eng = engine(owned("a", "op-a"))
    eng.ingest(obs([("a", 10, T0, P, V)], delay_ns=1000, operator="op-a"))
    row = eng.tracks.index_of("a")
    assert row is not None
    before = (int(eng.tracks.seq[row]), int(eng.tracks.seen_mask[row]), eng.tracks.pos[row].copy())
    links_before = (int(eng.links.count[row]), int(eng.links.top_seq[row]))
    # the next sequence numbers, far away, on op-b's key
    forged = obs(
        [("a", k, T0 + (k - 10) * S // 10, (3000.0, 0, 100), V) for k in (11, 12)], delay_ns=1000, operator="op-b"
    )
    res = eng.ingest(forged)
    assert res.counts == {"foreign_operator": 2}
    assert res.accepted.size == 0 and res.link_index.size == 0
    assert (int(eng.tracks.seq[row]), int(eng.tracks.seen_mask[row])) == before[:2]
    assert np.array_equal(eng.tracks.pos[row], before[2])
    assert (int(eng.links.count[row]), int(eng.links.top_seq[row])) == links_before
    [r1, _] = [r for r in eng.drain_rejections() if r.kind == "foreign_operator"]
    assert r1.operator == "op-b" and "belongs to op-a" in r1.detail
    # the owner's real packets with those very sequence numbers are accepted
    real = eng.ingest(obs([("a", k, T0 + (k - 10) * S // 10, P, V) for k in (11, 12)], delay_ns=1000, operator="op-a"))
    assert real.counts == {} and real.accepted.size == 2
    assert int(eng.tracks.seq[row]) == 12
    assert eng.counters["foreign_operator"] == 2


def test_a_forged_state_in_another_operators_batch_is_refused_alone() -> None:
    eng = engine(owned("a", "op-a"), owned("b", "op-b"))
    res = eng.ingest(obs([("a", 0, T0, P, V), ("b", 0, T0, P, V)], delay_ns=1000, operator="op-b"))
    assert res.counts == {"foreign_operator": 1}
    assert eng.tracks.has_state[eng.tracks.index_of("b")]
    assert not eng.tracks.has_state[eng.tracks.index_of("a")]


def test_an_unregistered_vehicle_is_claimed_by_the_first_operator_and_refused_to_others() -> None:
    eng = engine(owned("a", "op-a"))
    res = eng.ingest(
        obs([("ghost", 0, T0, P, V), ("ghost", 1, T0 + S // 10, P, V)], delay_ns=1000, operator=["op-x", "op-y"])
    )
    assert res.counts == {"foreign_operator": 1}
    assert eng.operator_of("ghost") == "op-x"
    assert eng.counters["unknown_vehicle"] == 1  # tracked (uncertified), under op-x
    res = eng.ingest(obs([("ghost", 2, T0 + 2 * S // 10, P, V)], delay_ns=1000, operator="op-y"))
    assert res.counts == {"foreign_operator": 1}
    res = eng.ingest(obs([("ghost", 2, T0 + 2 * S // 10, P, V)], delay_ns=1000, operator="op-x"))
    assert res.counts == {} and res.accepted.size == 1


def test_a_transfer_in_the_registry_takes_effect_at_the_next_load() -> None:
    eng = engine(owned("a", "op-a"))
    assert eng.ingest(obs([("a", 0, T0, P, V)], delay_ns=1000, operator="op-a")).accepted.size == 1
    eng.load_snapshot(RegistrySnapshot((owned("a", "op-b"),)))
    assert eng.operator_of("a") == "op-b"
    late = eng.ingest(obs([("a", 1, T0 + S // 10, P, V)], delay_ns=1000, operator="op-a"))
    assert late.counts == {"foreign_operator": 1}
    new = eng.ingest(obs([("a", 1, T0 + S // 10, P, V)], delay_ns=1000, operator="op-b"))
    assert new.counts == {} and new.accepted.size == 1  # the same aircraft: its sequence goes on


def test_registering_a_claimed_vehicle_gives_it_to_its_registered_operator() -> None:
    eng = engine()
    eng.ingest(obs([("c", 0, T0, P, V)], delay_ns=1000, operator="op-x"))
    assert eng.operator_of("c") == "op-x"
    eng.load_snapshot(RegistrySnapshot((owned("c", "op-c"),)))
    assert eng.operator_of("c") == "op-c"
    assert eng.ingest(obs([("c", 1, T0 + S // 10, P, V)], delay_ns=1000, operator="op-x")).counts == {
        "foreign_operator": 1
    }


def test_a_snapshot_naming_no_operator_lets_the_first_key_claim_the_vehicle() -> None:
    """Snapshots from before key space v2 (recordings) name no operator: their vehicles are claimed like unknown."""
    eng = engine(uav("a"))
    eng.ingest(obs([("a", 0, T0, P, V)], delay_ns=1000, operator="v1-recording"))
    assert eng.operator_of("a") == "v1-recording"
    assert eng.ingest(obs([("a", 1, T0 + S // 10, P, V)], delay_ns=1000, operator="op-z")).counts == {
        "foreign_operator": 1
    }
