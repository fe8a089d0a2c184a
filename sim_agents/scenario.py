"""Scenarios as data: TOML files (``sim_agents/scenarios/*.toml``) and a random-swarm generator.

File layout (every key is documented in ``docs/scenarios.md``)::

    name, description, seed, step, duration, radius_policy, radius_formula, risk_per_hour, default_case
    [airspace]            name, lat0, lon0, alt0 (ENU origin, WGS84)
    [controller]          k_p, band, k_t (sim_agents.controller.ControllerGains)
    [defaults.<kind>]     vehicle fields every vehicle of that kind inherits
    [[vehicles]]          id, kind, p0, v0, radius, l, v_m, motion, goal, avoids, v_o, fleet,
                          noise = {model, b, v_b, <options>},
                          link = {T_s, tau_d, jitter, phase, tau_dm, theta_m,
                                  loss = "bernoulli" (theta) | "gilbert-elliott" (p_gb, p_bg, loss_good, loss_bad)}
                          (link.T_s defaults to the step: a broadcast every step)
    [cases.<X>.<kind>]    overrides for every vehicle of that kind in case X
    [cases.<X>.vehicle.<id>]  overrides for one vehicle in case X

Precedence, lowest first: ``defaults.<kind>``, the vehicle's own table,
``cases.<X>.<kind>``, ``cases.<X>.vehicle.<id>``; the ``noise`` and ``link``
tables merge key by key.  Unknown keys are refused, so a misspelt field is
an error rather than a silent default.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from sim_agents.controller import ControllerGains
from sim_agents.spec import AirspaceSpec, LinkSpec, NoiseSpec, ScenarioSpec, VehicleSpec
from utm.core import FORMULA_NAME
from utm.errors import DomainError

__all__ = ["available_scenarios", "load_scenario", "parse_scenario", "random_swarm", "scenario_cases"]

_SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

_TOP = {
    "name",
    "description",
    "seed",
    "step",
    "duration",
    "radius_policy",
    "radius_formula",
    "risk_per_hour",
    "default_case",
}
_TOP_TABLES = {"airspace", "controller", "defaults", "vehicles", "cases"}
_VEHICLE = {"id", "kind", "p0", "v0", "radius", "l", "v_m", "motion", "goal", "avoids", "v_o", "fleet", "noise", "link"}
_NOISE = {"model", "b", "v_b"}
_LINK = {
    "T_s",
    "tau_d",
    "theta",
    "phase",
    "tau_dm",
    "theta_m",
    "jitter",
    "loss",
    "p_gb",
    "p_bg",
    "loss_good",
    "loss_bad",
}
_AIRSPACE = {"name", "lat0", "lon0", "alt0"}
_CONTROLLER = {"k_p", "band", "k_t"}


def _check_keys(where: str, table: dict[str, Any], allowed: set[str]) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise DomainError(where, f"unknown key(s) {unknown}; allowed: {sorted(allowed)}")


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if key in ("noise", "link") and isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def _vehicle(table: dict[str, Any], where: str, step: float) -> VehicleSpec:
    _check_keys(where, table, _VEHICLE)
    raw = dict(table)
    for key in ("id", "kind", "p0"):
        if key not in raw:
            raise DomainError(f"{where}.{key}", "is required")
    noise_raw = dict(raw.pop("noise", {}))
    link_raw = dict(raw.pop("link", {}))
    _check_keys(f"{where}.link", link_raw, _LINK)
    options = tuple(sorted((k, v) for k, v in noise_raw.items() if k not in _NOISE))
    noise = NoiseSpec(
        model=str(noise_raw.get("model", "zero")),
        b=float(noise_raw.get("b", 0.0)),
        v_b=float(noise_raw.get("v_b", 0.0)),
        options=options,
    )
    link_raw.setdefault("T_s", step)  # broadcast every step unless the file says otherwise
    loss = link_raw.pop("loss", "bernoulli")
    for key, value in link_raw.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise DomainError(f"{where}.link.{key}", f"must be a number, got {value!r}")
    link = LinkSpec(loss=loss, **{k: float(v) for k, v in link_raw.items()})
    for key in ("p0", "v0", "goal"):
        if key in raw:
            value = raw[key]
            if not isinstance(value, list) or len(value) != 3:
                raise DomainError(f"{where}.{key}", f"must be a list of 3 numbers, got {value!r}")
            raw[key] = tuple(float(c) for c in value)
    for key in ("radius", "l", "v_m", "v_o"):
        if key in raw:
            raw[key] = float(raw[key])
    return VehicleSpec(noise=noise, link=link, **raw)


def parse_scenario(doc: dict[str, Any], *, case: str | None = None, source: str = "<scenario>") -> ScenarioSpec:
    """Resolve a parsed TOML document into a :class:`ScenarioSpec` for ``case`` (or the file's default)."""
    _check_keys(source, {k: v for k, v in doc.items() if k not in _TOP_TABLES}, _TOP)
    cases = doc.get("cases", {})
    if case is None:
        case = doc.get("default_case")
    if cases and case is None:
        raise DomainError("case", f"{source} has cases {sorted(cases)}; choose one")
    if case is not None and case not in cases:
        raise DomainError("case", f"{source} has no case {case!r}; cases: {sorted(cases) or 'none'}")
    chosen = cases.get(case, {}) if case is not None else {}
    _check_keys(f"cases.{case}", chosen, {"uav", "obstacle", "vehicle", "description"})
    defaults = doc.get("defaults", {})
    _check_keys("defaults", defaults, {"uav", "obstacle"})
    vehicles_raw = doc.get("vehicles", [])
    if not isinstance(vehicles_raw, list) or not vehicles_raw:
        raise DomainError("vehicles", f"{source} needs a [[vehicles]] array")
    step = float(doc.get("step", 0.01))
    per_id = chosen.get("vehicle", {})
    ids = {str(v.get("id")) for v in vehicles_raw}
    unknown_ids = sorted(set(per_id) - ids)
    if unknown_ids:
        raise DomainError(f"cases.{case}.vehicle", f"no vehicle(s) {unknown_ids} in the scenario")
    vehicles = []
    for n, raw in enumerate(vehicles_raw):
        kind = raw.get("kind")
        merged = _merge(defaults.get(kind, {}), raw)
        merged = _merge(merged, chosen.get(kind, {}))
        merged = _merge(merged, per_id.get(raw.get("id"), {}))
        vehicles.append(_vehicle(merged, f"vehicles[{n}]", step))
    airspace = doc.get("airspace", {})
    _check_keys("airspace", airspace, _AIRSPACE)
    controller = doc.get("controller", {})
    _check_keys("controller", controller, _CONTROLLER)
    try:
        return ScenarioSpec(
            name=str(doc.get("name", Path(source).stem)),
            description=str(doc.get("description", "")),
            vehicles=tuple(vehicles),
            step=step,
            duration=float(doc.get("duration", 30.0)),
            seed=int(doc.get("seed", 0)),
            airspace=AirspaceSpec(**airspace),
            controller=ControllerGains(**{k: float(v) for k, v in controller.items()}),
            radius_policy=doc.get("radius_policy", "pair"),
            radius_formula=doc.get("radius_formula", FORMULA_NAME),
            risk_per_hour=doc.get("risk_per_hour", 1e-6),
            case=case,
        )
    except TypeError as exc:
        raise DomainError(source, str(exc)) from None


def _packaged() -> dict[str, Path]:
    # Next to this module (package data, see pyproject.toml); plain paths work for
    # regular and editable installs alike.
    return {p.stem: p for p in sorted(_SCENARIO_DIR.glob("*.toml"))}


def available_scenarios() -> list[str]:
    """Names of the scenario files shipped in ``sim_agents/scenarios``."""
    return sorted(_packaged())


def _resolve(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.is_file():
        return path
    packaged = _packaged()
    if str(name_or_path) in packaged:
        return packaged[str(name_or_path)]
    raise DomainError("scenario", f"{name_or_path!r} is neither a .toml file nor one of {sorted(packaged)}")


def _read(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise DomainError("scenario", f"{path}: {exc}") from None


def scenario_cases(name_or_path: str | Path) -> list[str]:
    """The case names a scenario file defines (``[]`` if it has none)."""
    return sorted(_read(_resolve(name_or_path)).get("cases", {}))


def load_scenario(name_or_path: str | Path, *, case: str | None = None, seed: int | None = None) -> ScenarioSpec:
    """Load a packaged scenario by name, or a ``.toml`` file by path, for ``case``; ``seed`` overrides the file's."""
    path = _resolve(name_or_path)
    doc = _read(path)
    if seed is not None:
        doc["seed"] = seed
    return parse_scenario(doc, case=case, source=str(path))


def random_swarm(
    n: int,
    box: tuple[tuple[float, float], tuple[float, float], tuple[float, float]],
    seed: int,
    *,
    step: float = 0.1,
    duration: float = 60.0,
    T_s: float = 0.1,
    tau_d: float = 0.2,
    theta: float = 0.05,
    radius: float = 1.0,
    l: float = 5.0,
    v_m: float = 10.0,
    b: float = 1.0,
    v_b: float = 0.3,
    noise: str = "rotating",
    band: float = 5.0,
    fleet_size: int = 1000,
    airspace: AirspaceSpec | None = None,
) -> ScenarioSpec:
    """``n`` cooperative UAVs at random positions in ``box`` with random goals in it, for load.

    ``box`` is ``((e_min, e_max), (n_min, n_max), (u_min, u_max))`` in metres
    (ENU).  Starts and goals are drawn uniformly (seeded); vehicles start at
    rest, all avoid all, and broadcast every ``T_s`` with a random phase so
    the load is spread over the period as real, unsynchronised fleets spread
    it.  Vehicles are grouped into fleets of ``fleet_size`` (``fleet-0000``, ...)
    for batched publishing.  Overlapping starts are possible in a dense box:
    this is a load generator, not a safety study.
    """
    if n < 1:
        raise DomainError("n", f"must be >= 1, got {n}")
    lo = np.array([bx[0] for bx in box], dtype=np.float64)
    hi = np.array([bx[1] for bx in box], dtype=np.float64)
    if lo.shape != (3,) or np.any(hi < lo):
        raise DomainError("box", f"must be three (min, max) pairs with min <= max, got {box!r}")
    rng = np.random.default_rng(seed)
    starts = rng.uniform(lo, hi, size=(n, 3))
    goals = rng.uniform(lo, hi, size=(n, 3))
    periods = max(1, round(T_s / step))
    phases = rng.integers(0, periods, size=n) * step
    width = max(4, len(str(max(0, (n - 1) // fleet_size))))
    vehicles = tuple(
        VehicleSpec(
            id=f"uav-{i:06d}",
            kind="uav",
            p0=(float(starts[i, 0]), float(starts[i, 1]), float(starts[i, 2])),
            goal=(float(goals[i, 0]), float(goals[i, 1]), float(goals[i, 2])),
            radius=radius,
            l=l,
            v_m=v_m,
            fleet=f"fleet-{i // fleet_size:0{width}d}",
            noise=NoiseSpec(model=noise, b=b, v_b=v_b),
            link=LinkSpec(T_s=T_s, tau_d=tau_d, theta=theta, phase=float(phases[i])),
        )
        for i in range(n)
    )
    return ScenarioSpec(
        name=f"random_swarm_{n}",
        description=f"{n} UAVs, random starts and goals in {box}, seed {seed}",
        vehicles=vehicles,
        step=step,
        duration=duration,
        seed=seed,
        airspace=airspace or AirspaceSpec(),
        controller=ControllerGains(band=band),
    )
