"""Anti-lockout: whatever reaches the monitor cannot make the real broadcaster's packets look like replays.

The "mirror attack" of issue 13: a forger answers every real broadcast with the next sequence number and
a position 3 km away, on the owner's own key (a dev bus without ACL, or a stolen credential).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.monitor.helpers import T0, S, obs, uav
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot

V = (10.0, 0.0, 0.0)  # 10 m/s east: the registered v_m of uav()
TS = S // 10
OP = "op-a"


def real(k: int) -> tuple[str, int, int, tuple[float, float, float], tuple[float, float, float]]:
    return ("a", k, T0 + k * TS, (1.0 * k, 0.0, 100.0), V)


def forged(
    k: int, away_m: float = 3000.0
) -> tuple[str, int, int, tuple[float, float, float], tuple[float, float, float]]:
    return ("a", k, T0 + k * TS - TS // 2, (1.0 * k + away_m, 0.0, 100.0), V)


def engine(**cfg: object) -> MonitorEngine:
    vehicle = dataclasses.replace(uav("a"), operator_id=OP)
    return MonitorEngine(MonitorConfig(**cfg), RegistrySnapshot((vehicle,)))  # type: ignore[arg-type]


def mirror(eng: MonitorEngine, n: int, away_m: float = 3000.0) -> tuple[int, int]:
    """Each cycle: the forger's seq k+1 (sent just after real seq k), then the real seq k+1. Returns accepted counts."""
    eng.ingest(obs([real(0)], delay_ns=1000, operator=OP))
    forged_ok = real_ok = 0
    for k in range(n):
        res = eng.ingest(obs([forged(k + 1, away_m)], delay_ns=1000, operator=OP))
        forged_ok += int(res.accepted.size)
        res = eng.ingest(obs([real(k + 1)], delay_ns=1000, operator=OP))
        real_ok += int(res.accepted.size)
    return forged_ok, real_ok


def test_the_mirror_attack_gets_nothing_accepted_and_the_real_stream_goes_on() -> None:
    eng = engine()
    forged_ok, real_ok = mirror(eng, 50)
    assert (forged_ok, real_ok) == (0, 50)
    assert eng.counters["implausible"] == 50
    assert eng.counters["duplicate"] == eng.counters["replayed"] == 0
    row = eng.tracks.index_of("a")
    assert row is not None and int(eng.tracks.seq[row]) == 50
    assert np.allclose(eng.tracks.pos[row], (50.0, 0.0, 100.0))
    # the real stream's link statistics see every real packet and no forged one: no loss
    assert int(eng.links.top_seq[row]) == 50
    rep = next(r for r in eng.check_links(T0 + 50 * TS + 1000).reports if r.vehicle_id == "a")
    assert rep.loss_rate == 0.0 and rep.last_seq == 50


def test_without_the_gate_the_mirror_attack_locks_the_owner_out() -> None:
    """What issue 13 measured (2,203 forged accepted, 1,777 of 1,779 real refused): the gate is what prevents it."""
    eng = engine(plausibility=False)
    forged_ok, real_ok = mirror(eng, 50)
    assert forged_ok == 50 and real_ok == 0
    assert eng.counters["duplicate"] + eng.counters["replayed"] == 50


def test_a_forged_late_packet_far_away_does_not_mark_the_replay_window() -> None:
    eng = engine()
    for k in (0, 1, 3):  # seq 2 is late
        assert eng.ingest(obs([real(k)], delay_ns=1000, operator=OP)).accepted.size == 1
    late_forgery = ("a", 2, T0 + 2 * TS, (3002.0, 0.0, 100.0), V)
    assert eng.ingest(obs([late_forgery], delay_ns=1000, operator=OP)).counts == {"implausible": 1}
    assert eng.ingest(obs([real(2)], delay_ns=1000, operator=OP)).counts == {"reordered": 1}  # counted as received


def test_the_reach_grows_with_the_time_since_the_held_estimate() -> None:
    """After a silence the real vehicle may be far away: the gate does not lock it out either."""
    eng = engine()
    eng.ingest(obs([real(0)], delay_ns=1000, operator=OP))
    # 50 s later (within the 60 s track expiry), 700 m away: the reach is (10 + 3) x 1.2 x 50 + 2 x 3 + 10 = 796 m
    later = ("a", 1000, T0 + 50 * S, (700.0, 0.0, 100.0), V)
    assert eng.ingest(obs([later], delay_ns=1000, operator=OP)).accepted.size == 1
    # but not 3 km away 0.1 s after that
    jump = ("a", 1001, T0 + 50 * S + TS, (3700.0, 0.0, 100.0), V)
    assert eng.ingest(obs([jump], delay_ns=1000, operator=OP)).counts == {"implausible": 1}


@pytest.mark.parametrize(("silent_s", "kind"), [(1.5, "implausible"), (2.5, None)])
def test_a_track_silent_past_its_expiry_is_no_reference(silent_s: float, kind: str | None) -> None:
    """A vehicle that landed and was carried 3 km starts again there; the gate judged it against its old
    position (make run's case C, flown by the same ids as case B: 316 real states refused, the violation
    2.7 s late). Past the track expiry the first state seeds the track again, as a new vehicle's does."""
    eng = engine(track_expiry_s=2.0)
    eng.ingest(obs([real(0)], delay_ns=1000, operator=OP))
    again = ("a", 1, T0 + int(silent_s * S), (3000.0, 0.0, 100.0), V)
    res = eng.ingest(obs([again], delay_ns=1000, operator=OP))
    assert res.counts == ({} if kind is None else {kind: 1})
    if kind is None:  # and the new track is the reference from then on
        jump = ("a", 2, T0 + int(silent_s * S) + TS, (0.0, 0.0, 100.0), V)
        assert eng.ingest(obs([jump], delay_ns=1000, operator=OP)).counts == {"implausible": 1}


@pytest.mark.parametrize(("away_m", "kind"), [(30.0, None), (300.0, "implausible")])
def test_an_unregistered_vehicle_is_gated_with_the_documented_defaults(away_m: float, kind: str | None) -> None:
    """No registered bounds: 150 m/s and 100 m of noise (MonitorConfig.plausible_speed_mps, plausible_noise_m)."""
    eng = engine()
    eng.ingest(obs([("ghost", 0, T0, (0.0, 0.0, 100.0), V)], delay_ns=1000, operator="op-x"))
    # 0.1 s later: reach 1.2 x 150 x 0.1 + 2 x 100 + 10 = 228 m
    res = eng.ingest(obs([("ghost", 1, T0 + TS, (away_m, 0.0, 100.0), V)], delay_ns=1000, operator="op-x"))
    assert res.counts == ({} if kind is None else {kind: 1})


def test_a_first_state_alone_has_nothing_to_be_compared_with() -> None:
    eng = engine()
    assert eng.ingest(obs([forged(5)], delay_ns=1000, operator=OP)).accepted.size == 1


def test_a_forgery_answering_the_first_broadcast_in_the_same_cycle_is_judged_against_it() -> None:
    """No held track yet: the first state of the batch (in arrival order) is the reference."""
    eng = engine()
    res = eng.ingest(obs([real(0), forged(1)], delay_ns=1000, operator=OP))
    assert res.counts == {"implausible": 1}
    row = eng.tracks.index_of("a")
    assert row is not None and int(eng.tracks.seq[row]) == 0
    assert eng.ingest(obs([real(1)], delay_ns=1000, operator=OP)).accepted.size == 1
