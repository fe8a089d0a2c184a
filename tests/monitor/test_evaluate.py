"""Both directions with different l, candidate search against brute force, both radius policies.

Radii are pinned under ``threshold="fixed"`` (``r_s + r_o``); the held-age threshold is tested in test_held_age.py.
"""

from __future__ import annotations

import numpy as np

from tests.monitor.helpers import T0, S, certify, fleet_of, obs, obstacle, uav
from utm.core import certify_pairs
from utm.monitor import MonitorConfig, MonitorEngine, Observations, RegistrySnapshot
from utm.monitor.candidates import candidate_pairs, inverse_l, query_radius, tree_points


def test_both_directions_use_the_ownship_l() -> None:
    vs = [uav("fast", l=5.0), uav("slow", l=0.5)]
    certs = (certify(vs, "fast", "slow"), certify(vs, "slow", "fast"))
    eng = MonitorEngine(MonitorConfig(threshold="fixed", min_dwell_s=0.0), RegistrySnapshot(tuple(vs), certs))
    p1, v1 = np.array([0.0, 0.0, 100.0]), np.array([2.0, 0.0, 0.0])
    p2, v2 = np.array([30.0, 0.0, 100.0]), np.array([-2.0, 0.0, 0.0])
    eng.ingest(obs([("fast", 0, T0, p1, v1), ("slow", 0, T0, p2, v2)], delay_ns=1000))
    eng.evaluate(T0 + S)
    ev = eng._last_eval
    got = {(eng.tracks.ids[o], eng.tracks.ids[b]): float(e) for o, b, e in zip(ev.own, ev.obs, ev.e_norm, strict=True)}
    # e_o = (p_i - p_j) + (v_i - v_j) / l_i
    assert np.isclose(got[("fast", "slow")], np.linalg.norm(p1 - p2 + (v1 - v2) / 5.0))
    assert np.isclose(got[("slow", "fast")], np.linalg.norm(p2 - p1 + (v2 - v1) / 0.5))
    assert got[("fast", "slow")] == 30.0 - 4.0 / 5.0 and got[("slow", "fast")] == 30.0 - 8.0
    radius = {
        (eng.tracks.ids[o], eng.tracks.ids[b]): float(r) for o, b, r in zip(ev.own, ev.obs, ev.radius, strict=True)
    }
    assert radius[("fast", "slow")] == certs[0].r_s + certs[0].r_o
    assert radius[("slow", "fast")] == certs[1].r_s + certs[1].r_o
    assert radius[("fast", "slow")] != radius[("slow", "fast")]


def test_noncooperative_obstacle_is_never_an_ownship() -> None:
    vs = [uav("u"), obstacle("balloon")]
    eng = MonitorEngine(MonitorConfig(), RegistrySnapshot(tuple(vs), (certify(vs, "u", "balloon"),)))
    eng.ingest(obs([("u", 0, T0, (0, 0, 100), (0, 0, 0)), ("balloon", 0, T0, (20, 0, 100), (0, 0, 0))], delay_ns=1))
    eng.evaluate(T0 + S)
    ev = eng._last_eval
    assert [(eng.tracks.ids[o], eng.tracks.ids[b]) for o, b in zip(ev.own, ev.obs, strict=True)] == [("u", "balloon")]


def test_candidates_match_brute_force_with_heterogeneous_l() -> None:
    rng = np.random.default_rng(7)
    n = 400
    pos = rng.uniform([0, 0, 0], [600, 600, 60], size=(n, 3))
    vel = rng.normal(0, 8, size=(n, 3))
    l = rng.uniform(0.5, 6.0, size=n)
    has_l = rng.random(n) < 0.8
    inv = inverse_l(l, has_l)
    threshold = 40.0
    radius = query_radius(threshold, np.linalg.norm(vel, axis=1), inv, np.ones(n, dtype=bool))
    pairs = {tuple(p) for p in candidate_pairs(tree_points(pos, vel, inv), radius).tolist()}
    e = pos[:, None, :] - pos[None, :, :] + (vel[:, None, :] - vel[None, :, :]) * inv[:, None, None]
    close = np.linalg.norm(e, axis=2) < threshold
    np.fill_diagonal(close, False)
    need = {(min(i, j), max(i, j)) for i, j in np.argwhere(close).tolist()}
    missing = len(need - pairs)
    assert missing == 0
    assert len(pairs) < n * (n - 1) // 2  # and it is not all pairs


def test_recompute_policy_uses_certify_pairs_on_current_inputs() -> None:
    vs = [uav("a", b=1.0), uav("b", l=2.0, v_m=6.0)]
    eng = MonitorEngine(MonitorConfig(policy="recompute", threshold="fixed"), RegistrySnapshot(tuple(vs), ()))
    eng.ingest(obs([("a", 0, T0, (0, 0, 100), (0, 0, 0)), ("b", 0, T0, (40, 0, 100), (0, 0, 0))], delay_ns=1))
    eng.evaluate(T0 + S)
    ev = eng._last_eval
    expected = certify_pairs(fleet_of(vs), [0, 1], [1, 0])
    assert ev.judged.all()
    assert np.array_equal(ev.r_s, expected.result.r_s)
    assert np.array_equal(ev.radius, expected.result.r_s_plus_r_o)
    assert (ev.cert == -1).all()  # no certificate, the radius is the recomputed one


def test_far_apart_vehicles_form_no_candidates() -> None:
    n = 2000
    vs = tuple(uav(f"u{k}") for k in range(n))
    eng = MonitorEngine(MonitorConfig(uncertified_proximity_m=10.0), RegistrySnapshot(vs, ()))
    grid = np.column_stack([np.arange(n) % 50 * 500.0, np.arange(n) // 50 * 500.0, np.full(n, 100.0)])
    z = np.zeros(n, dtype=np.int64)
    eng.ingest(Observations([v.vehicle_id for v in vs], z, z + T0, z + T0 + 1, grid, np.zeros((n, 3))))
    res = eng.evaluate(T0 + S)
    assert res.candidates == 0 and res.alerts == [] and res.active == n
