"""The publisher on the in-memory bus: wire content, batching, pacing and stopping (no sockets)."""

import dataclasses as dc
import threading

import numpy as np
import pytest

from sim_agents.engine import Engine
from sim_agents.link import Packets
from sim_agents.runner import Pacing, ScenarioPublisher, accuracy_categories
from sim_agents.scenario import load_scenario, random_swarm
from utm.transport import InMemoryBus
from utm.wire import decode_batch, decode_state, keys
from utm.wire.geodesy import EnuFrame

EPOCH = 1_800_000_000_000_000_000


def _spec(duration=2.0, case="C"):
    return dc.replace(load_scenario("paper_one_obstacle", case=case), duration=duration)


def _delivered(spec):
    return Packets.concatenate([o.delivered for o in Engine(spec).stream() if o.k >= 0 and len(o.delivered)])


def test_states_are_the_delivered_packets_in_wgs84():
    spec = _spec()
    bus = InMemoryBus()
    states_sub = bus.subscribe(keys.states_all("paper"))
    truth_sub = bus.subscribe(keys.truth_all("paper"))
    pub = ScenarioPublisher(Engine(spec), bus, epoch_ns=EPOCH)
    stats = pub.run(Pacing(speed=None))
    expected = _delivered(spec)
    got = [decode_state(r.payload) for r in states_sub.drain()]
    assert stats.states == len(got) == len(expected)
    assert [s.vehicle_id for s in got] == [spec.vehicles[j].id for j in expected.sender]
    assert [s.seq for s in got] == expected.seq.tolist()
    assert [s.send_time_ns for s in got] == (EPOCH + expected.send_ns).tolist()
    frame = EnuFrame(spec.airspace.lat0, spec.airspace.lon0, spec.airspace.alt0)
    enu = frame.to_enu([s.lat for s in got], [s.lon for s in got], [s.alt for s in got])
    np.testing.assert_allclose(enu, expected.p_hat, atol=1e-3)
    v = frame.velocity_to_enu([s.lat for s in got], [s.lon for s in got], [[s.v_east, s.v_north, s.v_up] for s in got])
    np.testing.assert_allclose(v, expected.v, atol=1e-9)
    assert {(s.accuracy_h, s.speed_accuracy) for s in got if s.vehicle_id == "uav"} == {("HA10m", "SA10mps")}
    # Truth: one sample per sent packet (lost ones too), on the truth keys.
    truth = [decode_state(r.payload) for r in truth_sub.drain()]
    assert stats.truth == len(truth) > len(got)
    assert stats.steps == spec.n_steps + 1 and not stats.interrupted


def test_batches_group_by_fleet_and_keep_each_state():
    spec = random_swarm(60, ((0, 500), (0, 500), (50, 100)), 2, duration=1.0, fleet_size=25)
    bus = InMemoryBus()
    sub = bus.subscribe(keys.batches_all("sim"))
    stats = ScenarioPublisher(Engine(spec), bus, epoch_ns=EPOCH, batch=True, truth=False).run(Pacing(speed=None))
    batches = [(r.key, decode_batch(r.payload)) for r in sub.drain()]
    assert {b.fleet for _, b in batches} == {"fleet-0000", "fleet-0001", "fleet-0002"}
    assert all(key.endswith("/" + b.fleet) for key, b in batches)
    assert sum(len(b.states) for _, b in batches) == stats.states == len(_delivered(spec))
    assert stats.samples == len(batches) < stats.states


def test_each_vehicle_publishes_under_its_registered_operator():
    spec = _spec(duration=0.5)
    bus = InMemoryBus()
    states, truth = bus.subscribe(keys.states_all("paper")), bus.subscribe(keys.truth_all("paper"))
    ScenarioPublisher(Engine(spec), bus, epoch_ns=EPOCH, operator="lab").run(Pacing(speed=None))
    assert {keys.parse_key(r.key).operator for r in states.drain() + truth.drain()} == {"lab"}
    # per vehicle: a gateway batch never mixes operators (each operator may put only on its own keys)
    swarm = random_swarm(40, ((0, 500), (0, 500), (50, 100)), 2, duration=0.5, fleet_size=40)
    owners = {v.id: ("op-a" if k % 2 else "op-b") for k, v in enumerate(swarm.vehicles)}
    sub = bus.subscribe(keys.batches_all("sim"))
    ScenarioPublisher(Engine(swarm), bus, epoch_ns=EPOCH, batch=True, truth=False, operators=owners).run(
        Pacing(speed=None)
    )
    got = [(keys.parse_key(r.key), decode_batch(r.payload)) for r in sub.drain()]
    assert {p.operator for p, _ in got} == {"op-a", "op-b"}
    assert all(owners[s.vehicle_id] == p.operator for p, b in got for s in b.states)


def test_realtime_pacing_follows_simulated_time_and_rate_limit():
    spec = _spec(duration=0.5)
    now = [0.0]
    waits: list[float] = []

    def sleep(s):
        waits.append(s)
        now[0] += s

    stats = ScenarioPublisher(Engine(spec), InMemoryBus(), epoch_ns=EPOCH).run(
        Pacing(speed=2.0), clock=lambda: now[0], sleep=sleep
    )
    assert now[0] == pytest.approx(0.25)  # 0.5 simulated s at twice real time
    assert len(waits) == stats.steps - 1
    now[0], waits[:] = 0.0, []
    stats = ScenarioPublisher(Engine(spec), InMemoryBus(), epoch_ns=EPOCH).run(
        Pacing(speed=None, max_rate=100.0), clock=lambda: now[0], sleep=sleep
    )
    assert now[0] == pytest.approx((stats.states - 2) / 100.0, abs=0.03)


def test_stop_ends_the_run_after_the_current_step():
    stop = threading.Event()
    seen = []

    def on_step(out):
        seen.append(out.k)
        if out.k == 10:
            stop.set()

    stats = ScenarioPublisher(Engine(_spec()), InMemoryBus(), epoch_ns=EPOCH).run(
        Pacing(speed=None), stop=stop, on_step=on_step
    )
    assert stats.interrupted and stats.steps == 11 and seen[-1] == 10


def test_accuracy_categories_cover_the_bounds():
    assert accuracy_categories(0.0, 0.0) == ("HA1m", "SA03mps")
    assert accuracy_categories(3.0, 3.0) == ("HA3m", "SA3mps")
    assert accuracy_categories(5.0, 6.0) == ("HA10m", "SA10mps")
    assert accuracy_categories(1e6, 11.0) == (None, None)


def test_tiled_publishing_puts_each_state_on_its_tile():
    from utm.wire.tiles import tile_of

    swarm = random_swarm(40, ((0, 3000), (0, 3000), (50, 100)), 2, duration=0.5, fleet_size=20)
    for batch in (False, True):
        bus = InMemoryBus()
        v2 = [bus.subscribe(keys.states_all("sim")), bus.subscribe(keys.batches_all("sim"))]
        v3 = [bus.subscribe(keys.states_v3_all("sim")), bus.subscribe(keys.batches_v3_all("sim"))]
        pub = ScenarioPublisher(Engine(swarm), bus, epoch_ns=EPOCH, batch=batch, truth=False, tiled=True)
        assert keys.parse_key(pub.first_key()).tile is not None
        stats = pub.run(Pacing(speed=None))
        assert not any(s.drain() for s in v2)  # v3 instead of v2, not beside it
        got = [r for s in v3 for r in s.drain()]
        states = []
        for r in got:
            parsed = keys.parse_key(r.key)
            members = decode_batch(r.payload).states if parsed.kind == "batch" else [decode_state(r.payload)]
            assert all(tile_of(m.lat, m.lon) == parsed.tile for m in members)
            states += members
        assert len(states) == stats.states == len(_delivered(swarm))
        assert len({keys.parse_key(r.key).tile for r in got}) > 1  # 3 km: several tiles
