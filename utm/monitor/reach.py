"""How far the candidate search must reach: bounds on every pair's exit threshold (m).

The k-d tree query of :mod:`utm.monitor.candidates` must be a sound upper
bound on every threshold a pair can be judged against this cycle.  Under
``threshold="fixed"`` that is the largest ``r_s + r_o`` in force (or
recomputable); under ``held_age`` it is the largest age-free part
``S + b + b_o`` of Theorem A' plus a per-track reach for the age terms
(:func:`age_reach`).  The uncertified proximity is a separate floor: no age
enters it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from utm.monitor.alerts import proximity_exit, thresholds
from utm.monitor.config import MonitorConfig
from utm.monitor.evaluate import max_recomputed_core, max_recomputed_radius, recomputed_row_speed
from utm.monitor.snapshot import CertIndex, ParamTable
from utm.monitor.tracks import TrackTable

__all__ = ["age_reach", "exit_bounds"]


def exit_bounds(
    cfg: MonitorConfig, certs: CertIndex, params: ParamTable, active: npt.NDArray[np.intp], now_ns: int
) -> tuple[float, float]:
    """Largest exit threshold (m) of a judged pair among ``active`` (held_age: without the age terms),
    and the exit threshold of the uncertified proximity."""
    held = cfg.threshold == "held_age"
    if cfg.policy == "certificate":
        idx = certs.in_force(now_ns)
        if held:
            r_max = certs.held_age_core(idx)
        else:
            r_max = float((certs.r_s[idx] + certs.r_o[idx]).max()) if idx.size else 0.0
    else:
        r_max = max_recomputed_core(params, active) if held else max_recomputed_radius(params, active)
    a_exit = float(thresholds(np.asarray([r_max]), cfg)[3][0])
    return a_exit, proximity_exit(cfg)


def age_reach(
    cfg: MonitorConfig,
    certs: CertIndex,
    params: ParamTable,
    tracks: TrackTable,
    active: npt.NDArray[np.intp],
    now_ns: int,
) -> npt.NDArray[np.float64]:
    """Per active track, how far (m) its age terms can raise an exit threshold under held_age.

    Theorem A' adds ``v_m a_own + v_o a_o``; every exit threshold grows at
    most ``(1 + advisory_frac)(1 + hysteresis_frac)`` times as fast as
    ``R`` (:func:`utm.monitor.alerts.thresholds`), so with ``s_k`` bounding
    track ``k``'s ``v_m`` as ownship and ``v_o`` as obstacle (m/s), a pair's
    exit threshold is below the age-free bound plus ``w_a + w_b``,
    ``w_k = c s_k (a_k + age_margin_s)`` with ``a_k`` the age (s) of ``k``'s
    held broadcast (negative ages, clock skew, count as 0).
    """
    if cfg.policy == "certificate":
        speed = certs.row_speed[active] if certs.row_speed.size else np.zeros(active.size)
    else:
        speed = recomputed_row_speed(params, active)
    age = np.maximum((now_ns - tracks.send_ns[active]) * 1e-9, 0.0) + cfg.age_margin_s
    c = (1.0 + cfg.advisory_frac) * (1.0 + cfg.hysteresis_frac)
    return np.asarray(c * speed * age, dtype=np.float64)
