"""The monitor's read-only traffic picture: built only while watched, at most once per period, never raising."""

from __future__ import annotations

import numpy as np
import pytest

from utm.monitor import CertificateRecord, MonitorConfig, MonitorEngine, Observations, RegistrySnapshot, VehicleParams
from utm.monitor.picture import FLAG_COMPLETE, FLAG_STALE, FLAG_UAV, PictureTap, pair_value, take_picture

S = 1_000_000_000
T0 = 1_800_000_000 * S
LINK = {"T_s": 0.1, "tau_dm": 1.0, "theta_m": 0.1, "b_o": 1.0, "v_bo": 1.0}


def _engine() -> MonitorEngine:
    snap = RegistrySnapshot(
        vehicles=(
            VehicleParams("uav", True, radius=5.0, l=5.0, v_m=10.0, b=3.0, v_b=3.0, **LINK),
            VehicleParams("balloon", False, radius=10.0, v_o=5.0, **LINK),
        ),
        certificates=(CertificateRecord("c1", "uav", "balloon", r_s=14.3, r_o=10.0, T_s=0.1, tau_dm=1.0, theta_m=0.1),),
    )
    return MonitorEngine(MonitorConfig(min_dwell_s=0.0), snap)


def _observe(engine: MonitorEngine, t: int, positions: dict[str, tuple[float, float]], seq: int = 0) -> None:
    ids = list(positions)
    pos = np.array([[x, 0.0, 100.0] for x, _ in positions.values()])
    vel = np.array([[v, 0.0, 0.0] for _, v in positions.values()])
    n = len(ids)
    engine.ingest(Observations(ids, np.full(n, seq), np.full(n, t), np.full(n, t + S // 100), pos, vel))


def test_picture_has_tracks_radii_flags_and_the_open_conflict() -> None:
    eng = _engine()
    _observe(eng, T0, {"uav": (0.0, 0.0), "balloon": (20.0, -5.0), "stranger": (500.0, 0.0)})
    eng.evaluate(T0 + S // 10)
    pic = take_picture(eng, T0 + S // 10)
    ids = list(pic.ids[: pic.n_ids])
    k = {vid: int(np.flatnonzero(pic.rows == ids.index(vid))[0]) for vid in ids}
    assert pic.radius[k["uav"]] == 5.0 and pic.radius[k["balloon"]] == 10.0 and np.isnan(pic.radius[k["stranger"]])
    assert pic.r_s_max[k["uav"]] == 14.3 and np.isnan(pic.r_s_max[k["balloon"]])
    assert pic.flags[k["uav"]] & FLAG_UAV and pic.flags[k["uav"]] & FLAG_COMPLETE
    assert not pic.flags[k["stranger"]] & FLAG_COMPLETE and not (pic.flags & FLAG_STALE).any()
    assert pic.conflicts.kind == ("violation",) and pic.conflicts.cert_ids == ("c1",)
    # e_o with the ownship's l: (0 - 20) + (0 - (-5)) / 5 = -19 m
    assert pic.conflicts.e_norm[0] == pytest.approx(19.0)
    v = pair_value(pic, ids.index("uav"), ids.index("balloon"))
    assert v is not None and v.e_norm == pytest.approx(19.0) and v.radius == pytest.approx(24.3)
    assert v.kind == "violation" and v.certificate_id == "c1"
    # a pair the monitor did not evaluate gets the same formula; no certificate, no radius
    far = pair_value(pic, ids.index("uav"), ids.index("stranger"))
    assert far is not None and far.e_norm == pytest.approx(500.0) and np.isnan(far.radius) and far.kind == "clear"
    assert pair_value(pic, ids.index("uav"), ids.index("uav")) is None
    assert pair_value(pic, 0, 99) is None


def test_silent_track_is_stale_then_left_out() -> None:
    eng = _engine()
    _observe(eng, T0, {"uav": (0.0, 0.0)})
    assert not take_picture(eng, T0 + S).flags[0] & FLAG_STALE
    late = take_picture(eng, T0 + 30 * S)
    assert late.flags[0] & FLAG_STALE  # silent 30 s: longer than its certified link allows
    assert len(take_picture(eng, T0 + 61 * S)) == 0  # past track_expiry_s: not shown


def test_tap_builds_only_while_watched_and_once_per_period() -> None:
    eng = _engine()
    _observe(eng, T0, {"uav": (0.0, 0.0)})
    tap = PictureTap(min_interval_s=0.1)
    tap.offer(eng, T0)
    assert tap.latest is None and tap.built == 0
    with tap.watching():
        for k in range(10):
            tap.offer(eng, T0 + k * S // 50)  # every 20 ms
        assert tap.built == 2 and tap.latest is not None and tap.latest.t_ns == T0 + 5 * S // 50
    assert tap.viewers == 0 and tap.latest is None


def test_tap_failure_is_counted_not_raised() -> None:
    tap = PictureTap()
    with tap.watching():
        tap.offer(object(), T0)  # type: ignore[arg-type]  # not an engine: building the picture fails
    assert tap.failed == 1 and tap.latest is None
