"""The largest interaction distance, and the run-time check of it (pure: no I/O).

A monitor worker owns regions of tiles (:mod:`utm.wire.tiles`) and must hold
every state that can enter a judgement of a pair whose ownship is in them.
The **interaction distance** ``D`` (m) bounds how far apart, in *held
positions*, two vehicles of a pair the engine can flag (any level, including
the exit thresholds of hysteresis) can be:

    D = max(E(a_max), P_exit) + 2 s_max / l_min + s_max T

- ``E(a_max)``: the largest advisory *exit* threshold (:func:`utm.monitor.alerts.thresholds`)
  of a judged pair.  Under ``held_age`` that is Theorem A' with both held
  ages at the largest held age ``a_max``: ``R = S + b + b_o + v_m (a_max + m) + v_o (a_max + m)``
  with the largest ``S + b + b_o`` of the certificates in force; under ``fixed``
  the largest ``r_s + r_o`` (plus ``v_max`` times the alignment history span:
  an aligned obstacle estimate is up to that old);
- ``P_exit``: the exit threshold of the uncertified proximity (no age enters it);
- ``2 v_max / l_min``: thresholds bound ``||e_o||``, the distance of the
  *filtered* positions ``p + v / l_i``; the held positions can be farther
  apart by ``|v_i - v_j| / l_i <= 2 s_max / l_min``;
- ``s_max T``: travel in one evaluation period ``T``, the time between the
  state that fixes the ownship's tile and the next cycle.

``v_max`` is the largest speed bound (``v_m``, ``v_o``) of a certificate in
force (it scales the age terms of judged pairs only), ``s_max`` the largest
speed of any traffic: the registry's bounds and, for vehicles it does not
know, the plausibility gate's ``plausible_speed_mps`` (150 m/s), and
``a_max`` a deployment setting (``--max-held-age``, default 5 s).
:func:`derive` reads them from a registry snapshot.  A worker
subscribes to every tile within ``D`` of the tiles it owns
(:func:`utm.wire.tiles.rings_for`).  At run time the engine's own search
radius of each cycle (which uses the real held ages and speeds) is checked
against ``D`` (:func:`required_distance`): a cycle that needs more is
counted (``utm_monitor_interaction_exceeded_total``) and logged, because a
pair farther apart than ``D`` across a region border may then not be held
by its ownship's worker.  In practice that is a track older than ``a_max``
(it has raised its ``assumption_violated`` ``stale`` alert already) or a
certificate issued since start with a larger radius: restart the workers,
which derive ``D`` again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from utm.monitor.alerts import proximity_exit, thresholds
from utm.monitor.config import MonitorConfig
from utm.monitor.snapshot import RegistrySnapshot

__all__ = ["InteractionDistance", "derive", "interaction_distance", "required_distance"]


@dataclass(frozen=True)
class InteractionDistance:
    """``distance_m`` and its terms (m, m/s, s), as documented in the module."""

    distance_m: float
    threshold_m: float
    proximity_m: float
    filter_m: float
    travel_m: float
    core_m: float
    max_speed_mps: float
    traffic_speed_mps: float
    min_l: float
    max_held_age_s: float
    period_s: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}


def interaction_distance(
    cfg: MonitorConfig,
    *,
    core_m: float,
    max_speed_mps: float,
    min_l: float,
    max_held_age_s: float,
    period_s: float,
    traffic_speed_mps: float | None = None,
) -> InteractionDistance:
    """``D`` for a configuration and the registry's largest radius, speed and smallest ``l``.

    ``core_m``: the largest ``S + b + b_o`` (``held_age``) or ``r_s + r_o``
    (``fixed``) of the certificates in force; ``min_l`` the smallest ``l``
    of a registered UAV (``inf`` if none); ``traffic_speed_mps`` the
    largest speed of any traffic (default ``max_speed_mps``).
    """
    s_max = max_speed_mps if traffic_speed_mps is None else max(traffic_speed_mps, max_speed_mps)
    for name, v in (("core_m", core_m), ("max_speed_mps", max_speed_mps), ("max_held_age_s", max_held_age_s)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
    if not (period_s > 0 and math.isfinite(period_s)):
        raise ValueError(f"period_s must be finite and > 0, got {period_s!r}")
    if not min_l > 0:
        raise ValueError(f"min_l must be > 0, got {min_l!r}")
    if cfg.threshold == "held_age":
        radius = core_m + 2.0 * max_speed_mps * (max_held_age_s + cfg.age_margin_s)
    else:
        span = cfg.history_depth * cfg.history_step_s if cfg.align_ownship_time else 0.0
        radius = core_m + max_speed_mps * min(max_held_age_s, span)
    threshold = float(thresholds(np.asarray([radius]), cfg)[3][0])
    prox = proximity_exit(cfg)
    filt = 0.0 if math.isinf(min_l) else 2.0 * s_max / min_l
    travel = s_max * period_s
    return InteractionDistance(
        distance_m=max(threshold, prox) + filt + travel,
        threshold_m=threshold,
        proximity_m=prox,
        filter_m=filt,
        travel_m=travel,
        core_m=core_m,
        max_speed_mps=max_speed_mps,
        traffic_speed_mps=s_max,
        min_l=min_l,
        max_held_age_s=max_held_age_s,
        period_s=period_s,
    )


def required_distance(query_radius_m: float, max_speed_mps: float, max_inv_l: float, period_s: float) -> float:
    """Held-position distance one cycle needed: its search radius (filtered positions) plus the two terms of ``D``.

    ``query_radius_m`` is :attr:`utm.monitor.engine.CycleResult.query_radius_m`
    (covers every exit threshold with the real ages), ``max_speed_mps`` the
    fastest active track, ``max_inv_l`` the largest ``1 / l`` of an active UAV.
    """
    return query_radius_m + 2.0 * max_speed_mps * max_inv_l + max_speed_mps * period_s


def _num(*values: float | None) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def derive(
    cfg: MonitorConfig, snapshot: RegistrySnapshot, now_ns: int, *, max_held_age_s: float, period_s: float
) -> InteractionDistance:
    """``D`` from a registry snapshot: its certificates in force, speed bounds and smallest ``l``.

    ``core_m`` is the largest ``r_s + r_o`` in force, which bounds ``S + b + b_o``
    too (both formulas' ``r_e`` contain ``b + b_o``), so one value serves both
    thresholds.  Under ``policy="recompute"`` the radii come from the current
    inputs, not certificates: give the distance explicitly there.
    """
    core = 0.0
    judged_speed = 0.0
    for c in snapshot.certificates:
        if c.revoked or c.valid_from_ns > now_ns or (c.valid_until_ns is not None and c.valid_until_ns <= now_ns):
            continue
        core = max(core, *_num(c.r_s + c.r_o, (c.S or 0.0) + (c.b or 0.0) + (c.b_o or 0.0)))
        judged_speed = max(judged_speed, *_num(c.v_m, c.v_o, 0.0))
    speeds = [cfg.plausible_speed_mps]
    ls = []
    for v in snapshot.vehicles:
        speeds += _num(v.v_m, v.v_o)
        if v.is_uav and v.l is not None and v.l > 0:
            ls.append(float(v.l))
    judged_speed = max([judged_speed, *_num(*(v.v_m for v in snapshot.vehicles), *(v.v_o for v in snapshot.vehicles))])
    return interaction_distance(
        cfg,
        core_m=core,
        max_speed_mps=judged_speed,
        min_l=min(ls) if ls else math.inf,
        max_held_age_s=max_held_age_s,
        period_s=period_s,
        traffic_speed_mps=max(speeds),
    )
