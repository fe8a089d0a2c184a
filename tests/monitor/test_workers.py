"""Monitor workers in one process on the in-memory bus: one monitor against K workers, same alerts; a worker killed.

The clock is injected, so the single monitor and every worker evaluate at
the same instants and the comparison is exact: the same alert ids (a hash of
kind, pair and evaluation time), each published by exactly one worker.  The
same over real Zenoh, in separate processes, is ``test_workers_zenoh.py``.
"""

from __future__ import annotations

from collections import Counter

import h3
import pytest

from tests.monitor.helpers import T0, S
from tests.monitor.tiled_traffic import Traffic, make_traffic, publications
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot
from utm.monitor.config import Airspace
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.monitor.tiles import derive
from utm.monitor.workers import TileScope, airspace_regions, rendezvous_owner
from utm.transport import InMemoryBus
from utm.wire import Alert, keys
from utm.wire.geodesy import EnuFrame
from utm.wire.tiles import TILE_RES, region_of

FRAME = EnuFrame(47.0, 8.0, 0.0)
RANGE = 15_000.0
PERIOD = 0.1


class Live:
    """A live set the test changes by hand (what Zenoh liveliness tells each worker)."""

    def __init__(self, workers: set[str]) -> None:
        self.workers = set(workers)
        self.changes = 0

    def set(self, workers: set[str]) -> None:
        self.workers = set(workers)
        self.changes += 1

    def snapshot(self) -> tuple[frozenset[str], int]:
        return frozenset(self.workers), self.changes


class Clock:
    def __init__(self) -> None:
        self.now = T0

    def __call__(self) -> int:
        return self.now


def _config() -> MonitorConfig:
    return MonitorConfig(
        age_margin_s=PERIOD,
        track_expiry_s=2.0,
        airspace=Airspace((-RANGE, RANGE), (-RANGE, RANGE), (-500, 10_000), max_range_m=RANGE),
    )


def _service(airspace: str, grace_s: float = 10.0) -> ServiceConfig:
    return ServiceConfig(airspace=airspace, frame=FRAME, period_s=PERIOD, reload_s=3600, restart_grace_s=grace_s)


def _run(
    traffic: Traffic,
    workers: list[str],
    seconds: float,
    kill: tuple[float, str] | None = None,
    *,
    silenced: set[str] = frozenset(),  # type: ignore[assignment]
    grace_s: float = 10.0,
) -> tuple[list[Alert], dict[str, list[tuple[int, Alert]]], dict[str, Monitor]]:
    """Fly ``traffic`` past one monitor and ``workers``; ``kill`` = (t, worker) stops one, and from then on
    the vehicles in ``silenced`` broadcast no more."""
    clock = Clock()
    bus = InMemoryBus(clock)
    snap = RegistrySnapshot(tuple(traffic.vehicles), tuple(traffic.certificates))
    single = Monitor(MonitorEngine(_config()), bus, StaticRegistry(snap), _service("one"), clock)
    single.start(thread=False)
    dist = derive(_config(), snap, T0, max_held_age_s=2.0, period_s=PERIOD).distance_m
    regions = airspace_regions(FRAME, RANGE)
    lives = {w: Live(set(workers)) for w in workers}
    mons = {}
    for w in workers:
        scope = TileScope(w, "tiled", FRAME, regions, dist)
        mons[w] = Monitor(
            MonitorEngine(_config()),
            bus,
            StaticRegistry(snap),
            _service("tiled", grace_s),
            clock,
            tiles=scope,
            live=lives[w],
            interaction_distance_m=dist,
        )
        mons[w].start(thread=False)
    pubs: dict[str, object] = {}
    out_single: list[Alert] = []
    out_workers: dict[str, list[tuple[int, Alert]]] = {w: [] for w in workers}
    alive = set(workers)
    steps = int(seconds / PERIOD)
    for k in range(steps):
        t = k * PERIOD
        send = T0 + int(k * PERIOD * S)
        clock.now = send + int(0.05 * S)  # 50 ms transport delay
        if kill is not None and abs(t - kill[0]) < PERIOD / 2:
            alive.discard(kill[1])
            mons[kill[1]].stop()
            for w in alive:
                lives[w].set(alive)
        states = traffic.states(t, k, send)
        if kill is not None and t >= kill[0] - PERIOD / 2:
            states = [x for x in states if x.vehicle_id not in silenced]
        for key, payload in publications("one", "tiled", states):
            pub = pubs.get(key)
            if pub is None:
                pub = pubs[key] = bus.publisher(key)
            pub.put(payload)  # type: ignore[attr-defined]
        clock.now = send + int(0.08 * S)
        out_single += single.step()
        for w in sorted(alive):
            out_workers[w] += [(k, a) for a in mons[w].step()]
    return out_single, out_workers, mons


def _pair_alerts(alerts: list[Alert]) -> set[tuple[str, str, str | None, int]]:
    return {(a.kind, a.ownship_id, a.obstacle_id, a.eval_time_ns) for a in alerts}


def test_interaction_distance_covers_the_traffic() -> None:
    traffic = make_traffic(FRAME, spread_m=10_000.0)
    snap = RegistrySnapshot(tuple(traffic.vehicles), tuple(traffic.certificates))
    d = derive(_config(), snap, T0, max_held_age_s=2.0, period_s=PERIOD)
    # the terms as documented: largest exit threshold with ages at 2 s, proximity, filter, travel
    assert d.proximity_m == pytest.approx(105.0)
    assert d.filter_m == pytest.approx(2 * 150.0 / 5.0)
    assert d.travel_m == pytest.approx(15.0)
    assert d.distance_m == pytest.approx(max(d.threshold_m, d.proximity_m) + d.filter_m + d.travel_m)
    assert d.threshold_m > 1.5 * (2 * 15.0 * 2.1)  # the age terms at the largest held age, advisory exit


def test_k_workers_raise_exactly_the_single_monitors_alerts() -> None:
    traffic = make_traffic(FRAME, spread_m=10_000.0)
    workers = ["w1", "w2", "w3"]
    single, per_worker, mons = _run(traffic, workers, seconds=7.0)
    every = [a for w in workers for _, a in per_worker[w]]
    # the traffic is spread: at least two workers publish something, and the border encounters exist
    assert sum(1 for w in workers if per_worker[w]) >= 2
    assert {"violation", "clear"} <= {a.kind for a in single}
    # exactly once: no alert id published by two workers, and together exactly the single monitor's
    ids = Counter(a.alert_id for a in every)
    assert max(ids.values()) == 1
    assert sorted(a.alert_id for a in single) == sorted(ids)
    assert _pair_alerts(single) == _pair_alerts(every)
    # the border pairs: their alerts came from more than one worker (the ownship crossed into another's region)
    crossers = [e for e in traffic.encounters if e.a.startswith("r")]
    split = 0
    for e in crossers:
        pubs = {w for w in workers for _, a in per_worker[w] if a.ownship_id == e.a}
        split += len(pubs) > 1
    assert split >= 1
    for m in mons.values():
        assert m.counters["interaction_exceeded"] == 0
        assert m.counters["cycle_errors"] == 0


def test_a_killed_workers_regions_are_taken_over() -> None:
    traffic = make_traffic(FRAME, t_meet=3.5, spread_m=10_000.0)
    workers = ["w1", "w2"]
    kill_at = 3.8  # the violations are open (2.3 s to 4.4 s); no ownship is on a region border then
    single, per_worker, mons = _run(traffic, workers, seconds=6.5, kill=(kill_at, "w2"))
    survivor = [(k, a) for k, a in per_worker["w1"]]
    k_kill = round(kill_at / PERIOD)
    t_kill = T0 + int(k_kill * PERIOD * S)
    assert any(k < k_kill for k, _ in per_worker["w2"]), "w2 published alerts before it died"
    # the pairs open at the kill whose ownship was then in a region of w2's
    last: dict[tuple[str, str | None], str] = {}
    for a in sorted(single, key=lambda a: a.eval_time_ns):
        if a.eval_time_ns < t_kill + int(0.08 * S):
            last[(a.ownship_id, a.obstacle_id)] = a.kind
    ids, pos, _ = traffic.positions(k_kill * PERIOD)
    where = dict(zip(ids, pos, strict=True))
    regions = airspace_regions(FRAME, RANGE)
    scope = TileScope("w2", "tiled", FRAME, regions, 500.0)
    scope.update(workers)
    w2_pairs = {p for p, kind in last.items() if kind != "clear" and scope.owns(where[p[0]])}
    assert len(w2_pairs) >= 2, "w2 held open conflicts when it died"
    # 1. every pair w2 had open is announced again by the survivor, within a stated gap
    gaps = []
    for pair in sorted(w2_pairs, key=str):
        first = min((k for k, a in survivor if k >= k_kill and (a.ownship_id, a.obstacle_id) == pair), default=None)
        assert first is not None, f"{pair} was never announced again"
        gaps.append(first - k_kill)
    assert max(gaps) <= 2, gaps  # cycles: the kill's cycle applies the new live set, the next holds the states
    # those w1 already held (its halo) are re-announced at once as open, not as new transitions
    re = [a for _, a in survivor if a.detail.startswith("re-announced")]
    assert re and all(a.kind == "violation" for a in re)
    assert mons["w1"].counters["reannounced"] == len(re)
    # 2. and every one of them is cleared by the survivor when the single monitor clears it (or up to
    # min_dwell later: a pair found again from fresh tracks entered its state at the takeover)
    for pair in w2_pairs:
        t_single = max(a.eval_time_ns for a in single if (a.ownship_id, a.obstacle_id) == pair and a.kind == "clear")
        t_surv = [a.eval_time_ns for _, a in survivor if (a.ownship_id, a.obstacle_id) == pair and a.kind == "clear"]
        assert t_surv and 0 <= max(t_surv) - t_single <= 1.0 * S + PERIOD * S
    # 3. pairs that stayed with w1 are exactly the single monitor's, before and after the kill
    by_w2 = {(a.ownship_id, a.obstacle_id) for _, a in per_worker["w2"]}
    mine = {(a.ownship_id, a.obstacle_id) for _, a in survivor} - w2_pairs - by_w2
    assert mine
    assert _pair_alerts([a for a in single if (a.ownship_id, a.obstacle_id) in mine]) == _pair_alerts(
        [a for _, a in survivor if (a.ownship_id, a.obstacle_id) in mine]
    )
    took = mons["w1"].takeovers[-1]
    assert took["workers"] == 1 and took["gained"] > 0 and took["lost"] == 0
    assert t_kill > 0


def test_a_killed_workers_conflicts_nobody_finds_again_are_cleared() -> None:
    """The vehicles of the dead worker's regions fall silent with it: the survivor re-announces the conflicts
    it held, clears them when their tracks expire, and clears those it never held after the grace."""
    traffic = make_traffic(FRAME, t_meet=3.5, spread_m=10_000.0)
    workers, kill_at, grace = ["w1", "w2"], 3.8, 1.0
    regions = airspace_regions(FRAME, RANGE)
    scope = TileScope("w2", "tiled", FRAME, regions, 500.0)
    scope.update(workers)
    ids, pos, _ = traffic.positions(kill_at)
    silenced = {v for v, p in zip(ids, pos, strict=True) if scope.owns(p)}
    single, per_worker, _ = _run(traffic, workers, 6.5, kill=(kill_at, "w2"), silenced=silenced, grace_s=grace)
    t_kill = T0 + int(round(kill_at / PERIOD) * PERIOD * S)
    last: dict[tuple[str, str | None], str] = {}
    for a in sorted((a for _, a in per_worker["w2"]), key=lambda a: a.eval_time_ns):
        if a.kind != "assumption_violated":  # a link event, not the pair's conflict state
            last[(a.ownship_id, a.obstacle_id)] = a.kind
    left_open = {p for p, kind in last.items() if kind != "clear"}
    assert len(left_open) >= 2, "w2 had open conflicts when it died"
    survivor = [a for _, a in per_worker["w1"] if a.eval_time_ns >= t_kill and a.kind != "assumption_violated"]
    orphan_clears = []
    for pair in left_open:
        after = [a for a in survivor if (a.ownship_id, a.obstacle_id) == pair]
        assert after and after[-1].kind == "clear", (pair, [a.kind for a in after])
        if len(after) == 1:  # never held by w1: not re-announced, cleared by the ledger after the grace
            orphan_clears.append(after[0])
    assert orphan_clears, "no conflict of w2 was outside w1's halo: the case is not exercised"
    for a in orphan_clears:
        assert "which left" in a.detail and "w2" in a.detail
        assert t_kill + grace * S <= a.eval_time_ns <= t_kill + (grace + 2 * PERIOD) * S
    # each pair's clear went out once
    clears = Counter((a.ownship_id, a.obstacle_id) for a in survivor if a.kind == "clear")
    assert all(clears[p] == 1 for p in left_open)
    assert single  # the single monitor saw the same traffic (its own alerts are not compared here)


def test_scope_partitions_the_airspace_and_covers_the_interaction_distance() -> None:
    regions = airspace_regions(FRAME, RANGE)
    ws = ["a", "b", "c", "d"]
    scopes = {w: TileScope(w, "x", FRAME, regions, 500.0) for w in ws}
    for s in scopes.values():
        s.update(ws)
    owned = [r for s in scopes.values() for r in s.owned]
    assert sorted(owned) == sorted(regions)  # each region exactly once
    assert all(len(s.owned) >= len(regions) // 8 for s in scopes.values())  # rendezvous spreads them
    # every tile next to an owned one (1 ring covers 500 m at res 8) is owned or in the halo
    s = scopes["a"]
    some = sorted(s.owned)[0]
    for t in list(h3.cell_to_children(some, TILE_RES))[::17]:
        for n in h3.grid_disk(t, s.halo_rings):
            if region_of(n) in s.regions:
                assert region_of(n) in s.owned or n in s.halo
    # a worker leaving moves only its own regions
    before = {r: rendezvous_owner(r, ws) for r in regions}
    after = {r: rendezvous_owner(r, ["a", "b", "c"]) for r in regions}
    assert all(after[r] == before[r] for r in regions if before[r] != "d")


def test_a_worker_subscribes_per_region_and_drops_the_tiles_outside_its_halo() -> None:
    from utm.monitor.workers import ScopedQueue

    regions = airspace_regions(FRAME, RANGE)
    ws = ["a", "b", "c", "d"]
    s = TileScope("a", "x", FRAME, regions, 500.0)
    s.update(ws)
    assert s.halo and s.halo_regions == {region_of(t) for t in s.halo} and not s.halo_regions & s.owned
    # one key expression per region it needs, never per halo tile: at most the airspace's regions
    assert s.key_exprs() == {keys.inputs_in_region("x", r) for r in s.owned | s.halo_regions}
    assert len(s.key_exprs()) <= len(regions) < len(s.halo)
    bus = InMemoryBus()
    q = ScopedQueue(100, s.wants)
    for k in s.key_exprs():
        bus.subscribe(k, samples=q)
    halo_region = sorted(s.halo_regions)[0]
    in_halo = sorted(t for t in s.halo if region_of(t) == halo_region)[0]
    outside = sorted(str(t) for t in h3.cell_to_children(halo_region, TILE_RES) if str(t) not in s.halo)[0]
    owned_tile = str(next(iter(h3.cell_to_children(sorted(s.owned)[0], TILE_RES))))
    far = next(r for r in regions if r not in s.owned | s.halo_regions)
    far_tile = str(next(iter(h3.cell_to_children(far, TILE_RES))))
    bogus = f"utm/v3/x/state/op/{sorted(s.owned)[0]}/nothex/v"  # owned region, bad tile: kept, decoding refuses it
    for key in (
        keys.state_key_v3("x", "op", owned_tile, "v1"),
        keys.batch_key_v3("x", "op", in_halo, "f"),
        keys.state_key_v3("x", "op", outside, "v2"),
        keys.state_key_v3("x", "op", far_tile, "v3"),  # a region it does not subscribe to: never delivered
        bogus,
    ):
        bus.publisher(key).put(b"{}")
    got = [r.key for r in q.drain()]
    assert got == [keys.state_key_v3("x", "op", owned_tile, "v1"), keys.batch_key_v3("x", "op", in_halo, "f"), bogus]
    assert q.outside == 1 and q.dropped == 0
    # the same through a worker's monitor, on moving traffic: the metric counts what it dropped
    _, _, mons = _run(make_traffic(FRAME, spread_m=10_000.0), ["w1", "w2", "w3"], seconds=1.0)
    for m in mons.values():
        assert m.tiles is not None and len(m._tile_subs) == len(m.tiles.owned | m.tiles.halo_regions)
        text = m.metrics_text()
        assert f"utm_monitor_worker_subscriptions {float(len(m._tile_subs))}" in text
    assert sum(m._tile_queue.outside for m in mons.values()) > 0  # type: ignore[attr-defined]


def test_the_ledger_clears_only_what_a_departed_worker_published_last_and_nobody_since() -> None:
    from utm.monitor.workers import OpenLedger

    def alert(kind: str, own: str, obs: str) -> Alert:
        return Alert(f"{kind}{own}{obs}", kind, own, obs, 1.0, 2.0, 2.0, None, 0.0, 0.0, 1)  # type: ignore[arg-type]

    led = OpenLedger(grace_s=1.0)
    pairs = [(f"a{i}", f"b{i}") for i in range(40)]
    for own, obs in pairs:
        led.observe(alert("violation", own, obs), f"k/{own}/{obs}", "dead", T0)
    led.observe(alert("advisory", "x", "y"), "k/x/y", "alive", T0)
    led.observe(alert("clear", "a0", "b0"), "k/a0/b0", "dead", T0 + 1)  # closed before the leave
    led.observe(alert("assumption_violated", "a1", "b1"), "k/a1/b1", "alive", T0 + 2)  # changes nothing
    led.left("dead", T0 + 10)
    led.observe(alert("violation", "a2", "b2"), "k/a2/b2", "alive", T0 + 20)  # re-announced after the leave
    assert led.departed_publisher(("a3", "b3"), frozenset({"alive", "me"})) == "dead"
    assert led.departed_publisher(("a2", "b2"), frozenset({"alive", "me"})) is None
    live = frozenset({"alive", "me"})
    assert led.orphans("me", live, T0 + 10 + int(0.9 * S)) == []  # within the grace
    due = T0 + 10 + S
    mine = led.orphans("me", live, due)
    # every other worker's share is with it; the ledger keeps only "me"'s until their clears are observed
    theirs = OpenLedger(grace_s=1.0)
    for own, obs in pairs:
        theirs.observe(alert("violation", own, obs), f"k/{own}/{obs}", "dead", T0)
    theirs.observe(alert("clear", "a0", "b0"), "k/a0/b0", "dead", T0 + 1)
    theirs.left("dead", T0 + 10)
    theirs.observe(alert("violation", "a2", "b2"), "k/a2/b2", "alive", T0 + 20)
    other = theirs.orphans("alive", live, due)
    cleared = sorted((a.ownship_id, a.obstacle_id) for a in mine + other)
    assert cleared == sorted(p for p in pairs if p not in {("a0", "b0"), ("a2", "b2")})  # each exactly once
    assert mine and other and all(a.kind == "clear" and a.eval_time_ns == due for a in mine + other)
    assert all(led.key_of((a.ownship_id, a.obstacle_id)) == f"k/{a.ownship_id}/{a.obstacle_id}" for a in mine)
    assert led.orphans("me", live, due + S) == []  # once


def test_a_worker_that_stalled_for_its_lease_re_announces_its_open_conflicts() -> None:
    """Stopped for longer than its lease, a worker was taken for dead: the others' ledgers would clear what it
    published.  At its first cycle after the stall it announces its open conflicts again."""
    traffic = make_traffic(FRAME, t_meet=3.5, spread_m=10_000.0)
    clock = Clock()
    bus = InMemoryBus(clock)
    snap = RegistrySnapshot(tuple(traffic.vehicles), tuple(traffic.certificates))
    dist = derive(_config(), snap, T0, max_held_age_s=2.0, period_s=PERIOD).distance_m
    scope = TileScope("w1", "tiled", FRAME, airspace_regions(FRAME, RANGE), dist)
    mon = Monitor(
        MonitorEngine(_config()),
        bus,
        StaticRegistry(snap),
        _service("tiled"),
        clock,
        tiles=scope,
        live=Live({"w1"}),
        interaction_distance_m=dist,
        stall_s=1.0,
    )
    mon.start(thread=False)
    pubs: dict[str, object] = {}
    out: list[tuple[int, Alert]] = []
    stalled = range(round(2.6 / PERIOD), round(3.8 / PERIOD))  # 1.2 s without a cycle (stopped, say)
    for k in range(round(5.5 / PERIOD)):
        send = T0 + int(k * PERIOD * S)
        clock.now = send + int(0.05 * S)
        for key, payload in publications("one", "tiled", traffic.states(k * PERIOD, k, send)):
            pub = pubs.get(key)
            if pub is None:
                pub = pubs[key] = bus.publisher(key)
            pub.put(payload)  # type: ignore[attr-defined]
        clock.now = send + int(0.08 * S)
        if k not in stalled:
            out += [(k, a) for a in mon.step()]
    before: dict[tuple[str, str | None], str] = {}
    for k, a in out:
        if k < stalled.start and a.kind != "assumption_violated":
            before[(a.ownship_id, a.obstacle_id)] = a.kind
    open_before = {p for p, kind in before.items() if kind != "clear"}
    assert len(open_before) >= 2
    first = [a for k, a in out if k == stalled.stop]
    again = {(a.ownship_id, a.obstacle_id) for a in first if "after a stall of 1.3 s" in a.detail}  # + 1 period
    moved = {(a.ownship_id, a.obstacle_id) for a in first if "after a stall" not in a.detail}
    assert open_before <= again | moved and again  # every open one out again at once (or its new transition)
    assert mon.counters["stalls"] == 1
    text = mon.metrics_text()
    assert "utm_monitor_worker_stalls_total 1.0" in text and "utm_monitor_outbox_pending 0.0" in text
    assert f"utm_monitor_worker_ledger_open {float(len(mon._ledger or []))}" in text
    assert not [a for k, a in out if k > stalled.stop and "after a stall" in a.detail]  # once
