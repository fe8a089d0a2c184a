"""One encounter of an :class:`~utm.paper.batch.EncounterSet` as a sim_agents scenario.

Used to check the batched flyer against :class:`sim_agents.Engine` (same
dynamics, controller, link and radii, one scenario at a time) and as the
baseline of ``bench/bench_montecarlo.py``.  Only straight (constant-velocity)
obstacles have an engine equivalent; pursuit is the batch flyer's own.
"""

from __future__ import annotations

from sim_agents.controller import ControllerGains
from sim_agents.spec import LinkSpec, NoiseSpec, ScenarioSpec, VehicleSpec
from utm.errors import DomainError
from utm.paper.batch import NOISE_CHOICES, STRAIGHT, EncounterSet

__all__ = ["encounter_scenario"]


def encounter_scenario(enc: EncounterSet, m: int, *, seed: int = 0) -> ScenarioSpec:
    """Encounter ``m`` as a two-vehicle :class:`~sim_agents.spec.ScenarioSpec` (radii certified by the engine)."""
    if enc.behaviour[m] != STRAIGHT:
        raise DomainError("behaviour", "only straight obstacles have a sim_agents equivalent")
    model, options = NOISE_CHOICES[int(enc.noise[m])]
    vehicles = []
    for j, (vid, kind) in enumerate((("own", "uav"), ("obs", "obstacle"))):
        p0 = tuple(float(c) for c in enc.p0[m, j])
        v0 = tuple(float(c) for c in enc.v0[m, j])
        goal = tuple(float(c) for c in enc.goal[m, j])
        vehicles.append(
            VehicleSpec(
                id=vid,
                kind=kind,  # type: ignore[arg-type]
                p0=p0,  # type: ignore[arg-type]
                v0=v0,  # type: ignore[arg-type]
                goal=goal if j == 0 else None,  # type: ignore[arg-type]
                radius=float(enc.radius[m, j]),
                l=float(enc.l[m, j]),
                v_m=float(enc.v_m[m, j]),
                motion="controlled" if j == 0 else "constant_velocity",
                v_o=None if j == 0 else float(enc.v_m[m, 1]),
                noise=NoiseSpec(model=model, b=float(enc.b[m, j]), v_b=float(enc.v_b[m, j]), options=options),
                link=LinkSpec(
                    T_s=float(enc.T_s[m, j]),
                    tau_d=float(enc.delay[m, j] * enc.h),
                    theta=float(enc.theta[m, j]),
                    phase=float(enc.phase[m, j] * enc.h),
                    tau_dm=float(enc.tau_dm[m, j]),
                    theta_m=float(enc.theta_m[m, j]),
                ),
            )
        )
    return ScenarioSpec(
        name=f"encounter-{m}",
        vehicles=tuple(vehicles),
        step=enc.h,
        duration=enc.duration,
        seed=seed,
        controller=ControllerGains(k_p=1.0, band=3.0, k_t=0.25),
    )
