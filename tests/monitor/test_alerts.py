"""Classification, hysteresis, transitions, uncertified proximity, expiry, open conflicts.

Ownship-time alignment is off here (tested in test_history.py): each cycle compares same-time estimates.
The threshold is the fixed ``r_s + r_o`` so that levels sit at known multiples of it (held_age: test_held_age.py).
The obstacle jumps between distances from one 0.1 s sample to the next, faster than it can fly: the
plausibility gate (test_anti_lockout.py) is off here.
"""

from __future__ import annotations

from tests.monitor.helpers import T0, S, certify, obs, obstacle, uav
from utm.monitor import AlertEvent, MonitorConfig, MonitorEngine, RegistrySnapshot

VS = (uav("u"), obstacle("o"))
CERT = certify(VS, "u", "o")
R = CERT.r_s + CERT.r_o


def run(eng: MonitorEngine, distances: list[float], step_ns: int = S // 10, start: int = 0) -> list[AlertEvent]:
    """Ownship hovering at the origin, obstacle at ``distances`` on the east axis, one cycle per sample."""
    alerts: list[AlertEvent] = []
    for k, d in enumerate(distances, start=start):
        t = T0 + k * step_ns
        eng.ingest(obs([("u", k, t, (0, 0, 100), (0, 0, 0)), ("o", k, t, (d, 0, 100), (0, 0, 0))], delay_ns=1000))
        alerts += eng.evaluate(t + 2000).alerts
    return alerts


def test_levels_and_one_alert_per_transition() -> None:
    eng = MonitorEngine(
        MonitorConfig(
            threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=0.0, advisory_frac=0.5
        ),
        RegistrySnapshot(VS, (CERT,)),
    )
    dist = [2 * R] * 3 + [1.2 * R] * 3 + [0.8 * R] * 3 + [1.2 * R] * 3 + [3 * R] * 3
    alerts = run(eng, dist)
    assert [a.kind for a in alerts] == ["advisory", "violation", "advisory", "clear"]
    v = alerts[1]
    assert v.ownship_id == "u" and v.obstacle_id == "o" and v.certificate_id == CERT.certificate_id
    assert v.radius == R and v.r_s == CERT.r_s and abs((v.e_o_norm or 0) - 0.8 * R) < 1e-9
    assert v.ownship_data_age_s is not None and abs(v.ownship_data_age_s - 2e-6) < 1e-9
    assert v.eval_time_ns == T0 + 6 * S // 10 + 2000


def test_hovering_at_the_edge_does_not_flood() -> None:
    eng = MonitorEngine(
        MonitorConfig(
            threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=0.0, hysteresis_m=0.5
        ),
        RegistrySnapshot(VS, (CERT,)),
    )
    wobble = [R - 0.1 if k % 2 else R + 0.1 for k in range(40)]
    alerts = run(eng, [R * 1.2, *wobble])
    assert [a.kind for a in alerts] == ["advisory", "violation"]  # entered once, never left


def test_minimum_dwell_delays_only_deescalation() -> None:
    eng = MonitorEngine(
        MonitorConfig(threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=1.0),
        RegistrySnapshot(VS, (CERT,)),
    )
    # 0.1 s per sample: violation at k=1, far away from k=2; clear only after 1 s in state
    alerts = run(eng, [3 * R, 0.5 * R] + [3 * R] * 15)
    kinds = [(a.kind, (a.eval_time_ns - T0) // (S // 10)) for a in alerts]
    assert kinds[0] == ("violation", 1)  # escalation immediate
    assert kinds[1][0] == "clear" and kinds[1][1] == 11


def test_unregistered_vehicle_near_registered_one_is_uncertified() -> None:
    eng = MonitorEngine(
        MonitorConfig(
            threshold="fixed",
            align_ownship_time=False,
            plausibility=False,
            min_dwell_s=0.0,
            uncertified_proximity_m=50.0,
        ),
        RegistrySnapshot(VS, (CERT,)),
    )
    alerts = []
    for k, d in enumerate([200.0, 40.0, 40.0, 300.0]):
        t = T0 + k * S
        eng.ingest(obs([("u", k, t, (0, 0, 100), (0, 0, 0)), ("rogue", k, t, (d, 0, 100), (0, 0, 0))], delay_ns=10))
        alerts += eng.evaluate(t + 20).alerts
    got = sorted((a.kind, a.ownship_id, a.obstacle_id) for a in alerts)
    # both directions: the registered UAV has no certificate against it, and it may be an ownship itself
    assert got == [
        ("clear", "rogue", "u"),
        ("clear", "u", "rogue"),
        ("uncertified", "rogue", "u"),
        ("uncertified", "u", "rogue"),
    ]
    unc = next(a for a in alerts if a.kind == "uncertified" and a.ownship_id == "u")
    assert "rogue is not registered" in unc.detail and unc.radius is None and unc.certificate_id is None


def test_vehicle_registered_later_as_an_obstacle_stops_being_judged_as_an_ownship() -> None:
    """Broadcasts before the registry knows a vehicle: both directions are uncertified.  Once it is
    registered as a non-cooperative obstacle (certificate u <- o), "o <- u" is no pair to judge: it clears."""
    eng = MonitorEngine(
        MonitorConfig(
            threshold="fixed",
            align_ownship_time=False,
            plausibility=False,
            min_dwell_s=0.0,
            uncertified_proximity_m=50.0,
        ),
        RegistrySnapshot((uav("u"),), ()),
    )
    early = run(eng, [40.0] * 3)
    assert sorted((a.kind, a.ownship_id) for a in early) == [("uncertified", "o"), ("uncertified", "u")]
    eng.load_snapshot(RegistrySnapshot(VS, (CERT,)))
    later = run(eng, [40.0] * 3, start=3)
    cleared = [a for a in later if a.ownship_id == "o"]
    assert [a.kind for a in cleared] == ["clear"]
    assert "registered as a non-cooperative obstacle" in cleared[0].detail
    # the real pair is now judged against its certificate (40 m is outside r_s + r_o here)
    assert [(a.kind, a.ownship_id) for a in later if a.ownship_id == "u"] == [("clear", "u")]
    assert [a.ownship_id for a in eng.open_conflicts()] == []


def test_expired_and_revoked_certificates_leave_the_pair_uncertified() -> None:
    expiring = certify(VS, "u", "o", valid_until_ns=T0 + 5 * S // 10)
    for cert in (expiring, certify(VS, "u", "o", revoked=True)):
        eng = MonitorEngine(
            MonitorConfig(threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=0.0),
            RegistrySnapshot(VS, (cert,)),
        )
        alerts = run(eng, [0.5 * R] * 10)
        kinds = [a.kind for a in alerts]
        assert kinds[-1] == "uncertified"
        assert "no certificate in force" in alerts[-1].detail


def test_incomplete_parameters_cannot_be_judged() -> None:
    vs = (uav("u"), obstacle("o", v_o=None))  # type: ignore[arg-type]
    eng = MonitorEngine(
        MonitorConfig(
            threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=0.0, policy="recompute"
        ),
        RegistrySnapshot(vs, ()),
    )
    alerts = run(eng, [10.0])
    assert [a.kind for a in alerts] == ["uncertified"] and "incomplete parameters" in alerts[0].detail


def test_open_conflicts_and_track_expiry() -> None:
    eng = MonitorEngine(
        MonitorConfig(
            threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=0.0, track_expiry_s=2.0
        ),
        RegistrySnapshot(VS, (CERT,)),
    )
    run(eng, [0.5 * R])
    (c,) = eng.open_conflicts()
    assert c.kind == "violation" and c.ownship_id == "u" and c.radius == R
    late = eng.evaluate(T0 + 10 * S)
    assert [a.kind for a in late.alerts] == ["clear"] and "track expired" in late.alerts[0].detail
    assert eng.open_conflicts() == []


def test_same_inputs_same_alerts() -> None:
    dist = [3 * R, 1.3 * R, 0.9 * R, 0.7 * R, 1.6 * R, 3 * R]
    a = run(
        MonitorEngine(
            MonitorConfig(threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=0.0),
            RegistrySnapshot(VS, (CERT,)),
        ),
        dist,
    )
    b = run(
        MonitorEngine(
            MonitorConfig(threshold="fixed", align_ownship_time=False, plausibility=False, min_dwell_s=0.0),
            RegistrySnapshot(VS, (CERT,)),
        ),
        dist,
    )
    assert a == b and len(a) >= 3 and len({x.alert_id for x in a}) == len(a)
