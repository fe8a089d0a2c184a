"""``utm sim``: fly the paper's scenarios (or any scenario file) and publish them on Zenoh.

``utm sim run SCENARIO`` registers the scenario's vehicles and link
declarations (REST API with ``--api``, else the registry library on
``--registry-url`` / ``UTM_DATABASE_URL`` / the embedded SQLite file), then
flies it and publishes every delivered broadcast and the ground truth
(:mod:`sim_agents.runner`).  Ctrl-C or SIGTERM ends the run after the
current step and closes the Zenoh session.
"""

from __future__ import annotations

import dataclasses
import logging
import signal
import threading
import time
from types import FrameType
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer

if TYPE_CHECKING:
    from sim_agents.spec import ScenarioSpec

__all__ = ["app"]

logger = logging.getLogger(__name__)

app = typer.Typer(help="Simulated agents: fly scenarios and publish their broadcasts.", no_args_is_help=True)


def _load(
    scenario: str, case: str | None, seed: int | None, duration: float | None, noise: str | None, options: list[str]
) -> ScenarioSpec:
    from sim_agents.scenario import load_scenario
    from sim_agents.spec import NoiseSpec
    from utm.errors import DomainError

    try:
        spec = load_scenario(scenario, case=case, seed=seed)
        if duration is not None:
            spec = dataclasses.replace(spec, duration=duration)
        if noise is not None:
            opts: list[tuple[str, object]] = []
            for item in options:
                name, sep, value = item.partition("=")
                if not sep:
                    raise DomainError("noise-option", f"expected KEY=VALUE, got {item!r}")
                try:
                    opts.append((name, float(value)))
                except ValueError:
                    opts.append((name, value))
            vehicles = tuple(
                dataclasses.replace(v, noise=NoiseSpec(noise, v.noise.b, v.noise.v_b, tuple(sorted(opts))))
                for v in spec.vehicles
            )
            spec = dataclasses.replace(spec, vehicles=vehicles)
        return spec
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


CaseOpt = Annotated[str | None, typer.Option("--case", "-c", help="Case of the scenario file (e.g. Table I A/B/C).")]
SeedOpt = Annotated[int | None, typer.Option(help="Seed instead of the file's.")]
DurationOpt = Annotated[float | None, typer.Option(min=0.0, help="Simulated seconds instead of the file's.")]
NoiseOpt = Annotated[
    str | None, typer.Option(help="Noise model for every vehicle (zero, random_walk, rotating, adversarial).")
]
NoiseOptionOpt = Annotated[
    list[str] | None, typer.Option("--noise-option", help="KEY=VALUE option of --noise (repeatable).")
]
FormulaOpt = Annotated[
    str | None,
    typer.Option(
        help="Radius formula the controllers avoid with (and --certify certifies by): "
        "'quan-fu-cai-2022/theorem-2' (formula 1) or 'utm/held-age-bound' (formula 2); default: the file's "
        "radius_formula (formula 1 unless it says otherwise)."
    ),
]
RiskOpt = Annotated[
    float | None, typer.Option(help="Formula 2's risk target per flight hour (default: the file's, 1e-6).")
]


def _with_formula(spec: ScenarioSpec, formula: str | None, risk_per_hour: float | None) -> ScenarioSpec:
    from utm.errors import DomainError

    try:
        if formula is not None:
            spec = dataclasses.replace(spec, radius_formula=formula)
        if risk_per_hour is not None:
            spec = dataclasses.replace(spec, risk_per_hour=risk_per_hour)
    except DomainError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    return spec


def _certify_by(spec: ScenarioSpec) -> dict[str, Any]:
    """The certification order that matches the radii the scenario's controllers fly with."""
    from utm.core import FORMULA2_NAME

    if spec.radius_formula == FORMULA2_NAME:
        return {"formula": spec.radius_formula, "risk_per_hour": spec.risk_per_hour}
    return {"formula": spec.radius_formula}


@app.command("list")
def list_scenarios() -> None:
    """The packaged scenarios, their cases and descriptions."""
    from sim_agents.scenario import available_scenarios, load_scenario, scenario_cases

    for name in available_scenarios():
        cases = scenario_cases(name)
        spec = load_scenario(name)
        typer.echo(f"{name:<24} cases: {','.join(cases) or '-':<6} {spec.description}")


@app.command("report")
def report(
    scenario: Annotated[str, typer.Argument(help="Packaged scenario name or a .toml file.")],
    case: CaseOpt = None,
    seed: SeedOpt = None,
    duration: DurationOpt = None,
    noise: NoiseOpt = None,
    noise_option: NoiseOptionOpt = None,
    formula: FormulaOpt = None,
    risk_per_hour: RiskOpt = None,
) -> None:
    """Fly a scenario offline (no I/O) and print, per ownship, its radii, margins and first violations."""
    from sim_agents.engine import Engine

    spec = _with_formula(_load(scenario, case, seed, duration, noise, noise_option or []), formula, risk_per_hour)
    t0 = time.perf_counter()
    result = Engine(spec).run()
    typer.echo(
        f"{spec.name} case {spec.case or '-'} seed {spec.seed}: {spec.n_steps} steps of {spec.step} s "
        f"in {time.perf_counter() - t0:.2f} s wall; radii by {spec.radius_formula}"
    )
    typer.echo(
        f"{'ownship':<14} {'obstacle':<14} {'r_s+r_o':>8} {'min ||e_o||-R':>14} {'first <':>8} "
        f"{'min true-(r_m+r_o)':>19} {'first <':>8}"
    )
    pairs = result.pairs
    for m in np.flatnonzero(pairs.avoided):
        e_margin = result.margin_e_o([m])
        t_margin = result.margin_true([m])
        first_e, first_t = result.first_time_below(e_margin), result.first_time_below(t_margin)
        typer.echo(
            f"{result.ids[pairs.own[m]]:<14} {result.ids[pairs.obs[m]]:<14} {pairs.r_s_plus_r_o[m]:>8.2f} "
            f"{np.nanmin(e_margin):>14.2f} {'-' if first_e is None else f'{first_e:.2f}':>8} "
            f"{t_margin.min():>19.2f} {'-' if first_t is None else f'{first_t:.2f}':>8}"
        )


@app.command("run")
def run(
    scenario: Annotated[str, typer.Argument(help="Packaged scenario name (utm sim list) or a .toml file.")],
    case: CaseOpt = None,
    seed: SeedOpt = None,
    duration: DurationOpt = None,
    noise: NoiseOpt = None,
    noise_option: NoiseOptionOpt = None,
    register: Annotated[bool, typer.Option(help="Register vehicles and link declarations first.")] = True,
    api: Annotated[str | None, typer.Option(help="Register through this REST API base URL.")] = None,
    api_key: Annotated[str | None, typer.Option(envvar="UTM_API_KEY", help="Bearer key for --api.")] = None,
    registry_url: Annotated[str | None, typer.Option(help="Registry SQLAlchemy URL (without --api).")] = None,
    operator: Annotated[
        str, typer.Option(help="Operator the vehicles are registered under; their states go out on its keys.")
    ] = "sim",
    certify: Annotated[bool, typer.Option(help="Also certify every directed pair.")] = False,
    connect: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable).")] = None,
    mode: Annotated[str | None, typer.Option(help="Zenoh mode: peer or client.")] = None,
    airspace: Annotated[str | None, typer.Option(help="Airspace key chunk (default: the scenario's).")] = None,
    origin: Annotated[
        str,
        typer.Option(
            help="ENU origin: 'scenario' (the file's) or 'settings' (fly the scenario at UTM_AIRSPACE_* origin "
            "and airspace, where the monitor looks)."
        ),
    ] = "scenario",
    settle: Annotated[
        float, typer.Option(min=0.0, help="Seconds to wait after registering (a monitor reloads the registry).")
    ] = 0.0,
    fast: Annotated[bool, typer.Option("--fast/--realtime", help="Unpaced, or paced by the wall clock.")] = False,
    speed: Annotated[float | None, typer.Option(min=1e-6, help="Simulated s per wall s (rate limit).")] = None,
    max_rate: Annotated[float | None, typer.Option(min=1e-6, help="Cap on published states per second.")] = None,
    batch: Annotated[
        bool, typer.Option(help="One StateBatch per fleet and step instead of one put per state.")
    ] = False,
    tiled: Annotated[
        bool, typer.Option(help="Publish on the tiled v3 keys (for utm monitor --worker) instead of v2.")
    ] = False,
    truth: Annotated[bool, typer.Option(help="Publish ground truth on the truth keys.")] = True,
    audit_truth: Annotated[
        bool, typer.Option(help="Truth with BLOCK congestion control (for a recorder that audits it), not DROP.")
    ] = False,
    epoch_ns: Annotated[int | None, typer.Option(min=0, help="Unix time (ns) of simulated t = 0; default now.")] = None,
    wait_subscribers: Annotated[float, typer.Option(min=0.0, help="Wait up to this many s for a subscriber.")] = 0.0,
    progress: Annotated[bool, typer.Option(help="Progress bar (on a terminal).")] = True,
    formula: FormulaOpt = None,
    risk_per_hour: RiskOpt = None,
) -> None:
    """Register SCENARIO, fly it and publish its broadcasts and ground truth over Zenoh."""
    import httpx
    from pydantic import ValidationError
    from tqdm import tqdm

    from sim_agents.engine import Engine
    from sim_agents.registration import (
        RegistrationError,
        register_in_database,
        register_through_api,
        registry_records,
    )
    from sim_agents.runner import Pacing, ScenarioPublisher
    from utm.errors import UtmError
    from utm.settings import Settings
    from utm.transport import Delivery, ZenohBus, open_session

    spec = _with_formula(_load(scenario, case, seed, duration, noise, noise_option or []), formula, risk_per_hour)
    try:
        settings = Settings().with_overrides(
            database_url=registry_url, zenoh_connect=connect, zenoh_listen=listen, zenoh_mode=mode
        )
    except ValidationError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    pacing = Pacing(speed=speed if speed is not None else (None if fast else 1.0), max_rate=max_rate)
    if origin not in ("scenario", "settings"):
        typer.echo(f"error: --origin must be 'scenario' or 'settings', got {origin!r}", err=True)
        raise typer.Exit(2)
    if origin == "settings":
        from sim_agents.spec import AirspaceSpec

        place = AirspaceSpec(settings.airspace, settings.airspace_lat0, settings.airspace_lon0, settings.airspace_alt0)
        spec = dataclasses.replace(spec, airspace=place)
    elif (spec.airspace.name == (airspace or spec.airspace.name) == settings.airspace) and (
        abs(spec.airspace.lat0 - settings.airspace_lat0) > 0.5 or abs(spec.airspace.lon0 - settings.airspace_lon0) > 0.5
    ):
        logger.warning(
            "airspace %r: the scenario's ENU origin (%.4f, %.4f) is not the service's (%.4f, %.4f); a monitor on "
            "this airspace may refuse the states as out of its airspace (use --origin settings)",
            settings.airspace,
            spec.airspace.lat0,
            spec.airspace.lon0,
            settings.airspace_lat0,
            settings.airspace_lon0,
        )

    if register:
        records = registry_records(spec)
        try:
            if api is not None:
                if not api_key:
                    typer.echo("error: --api needs --api-key (or UTM_API_KEY)", err=True)
                    raise typer.Exit(2)
                headers = {"Authorization": f"Bearer {api_key}"}
                with httpx.Client(base_url=api, headers=headers, timeout=30.0) as client:
                    rep = register_through_api(
                        records, client, operator_id=operator, certify=certify, **_certify_by(spec)
                    )
            else:
                rep = register_in_database(
                    records,
                    settings.resolved_database_url(),
                    operator_id=operator,
                    certify=certify,
                    **_certify_by(spec),
                )
        except (RegistrationError, UtmError, httpx.HTTPError) as exc:
            typer.echo(f"error: registration failed: {exc}", err=True)
            raise typer.Exit(1) from None
        typer.echo(
            f"registered {len(records)} vehicles: {len(rep.created)} new, {len(rep.updated)} updated, "
            f"{len(rep.unchanged)} unchanged; {len(rep.links_declared)} link declarations; "
            f"{rep.certificates} certificates"
        )
        if settle > 0:
            time.sleep(settle)

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    engine = Engine(spec)
    epoch = time.time_ns() if epoch_ns is None else epoch_ns
    try:
        with open_session(settings) as session:
            publisher = ScenarioPublisher(
                engine,
                ZenohBus(session),
                epoch_ns=epoch,
                airspace=airspace,
                batch=batch,
                truth=truth,
                truth_delivery=Delivery.MONITORED if audit_truth else Delivery.DISPLAY,
                operator=operator,
                tiled=tiled,
            )
            try:
                if wait_subscribers > 0 and not publisher.wait_for_subscribers(wait_subscribers):
                    logger.warning(
                        "no subscriber on %s after %.1f s; publishing anyway", publisher.first_key(), wait_subscribers
                    )
                if pacing.speed is not None and epoch_ns is None:
                    # Real-time stamps: simulated t = 0 is now.
                    publisher.epoch_ns = time.time_ns()
                with tqdm(total=spec.n_steps + 1, unit="step", disable=None if progress else True, leave=False) as bar:
                    stats = publisher.run(pacing, stop=stop, on_step=lambda _out: bar.update())
            finally:
                publisher.close()
    except UtmError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
    typer.echo(
        f"{'interrupted' if stats.interrupted else 'done'}: {stats.steps} steps, {stats.states} states in "
        f"{stats.samples} samples, {stats.truth} truth, {stats.wall_s:.2f} s wall ({stats.states_per_s:,.0f} states/s) "
        f"on airspace {publisher.airspace!r}"
    )
