"""Tiles of key space v3: H3 cells, the ring count that covers a distance, and the v3 keys."""

from __future__ import annotations

import math

import h3
import numpy as np
import pytest

from utm.monitor import MonitorConfig
from utm.monitor.tiles import interaction_distance
from utm.wire import keys
from utm.wire.keys import InvalidKeyError
from utm.wire.tiles import REGION_RES, TILE_RES, region_of, rings_for, split_by_tile, tile_of

EARTH_R = 6_371_008.8


def _destination(lat: float, lon: float, bearing: float, dist: float) -> tuple[float, float]:
    """Great-circle destination (deg) from (lat, lon) after ``dist`` m on ``bearing`` (rad)."""
    p1, l1, d = math.radians(lat), math.radians(lon), dist / EARTH_R
    p2 = math.asin(math.sin(p1) * math.cos(d) + math.cos(p1) * math.sin(d) * math.cos(bearing))
    l2 = l1 + math.atan2(math.sin(bearing) * math.sin(d) * math.cos(p1), math.cos(d) - math.sin(p1) * math.sin(p2))
    return math.degrees(p2), (math.degrees(l2) + 540) % 360 - 180


@pytest.mark.parametrize("lat0", [0.0, 47.0, 64.0, -33.9])
@pytest.mark.parametrize("distance", [300.0, 900.0, 2500.0])
def test_k_rings_hold_every_point_within_the_distance(lat0: float, distance: float) -> None:
    """Sampled: from points inside a tile, every point ``distance`` away lies in its ``rings_for`` disk."""
    rng = np.random.default_rng(int(abs(lat0) * 10 + distance))
    for _ in range(12):
        lat, lon = lat0 + rng.uniform(-1, 1), rng.uniform(-170, 170)
        t = tile_of(lat, lon)
        k = rings_for(distance, [t])
        disk = set(h3.grid_disk(t, k))
        boundary = h3.cell_to_boundary(t)
        for _ in range(30):  # points on the tile's boundary are the worst case; then any bearing
            (la1, lo1), (la2, lo2) = boundary[rng.integers(len(boundary))], boundary[rng.integers(len(boundary))]
            f = rng.uniform()
            la, lo = la1 + f * (la2 - la1), lo1 + f * (lo2 - lo1)
            dl, dlo = _destination(la, lo, rng.uniform(0, 2 * math.pi), distance)
            assert tile_of(dl, dlo) in disk


def test_ring_count_is_not_wasteful() -> None:
    t = tile_of(47.0, 8.0)
    assert rings_for(0.0, [t]) == 1
    assert rings_for(500.0, [t]) == 1  # res 8: a ring is about 0.9 km across
    assert rings_for(5000.0, [t]) <= 8
    with pytest.raises(ValueError):
        rings_for(float("nan"), [t])


def test_v3_keys_round_trip_and_refuse_bad_tiles() -> None:
    t = tile_of(47.3769, 8.5417)
    assert h3.get_resolution(t) == TILE_RES and h3.get_resolution(region_of(t)) == REGION_RES
    k = keys.state_key_v3("zurich", "acme", t, "uav-1")
    assert k == f"utm/v3/zurich/state/acme/{region_of(t)}/{t}/uav-1"
    p = keys.parse_key(k)
    assert (p.kind, p.operator, p.ids, p.tile) == ("state", "acme", ("uav-1",), t)
    b = keys.parse_key(keys.batch_key_v3("zurich", "acme", t, "gw"))
    assert (b.kind, b.ids, b.tile) == ("batch", ("gw",), t)
    assert keys.parse_key(keys.state_key("zurich", "acme", "uav-1")).tile is None  # v2 unchanged
    # the operator stays the chunk after the kind: the router's per-operator rule covers v3 too
    assert k.startswith("utm/v3/zurich/state/acme/")
    coarse = h3.cell_to_parent(t, 7)
    other_region = region_of(tile_of(40.0, -3.0))
    for bad in (
        f"utm/v3/zurich/state/acme/{region_of(t)}/{coarse}/uav-1",  # wrong resolution
        f"utm/v3/zurich/state/acme/{other_region}/{t}/uav-1",  # region is not the tile's parent
        f"utm/v3/zurich/state/acme/{region_of(t)}/{t}",  # missing id
        f"utm/v3/zurich/alerts/acme/{region_of(t)}/{t}/x",  # only inputs are tiled
        f"utm/v3/zurich/state/acme/{region_of(t)}/nothex/uav-1",
    ):
        with pytest.raises(InvalidKeyError):
            keys.parse_key(bad)
    with pytest.raises(InvalidKeyError):
        keys.state_key_v3("zurich", "acme", coarse, "uav-1")
    with pytest.raises(InvalidKeyError):
        keys.worker_token("zurich", "a/b")


def test_subscriptions_match_exactly_their_tiles() -> None:
    import zenoh

    t = tile_of(47.0, 8.0)
    n = next(iter(set(h3.grid_ring(t, 1))))
    state = keys.state_key_v3("a", "op", t, "v")
    batch = keys.batch_key_v3("a", "op", t, "f")
    assert zenoh.KeyExpr(keys.inputs_in_tile("a", t)).intersects(zenoh.KeyExpr(state))
    assert zenoh.KeyExpr(keys.inputs_in_tile("a", t)).intersects(zenoh.KeyExpr(batch))
    assert not zenoh.KeyExpr(keys.inputs_in_tile("a", n)).intersects(zenoh.KeyExpr(state))
    assert zenoh.KeyExpr(keys.inputs_in_region("a", region_of(t))).intersects(zenoh.KeyExpr(state))
    assert not zenoh.KeyExpr(keys.inputs_in_region("a", region_of(t))).intersects(
        zenoh.KeyExpr(keys.worker_token("a", "w1"))
    )


def test_split_by_tile_keeps_order() -> None:
    pts = [(47.0, 8.0), (47.1, 8.0), (47.0, 8.0)]
    groups = split_by_tile(["a", "b", "c"], pts)
    assert groups[tile_of(47.0, 8.0)] == ["a", "c"] and groups[tile_of(47.1, 8.0)] == ["b"]


def test_interaction_distance_terms() -> None:
    cfg = MonitorConfig(age_margin_s=0.1)
    d = interaction_distance(cfg, core_m=30.0, max_speed_mps=15.0, min_l=5.0, max_held_age_s=5.0, period_s=0.1)
    r = 30.0 + 2 * 15.0 * 5.1
    adv = r * 1.5
    assert d.threshold_m == pytest.approx(adv * 1.05)
    assert d.distance_m == pytest.approx(adv * 1.05 + 2 * 15.0 / 5.0 + 1.5)
    fixed = interaction_distance(
        MonitorConfig(threshold="fixed", align_ownship_time=False),
        core_m=30.0,
        max_speed_mps=15.0,
        min_l=math.inf,
        max_held_age_s=5.0,
        period_s=0.1,
    )
    assert fixed.threshold_m == pytest.approx(30.0 * 1.5 * 1.05) and fixed.filter_m == 0.0
    with pytest.raises(ValueError):
        interaction_distance(cfg, core_m=-1.0, max_speed_mps=1.0, min_l=1.0, max_held_age_s=1.0, period_s=0.1)
