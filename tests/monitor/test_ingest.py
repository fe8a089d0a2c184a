"""Validation of received states: every rejection kind, and valid data around bad data still applied."""

from __future__ import annotations

import numpy as np

from tests.monitor.helpers import T0, S, obs, uav
from utm.monitor import Airspace, MonitorConfig, MonitorEngine, Observations, RegistrySnapshot

P = (0.0, 0.0, 100.0)
V = (1.0, 0.0, 0.0)


def engine(**cfg: object) -> MonitorEngine:
    return MonitorEngine(MonitorConfig(**cfg), RegistrySnapshot((uav("a"), uav("b"))))  # type: ignore[arg-type]


def test_each_rejection_kind_is_counted_and_valid_neighbours_apply() -> None:
    eng = engine(airspace=Airspace(east_m=(-1000, 1000), north_m=(-1000, 1000), up_m=(0, 500)))
    eng.ingest(obs([("a", 10, T0, P, V)], delay_ns=1000))
    batch = obs(
        [
            ("b", 0, T0, (float("nan"), 0, 100), V),  # non_finite
            ("b", 1, T0, (5000.0, 0, 100), V),  # out_of_airspace
            ("a", 11, T0 + 10 * S, P, V),  # future (recv = T0 + 1 us)
            ("a", 10, T0, P, V),  # duplicate of the accepted packet
            ("a", 10, T0 + 1, P, V),  # same seq, other send time: replayed
            ("a", 5, T0 - S, P, V),  # older, never seen: reordered
            ("b", 2, T0, (1.0, 2.0, 3.0), V),  # valid
        ],
        recv_ns=T0 + 1000,
    )
    res = eng.ingest(batch)
    assert res.counts == {
        "non_finite": 1,
        "out_of_airspace": 1,
        "future": 1,
        "duplicate": 1,
        "replayed": 1,
        "reordered": 1,
    }
    row_b = eng.tracks.index_of("b")
    assert row_b is not None and eng.tracks.seq[row_b] == 2
    assert np.allclose(eng.tracks.pos[row_b], (1.0, 2.0, 3.0))
    # the reordered packet did not regress the track of a
    row_a = eng.tracks.index_of("a")
    assert row_a is not None and eng.tracks.seq[row_a] == 10
    # and it is now "seen": sending it again is a replay
    again = eng.ingest(obs([("a", 5, T0 - S, P, V)], recv_ns=T0 + 2000))
    assert again.counts == {"replayed": 1}
    kinds = {r.kind for r in eng.drain_rejections()}
    assert {"non_finite", "out_of_airspace", "future", "duplicate", "replayed", "reordered"} <= kinds


def test_rejected_ids_never_create_tracks() -> None:
    eng = engine()
    eng.ingest(obs([("ghost", 0, T0, (float("inf"), 0, 0), V)], delay_ns=1))
    assert eng.tracks.index_of("ghost") is None


def test_replay_of_an_old_packet_outside_the_window() -> None:
    eng = engine(replay_window=8)
    for k in range(20):
        eng.ingest(obs([("a", k, T0 + k * S, P, V)], delay_ns=1000))
    res = eng.ingest(obs([("a", 3, T0 + 3 * S, P, V)], recv_ns=T0 + 21 * S))
    assert res.counts == {"replayed": 1}


def test_sequence_restart_with_newer_time_is_accepted() -> None:
    eng = engine(replay_window=8)
    for k in range(100, 120):
        eng.ingest(obs([("a", k, T0 + k * S, P, V)], delay_ns=1000))
    res = eng.ingest(obs([("a", 0, T0 + 200 * S, (9.0, 9.0, 9.0), V)], delay_ns=1000))
    assert res.counts == {"seq_reset": 1}
    row = eng.tracks.index_of("a")
    assert row is not None and eng.tracks.seq[row] == 0 and eng.tracks.pos[row][0] == 9.0


def test_forward_seq_with_backward_time_is_replayed() -> None:
    eng = engine()
    eng.ingest(obs([("a", 1, T0 + S, P, V)], delay_ns=1000))
    res = eng.ingest(obs([("a", 2, T0, P, V)], recv_ns=T0 + 2 * S))
    assert res.counts == {"replayed": 1}


def test_duplicate_within_one_batch_and_newest_wins() -> None:
    eng = engine()
    res = eng.ingest(
        obs(
            [("a", 3, T0 + 3, (3.0, 0, 0), V), ("a", 1, T0 + 1, (1.0, 0, 0), V), ("a", 3, T0 + 3, (3.0, 0, 0), V)],
            recv_ns=T0 + S,
        )
    )
    assert res.counts == {"duplicate": 1}
    row = eng.tracks.index_of("a")
    assert row is not None and eng.tracks.seq[row] == 3 and eng.tracks.pos[row][0] == 3.0
    # seq 1 was accepted in the same batch, so it is remembered
    assert eng.ingest(obs([("a", 1, T0 + 1, (1.0, 0, 0), V)], recv_ns=T0 + 2 * S)).counts == {"replayed": 1}
    assert eng.ingest(obs([("a", 2, T0 + 2, (2.0, 0, 0), V)], recv_ns=T0 + 2 * S)).counts == {"reordered": 1}


def test_unknown_vehicle_is_tracked_and_counted() -> None:
    eng = engine()
    eng.ingest(obs([("stranger", 0, T0, P, V)], delay_ns=1000))
    assert eng.counters["unknown_vehicle"] == 1
    assert eng.tracks.index_of("stranger") is not None


def test_track_table_grows_past_its_capacity() -> None:
    eng = engine()
    n = 5000
    ids = [f"v{k}" for k in range(n)]
    batch = Observations(
        ids,
        np.zeros(n, dtype=np.int64),
        np.full(n, T0, dtype=np.int64),
        np.full(n, T0 + 1000, dtype=np.int64),
        np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.full(n, 50.0)]),
        np.zeros((n, 3)),
    )
    eng.ingest(batch)
    assert len(eng.tracks) == n and eng.tracks.capacity >= n
    row = eng.tracks.index_of("v4321")
    assert row is not None and eng.tracks.pos[row][0] == 4321.0
    assert eng.links.count[row] == 1


def test_decoder_rejections_are_counted() -> None:
    eng = engine()
    eng.count_rejection("malformed", detail="not JSON")
    eng.count_rejection("schema")
    assert eng.counters["malformed"] == 1 and eng.counters["schema"] == 1
