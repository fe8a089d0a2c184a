"""The held-age threshold (Theorem A'): per-pair R with the two ages, its inputs, and a sound candidate search."""

from __future__ import annotations

import dataclasses

import numpy as np

from tests.monitor.helpers import T0, S, certify, obs, obstacle, uav
from utm.core import monitor_threshold, separation_core
from utm.monitor import MonitorConfig, MonitorEngine, RegistrySnapshot
from utm.monitor.candidates import candidate_pairs

VS = (uav("u", l=5.0), obstacle("o"))
CERT = certify(VS, "u", "o")


def _threshold(a_own: float, a_obs: float) -> float:
    # case B: r_m 5, r_o 10, l 5, v_m 10, v_o 5, b 3, b_o 1
    return float(monitor_threshold(separation_core(5.0, 10.0, 15.0 / 5.0), 3.0, 1.0, 10.0, a_own, 5.0, a_obs))


def test_radius_is_theorem_a_prime_with_both_ages_and_the_margin() -> None:
    eng = MonitorEngine(MonitorConfig(age_margin_s=0.1), RegistrySnapshot(VS, (CERT,)))
    # ownship sent 0.2 s before the evaluation, the obstacle 0.7 s before
    eng.ingest(obs([("u", 0, T0 + S // 2, (0, 0, 100), (0, 0, 0))], delay_ns=1000))
    eng.ingest(obs([("o", 0, T0, (30, 0, 100), (0, 0, 0))], delay_ns=1000))
    eng.evaluate(T0 + 7 * S // 10)
    ev = eng._last_eval
    assert ev.judged.tolist() == [True]
    assert abs(float(ev.radius[0]) - _threshold(0.2 + 0.1, 0.7 + 0.1)) < 1e-9
    assert float(ev.r_s[0]) == CERT.r_s  # the certificate's radius is reported beside it
    assert int(ev.obs_send_ns[0]) == T0  # no ownship-time alignment: the latest obstacle estimate


def test_missing_inputs_come_from_the_registry_and_otherwise_leave_the_pair_unjudged() -> None:
    bare = dataclasses.replace(CERT, S=None, b=None, b_o=None, v_m=None, v_o=None)
    eng = MonitorEngine(MonitorConfig(min_dwell_s=0.0), RegistrySnapshot(VS, (bare,)))
    eng.ingest(obs([("u", 0, T0, (0, 0, 100), (0, 0, 0)), ("o", 0, T0, (30, 0, 100), (0, 0, 0))], delay_ns=1))
    eng.evaluate(T0 + S)
    assert abs(float(eng._last_eval.radius[0]) - _threshold(1.0, 1.0)) < 1e-6
    # the obstacle's registry parameters incomplete: nothing to compute R from, so the pair is not judged
    vs = (VS[0], dataclasses.replace(VS[1], v_o=None))
    eng = MonitorEngine(MonitorConfig(min_dwell_s=0.0), RegistrySnapshot(vs, (bare,)))
    eng.ingest(obs([("u", 0, T0, (0, 0, 100), (0, 0, 0)), ("o", 0, T0, (30, 0, 100), (0, 0, 0))], delay_ns=1))
    (alert,) = eng.evaluate(T0 + S).alerts
    assert alert.kind == "uncertified" and not eng._last_eval.judged[0]


def test_an_old_obstacle_broadcast_turns_a_fixed_clear_into_a_held_age_violation() -> None:
    """28 m apart: advisory against r_s + r_o = 24.35 m; with the obstacle's data 2 s old R = 19.3 + 10 m."""
    held = MonitorEngine(MonitorConfig(min_dwell_s=0.0), RegistrySnapshot(VS, (CERT,)))
    fixed = MonitorEngine(MonitorConfig(threshold="fixed", min_dwell_s=0.0), RegistrySnapshot(VS, (CERT,)))
    for e in (held, fixed):
        e.ingest(obs([("o", 0, T0, (28, 0, 100), (0, 0, 0))], delay_ns=1000))
        e.ingest(obs([("u", 0, T0 + 2 * S, (0, 0, 100), (0, 0, 0))], delay_ns=1000))
    assert [a.kind for a in held.evaluate(T0 + 2 * S + 2000).alerts] == ["violation"]
    assert [a.kind for a in fixed.evaluate(T0 + 2 * S + 2000).alerts] == ["advisory"]


def test_weighted_candidates_match_brute_force() -> None:
    rng = np.random.default_rng(3)
    n = 3000
    pts = rng.uniform(0, 2000, size=(n, 3))
    extra = rng.uniform(0, 2.0, size=n)
    extra[rng.choice(n, 20, replace=False)] = rng.uniform(20, 300, size=20)  # a few stale tracks reach far
    base = 25.0
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    for floor in (0.0, 40.0):  # the uncertified proximity: a floor the ages do not raise
        got = {tuple(p) for p in candidate_pairs(pts, base, extra, floor_m=floor).tolist()}
        need = d < np.maximum(floor, base + extra[:, None] + extra[None, :])
        np.fill_diagonal(need, False)
        want = {(i, j) for i, j in np.argwhere(need).tolist() if i < j}
        assert not want - got
        assert all(i < j for i, j in got) and len(got) == len(set(got))
        assert len(got) < 3 * len(want)  # not a blanket radius of base + 2 max(extra)


def test_engine_search_finds_a_pair_only_the_age_terms_bring_under_r() -> None:
    """A stale obstacle far outside every age-free threshold is still a candidate, and violates."""
    vs = (uav("u", l=5.0), obstacle("o", v_o=20.0))
    cert = certify(vs, "u", "o")
    cfg = MonitorConfig(min_dwell_s=0.0, uncertified_proximity_m=10.0)
    eng = MonitorEngine(cfg, RegistrySnapshot(vs, (cert,)))
    eng.ingest(obs([("o", 0, T0, (300, 0, 100), (0, 0, 0))], delay_ns=1000))
    eng.ingest(obs([("u", 0, T0 + 20 * S, (0, 0, 100), (0, 0, 0))], delay_ns=1000))
    res = eng.evaluate(T0 + 20 * S + 2000)
    assert res.candidates == 1 and res.query_radius_m > 300.0
    assert [a.kind for a in res.alerts] == ["violation"]
