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
from utm.core import FORMULA_NAME, FORMULAS
from utm.errors import DomainError

__all__ = [
    "AVOIDS",
    "KINDS",
    "LOSS_MODELS",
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
LossKind = Literal["bernoulli", "gilbert-elliott"]
KINDS: tuple[str, ...] = ("uav", "obstacle")
MOTIONS: tuple[str, ...] = ("controlled", "constant_velocity")
AVOIDS: tuple[str, ...] = ("all", "none", "uav", "obstacle")
RADIUS_POLICIES: tuple[str, ...] = ("pair", "uniform")
LOSS_MODELS: tuple[str, ...] = ("bernoulli", "gilbert-elliott")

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


def _probability(name: str, value: float) -> float:
    x = _finite(name, value, lo=0.0)
    if x > 1:
        raise DomainError(name, f"must be <= 1, got {x!r}")
    return x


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

    ``T_s`` (s) interval, ``tau_d`` (s) smallest transport delay, ``jitter``
    (s): each packet's delay is uniform in ``[tau_d, tau_d + jitter]``;
    ``phase`` (s) offset of the schedule in ``[0, T_s)``.  Loss:
    ``loss = "bernoulli"`` loses each packet with ``theta``, independently;
    ``loss = "gilbert-elliott"`` is the burst channel of
    :func:`utm.core.run_probability_gilbert_elliott` with ``p_gb``, ``p_bg``,
    ``loss_good``, ``loss_bad`` (all four required, ``theta`` must stay 0).
    ``tau_dm`` and ``theta_m`` are the declared bounds the radius is
    certified with (default: ``tau_d + jitter`` and :attr:`worst_loss`).
    """

    T_s: float = 0.01
    tau_d: float = 0.0
    theta: float = 0.0
    phase: float = 0.0
    tau_dm: float | None = None
    theta_m: float | None = None
    jitter: float = 0.0
    loss: LossKind = "bernoulli"
    p_gb: float | None = None
    p_bg: float | None = None
    loss_good: float | None = None
    loss_bad: float | None = None

    def __post_init__(self) -> None:
        _finite("link.T_s", self.T_s, lo=0.0, strict=True)
        _finite("link.tau_d", self.tau_d, lo=0.0)
        _finite("link.jitter", self.jitter, lo=0.0)
        _probability("link.theta", self.theta)
        phase = _finite("link.phase", self.phase, lo=0.0)
        if phase >= self.T_s:
            raise DomainError("link.phase", f"must be < T_s = {self.T_s}, got {phase!r}")
        if self.tau_dm is not None:
            _finite("link.tau_dm", self.tau_dm, lo=0.0)
        if self.theta_m is not None and not (0 <= _finite("link.theta_m", self.theta_m) < 1):
            raise DomainError("link.theta_m", f"must be in [0, 1), got {self.theta_m!r}")
        _choice("link.loss", self.loss, LOSS_MODELS)
        ge = {"p_gb": self.p_gb, "p_bg": self.p_bg, "loss_good": self.loss_good, "loss_bad": self.loss_bad}
        if self.loss == "bernoulli":
            given = sorted(k for k, v in ge.items() if v is not None)
            if given:
                raise DomainError(f"link.{given[0]}", 'is a gilbert-elliott parameter; set loss = "gilbert-elliott"')
            return
        if self.theta != 0:
            raise DomainError(
                "link.theta", "is the bernoulli loss; a gilbert-elliott link has p_gb, p_bg, loss_good, loss_bad"
            )
        for name, value in ge.items():
            if value is None:
                raise DomainError(f"link.{name}", "is required for a gilbert-elliott link")
            _probability(f"link.{name}", value)
        if (self.p_gb or 0.0) + (self.p_bg or 0.0) == 0:
            raise DomainError("link.p_bg", "p_gb + p_bg must be > 0 (the channel needs a stationary distribution)")

    @property
    def gilbert_elliott(self) -> tuple[float, float, float, float]:
        """``(p_gb, p_bg, loss_good, loss_bad)``; a Bernoulli link as a channel that never leaves good."""
        if self.loss == "bernoulli":
            return (0.0, 1.0, self.theta, self.theta)
        return (
            float(self.p_gb or 0.0),
            float(self.p_bg or 0.0),
            float(self.loss_good or 0.0),
            float(self.loss_bad or 0.0),
        )

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of packets lost."""
        p_gb, p_bg, lg, lb = self.gilbert_elliott
        pi_bad = p_gb / (p_gb + p_bg)
        return pi_bad * lb + (1.0 - pi_bad) * lg

    @property
    def worst_loss(self) -> float:
        """Largest loss probability of a packet given any past: ``theta``, or ``max(loss_good, loss_bad)``.

        An i.i.d. loss at this rate bounds every loss-run probability of the
        link, so it is a valid (if, for bursts, loose) ``theta_m``.
        """
        _, _, lg, lb = self.gilbert_elliott
        return max(lg, lb)

    @property
    def declared_tau_dm(self) -> float:
        """Transport-delay bound used for the radius (s): ``tau_dm``, or ``tau_d + jitter``."""
        return self.tau_d + self.jitter if self.tau_dm is None else self.tau_dm

    @property
    def declared_theta_m(self) -> float:
        """Loss bound used for the radius: ``theta_m``, or :attr:`worst_loss`."""
        return self.worst_loss if self.theta_m is None else self.theta_m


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

    ``radius_formula``: the formula of the radii the controllers avoid with,
    formula 1 (the paper's, the default: the scenario files reproduce the
    paper) or formula 2 (``utm/held-age-bound``, ``n_max`` per obstacle link
    from ``risk_per_hour``; ``docs/formula2.md``).
    """

    name: str
    vehicles: tuple[VehicleSpec, ...]
    step: float = 0.01
    duration: float = 30.0
    seed: int = 0
    airspace: AirspaceSpec = field(default_factory=AirspaceSpec)
    controller: ControllerGains = field(default_factory=ControllerGains)
    radius_policy: RadiusPolicy = "pair"
    radius_formula: str = FORMULA_NAME
    risk_per_hour: float = 1e-6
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
        _choice("radius_formula", self.radius_formula, tuple(FORMULAS))
        risk = _finite("risk_per_hour", self.risk_per_hour, lo=0.0, strict=True)
        if not risk < 1.0:
            raise DomainError("risk_per_hour", f"must be < 1, got {risk!r}")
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
