"""Resolved scenario: the typed, validated description the engine flies.

A scenario file (:mod:`sim_agents.scenario`) is parsed into these frozen
dataclasses; every check happens here, so a bad file is refused with a
:class:`utm.errors.DomainError` naming the field before anything runs.
Units: metres, seconds, m/s; positions in the airspace's ENU frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from sim_agents.controller import ControllerGains
from sim_agents.noise import NOISE_MODELS
from utm.errors import DomainError

__all__ = [
    "AVOIDS",
    "KINDS",
    "MOTIONS",
    "RADIUS_POLICIES",
    "AirspaceSpec",
    "LinkSpec",
    "NoiseSpec",
    "ScenarioSpec",
    "VehicleSpec",
]

Kind = Literal["uav", "obstacle"]
Motion = Literal["controlled", "constant_velocity"]
Avoids = Literal["all", "none", "uav", "obstacle"]
RadiusPolicy = Literal["pair", "uniform"]
KINDS: tuple[str, ...] = ("uav", "obstacle")
MOTIONS: tuple[str, ...] = ("controlled", "constant_velocity")
AVOIDS: tuple[str, ...] = ("all", "none", "uav", "obstacle")
RADIUS_POLICIES: tuple[str, ...] = ("pair", "uniform")

Vec3 = tuple[float, float, float]


def _finite(name: str, value: float, *, lo: float | None = None, strict: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise DomainError(name, f"not a number: {value!r}") from None
    if not math.isfinite(x):
        raise DomainError(name, f"must be finite, got {value!r}")
    if lo is not None and (x <= lo if strict else x < lo):
        raise DomainError(name, f"must be {'>' if strict else '>='} {lo}, got {x!r}")
    return x


def _vec3(name: str, value: object) -> Vec3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise DomainError(name, f"must be a list of 3 numbers, got {value!r}")
    x, y, z = (_finite(name, float(c)) for c in value)
    return (x, y, z)


def _choice(name: str, value: object, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise DomainError(name, f"must be one of {allowed}, got {value!r}")
    return str(value)


@dataclass(frozen=True)
class NoiseSpec:
    """Navigation noise of one vehicle (Assumption 1): model name, bounds ``b`` (m), ``v_b`` (m/s), options.

    The same process is the vehicle's own estimate error and the error of
    what it broadcasts, so as a broadcaster its ``b_o = b`` and ``v_bo = v_b``.
    """

    model: str = "zero"
    b: float = 0.0
    v_b: float = 0.0
    options: tuple[tuple[str, object], ...] = ()

    def __post_init__(self) -> None:
        _choice("noise.model", self.model, tuple(NOISE_MODELS))
        _finite("noise.b", self.b, lo=0.0)
        _finite("noise.v_b", self.v_b, lo=0.0)


@dataclass(frozen=True)
class LinkSpec:
    """The vehicle's broadcast link (Assumption 2), as injected and as declared for certification.

    ``T_s`` (s) interval, ``tau_d`` (s) delay, ``theta`` loss probability,
    ``phase`` (s) offset of the schedule in ``[0, T_s)``.  ``tau_dm`` and
    ``theta_m`` are the declared bounds the radius is certified with
    (default: the injected values).
    """

    T_s: float = 0.01
    tau_d: float = 0.0
    theta: float = 0.0
    phase: float = 0.0
    tau_dm: float | None = None
    theta_m: float | None = None

    def __post_init__(self) -> None:
        _finite("link.T_s", self.T_s, lo=0.0, strict=True)
        _finite("link.tau_d", self.tau_d, lo=0.0)
        theta = _finite("link.theta", self.theta, lo=0.0)
        if theta > 1:
            raise DomainError("link.theta", f"must be <= 1, got {theta!r}")
        phase = _finite("link.phase", self.phase, lo=0.0)
        if phase >= self.T_s:
            raise DomainError("link.phase", f"must be < T_s = {self.T_s}, got {phase!r}")
        if self.tau_dm is not None:
            _finite("link.tau_dm", self.tau_dm, lo=0.0)
        if self.theta_m is not None and not (0 <= _finite("link.theta_m", self.theta_m) < 1):
            raise DomainError("link.theta_m", f"must be in [0, 1), got {self.theta_m!r}")

    @property
    def declared_tau_dm(self) -> float:
        """Delay bound used for the radius (s)."""
        return self.tau_d if self.tau_dm is None else self.tau_dm

    @property
    def declared_theta_m(self) -> float:
        """Loss bound used for the radius."""
        return self.theta if self.theta_m is None else self.theta_m


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle of a scenario.

    ``radius`` is ``r_m`` for an ownship and ``r_o`` as an obstacle (m).
    ``motion = "controlled"`` flies :mod:`sim_agents.controller` toward
    ``goal`` avoiding the vehicles selected by ``avoids``;
    ``"constant_velocity"`` keeps ``v0``.  ``v_o`` is the declared bound on
    ``||xi_o'||`` others certify against; ``None`` derives it (``||v0||``
    for constant velocity, :func:`utm.core.filtered_rate_bound` for a
    controlled vehicle).
    """

    id: str
    kind: Kind
    p0: Vec3
    v0: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 1.0
    l: float = 5.0
    v_m: float = 10.0
    motion: Motion = "controlled"
    goal: Vec3 | None = None
    avoids: Avoids = "all"
    v_o: float | None = None
    fleet: str = "sim"
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    link: LinkSpec = field(default_factory=LinkSpec)

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise DomainError("id", f"must be a non-empty string, got {self.id!r}")
        _choice(f"{self.id}.kind", self.kind, KINDS)
        _choice(f"{self.id}.motion", self.motion, MOTIONS)
        _choice(f"{self.id}.avoids", self.avoids, AVOIDS)
        _finite(f"{self.id}.radius", self.radius, lo=0.0)
        _finite(f"{self.id}.l", self.l, lo=0.0, strict=True)
        _finite(f"{self.id}.v_m", self.v_m, lo=0.0)
        if self.v_o is not None:
            _finite(f"{self.id}.v_o", self.v_o, lo=0.0)
        if self.motion == "controlled" and math.hypot(*self.v0) > self.v_m * (1 + 1e-9):
            # Proposition 1 needs ||v(0)|| <= v_m for ||v(t)|| <= v_m.
            raise DomainError(f"{self.id}.v0", f"||v0|| = {math.hypot(*self.v0):.6g} exceeds v_m = {self.v_m}")

    @property
    def target(self) -> Vec3:
        """Where a controlled vehicle goes: ``goal``, or hover at ``p0``."""
        return self.p0 if self.goal is None else self.goal


@dataclass(frozen=True)
class AirspaceSpec:
    """Name (a key chunk) and ENU origin (WGS84 deg, deg, m) of the scenario's airspace."""

    name: str = "sim"
    lat0: float = 0.0
    lon0: float = 0.0
    alt0: float = 0.0


@dataclass(frozen=True)
class ScenarioSpec:
    """A whole scenario: vehicles, step ``step`` (s), ``duration`` (s), seed, controller gains.

    ``radius_policy``: ``"pair"`` gives each directed pair its own Theorem 2
    radius; ``"uniform"`` gives each ownship one radius, the largest over the
    vehicles it avoids (Theorem 4's single ``r_s`` with a common bound ``v_o``).
    """

    name: str
    vehicles: tuple[VehicleSpec, ...]
    step: float = 0.01
    duration: float = 30.0
    seed: int = 0
    airspace: AirspaceSpec = field(default_factory=AirspaceSpec)
    controller: ControllerGains = field(default_factory=ControllerGains)
    radius_policy: RadiusPolicy = "pair"
    description: str = ""
    case: str | None = None

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise DomainError("vehicles", "a scenario needs at least one vehicle")
        ids = [v.id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise DomainError("vehicles", f"duplicate ids {dup}")
        step = _finite("step", self.step, lo=0.0, strict=True)
        duration = _finite("duration", self.duration, lo=0.0)
        if abs(duration / step - round(duration / step)) > 1e-9:
            raise DomainError("duration", f"must be a whole number of steps ({step} s)")
        for v in self.vehicles:
            for name, value in (("T_s", v.link.T_s), ("phase", v.link.phase)):
                if abs(value / step - round(value / step)) > 1e-9:
                    raise DomainError(f"{v.id}.link.{name}", f"{value} s is not a whole number of steps ({step} s)")
        _choice("radius_policy", self.radius_policy, RADIUS_POLICIES)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise DomainError("seed", f"must be an integer >= 0, got {self.seed!r}")

    @property
    def n_steps(self) -> int:
        """Steps of ``step`` seconds in ``duration``."""
        return round(self.duration / self.step)

    def index(self, vehicle_id: str) -> int:
        """Position of ``vehicle_id`` in :attr:`vehicles`."""
        for i, v in enumerate(self.vehicles):
            if v.id == vehicle_id:
                return i
        raise DomainError("vehicle_id", f"{vehicle_id!r} is not in scenario {self.name!r}")
