"""Regression: on a slow lossy link the fixed radius misses a crossing that the held-age threshold catches.

Constructed case (times in s, ENU metres; everything through the real :class:`MonitorEngine`):

- ownship ``u`` hovers at the origin (``r_m`` 5, ``l`` 5, ``v_m`` 10, ``b`` 0.5), broadcasting every 0.1 s;
- obstacle ``o`` (``r_o`` 2, ``v_o`` 10, ``b_o`` 0.5) flies straight through it along east at 10 m/s,
  ``x(t) = 14 - 10 t``, on a link certified for ``T_s`` 0.5, ``tau_dm`` 0.1, ``theta_m`` 0.1; packets
  1-4 (sent at 0.5 ... 2.0 s) are lost; every other packet arrives 0.05 s after sending;
- the monitor evaluates every 0.1 s (``age_margin_s`` 0.1) and checks links every second.

The formula 1 certificate gives ``r_s + r_o = 10.62`` m.  The last packet before the run puts the held
``||e_o||`` at 12 m and the first after it at 13 m, so a fixed-radius monitor never sees a violation
(nor a link assumption broken: one run of 4 is not statistically clear and the 2.5 s gap is below the
stale bound of 4.1 s) while the bodies overlap from 0.7 s to 2.1 s.  Theorem A' adds the ages.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tests.monitor.helpers import T0, S, certify, obs, obstacle, uav
from utm.monitor import AlertEvent, MonitorConfig, MonitorEngine, RegistrySnapshot, ThresholdMode, VehicleParams

DELAY = 0.05
STEP = 0.1


def _run(
    vs: tuple[VehicleParams, ...],
    pos: Callable[[float], float],
    y: float,
    lost: set[int],
    t_obs: float,
    t_end: float,
    threshold: ThresholdMode,
) -> tuple[list[tuple[float, AlertEvent]], list[tuple[float, float]]]:
    """Alerts with their times, and the true centre distance at each evaluation."""
    cert = certify(vs, "u", "o")
    eng = MonitorEngine(
        MonitorConfig(threshold=threshold, age_margin_s=STEP, min_dwell_s=0.0), RegistrySnapshot(vs, (cert,))
    )
    v_obs = (pos(1.0) - pos(0.0), 0.0, 0.0)
    out: list[tuple[float, AlertEvent]] = []
    truth: list[tuple[float, float]] = []
    t0 = -3.0
    n = round((t_end - t0) / STEP)
    k_obs = {round(float(t) / t_obs) for t in np.arange(t0, t_end, t_obs)}
    for i in range(n):
        t = t0 + i * STEP
        rows = [("u", i, T0 + int(t * S), (0, 0, 100), (0, 0, 0))]
        for k in sorted(k_obs):
            ts = k * t_obs
            if t - STEP < ts <= t + 1e-9 and k not in lost:
                rows.append(("o", k + 1000, T0 + int(ts * S), (pos(ts), y, 100), v_obs))
        eng.ingest(obs(rows, delay_ns=int(DELAY * S)))
        now = T0 + int((t + DELAY + 0.01) * S)
        out += [(t + DELAY + 0.01, a) for a in eng.evaluate(now).alerts]
        if i % 10 == 0:
            out += [(t + DELAY + 0.01, a) for a in eng.check_links(now).alerts]
        truth.append((t + DELAY + 0.01, float(np.hypot(pos(t + DELAY + 0.01), y))))
    return out, truth


def test_slow_lossy_link_crossing_fixed_misses_it_held_age_catches_it() -> None:
    vs = (
        uav("u", r_m=5.0, l=5.0, v_m=10.0, b=0.5, v_b=0.5, T_s=0.1, tau_dm=0.1, theta_m=0.0, b_o=0.5, v_bo=0.5),
        obstacle("o", r_o=2.0, v_o=10.0, T_s=0.5, tau_dm=0.1, theta_m=0.1, b_o=0.5, v_bo=0.5),
    )
    cert = certify(vs, "u", "o")
    assert abs(cert.r_s + cert.r_o - 10.62) < 0.01

    def x(t: float) -> float:
        return 14.0 - 10.0 * t

    lost = {1, 2, 3, 4}
    fixed, truth = _run(vs, x, 0.0, lost, 0.5, 4.0, "fixed")
    contact = next(t for t, d in truth if d < 5.0 + 2.0)  # the bodies overlap: r_m + r_o = 7 m
    assert 0.6 < contact < 0.8
    before = [a for t, a in fixed if t < contact]
    assert [a.kind for a in before] == ["advisory"]  # a proximity advisory only
    assert not [a for _, a in fixed if a.kind in ("violation", "assumption_violated")]  # not even later
    held, _ = _run(vs, x, 0.0, lost, 0.5, 4.0, "held_age")
    first = next(t for t, a in held if a.kind in ("violation", "assumption_violated"))
    assert first < contact
    v = next(a for _, a in held if a.kind == "violation")
    assert v.e_o_norm is not None and v.radius is not None and v.e_o_norm < v.radius
    assert v.r_s == cert.r_s and v.radius > cert.r_s + cert.r_o  # judged against R, reporting the certificate


def test_lossless_pass_fixed_raises_a_violation_the_held_age_threshold_proves_safe() -> None:
    """Case B parameters, lossless link with 0.05 s delay (tau_dm 1 s), a pass 23.5 m abeam at 5 m/s.

    ``r_s + r_o`` = 24.35 m, but with held ages of at most 0.25 s (with the margin) Theorem A' needs only
    ``R <= 19.3 + 10 * 0.25 + 5 * 0.25 = 23.05`` m: the fixed monitor alarms on a pass that Theorem A'
    proves kept the filtered distance above ``S`` (the true distance never below 23.5 m, ``r_m + r_o`` 15 m).
    """
    vs = (uav("u"), obstacle("o", T_s=0.1, tau_dm=1.0, theta_m=0.1))

    def x(t: float) -> float:
        return -15.0 + 5.0 * t

    fixed, truth = _run(vs, x, 23.5, set(), 0.1, 6.0, "fixed")
    held, _ = _run(vs, x, 23.5, set(), 0.1, 6.0, "held_age")
    assert min(d for _, d in truth) >= 23.5 - 1e-9
    assert "violation" in [a.kind for _, a in fixed]
    kinds = [a.kind for _, a in held]
    assert "violation" not in kinds and "advisory" in kinds
