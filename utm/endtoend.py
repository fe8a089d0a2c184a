"""The main job (``make run`` = ``utm run``): the paper's scenarios flown end to end through the service.

Nothing here computes a verdict of its own.  It makes a throw-away deployment
CA and credentials (``utm.bus``, ``docs/bus.md``), starts a secured Zenoh
router (``utm router --bus``: TLS, mutual TLS, access control from the
registry, deny by default) and the service (``utm serve``: API, monitor,
recorder, SQLite, a client of the router with the service credential) as
separate processes on loopback, and then plays the three users against it:

1. the administrator gets the first key with ``utm keys create --role admin``
   and creates an operator, an operator key and an authority key over REST;
2. the operator registers the scenario's vehicles and link declarations over
   REST; the authority certifies every directed pair over REST, by formula 2
   (``utm/held-age-bound``, ``n_max`` from a risk of 1e-6 per flight hour)
   unless ``formula`` names formula 1; each pair's radius by the paper's
   formula 1 is asked of ``POST /v1/radius`` beside it, for comparison;
3. ``utm sim run`` flies the scenario in real time and publishes the
   broadcasts (after delay and loss) over Zenoh with a simulator credential
   for the operator; this process subscribes to the alert keys with an
   auditor credential and prints every alert as the monitor raises it;
4. the service stops (the recorder closes its MCAP files) and the audit
   report of the recordings is printed and written as HTML.

Every number printed comes from the running service or its recordings.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import httpx

from sim_agents.registration import register_through_api, registry_records
from sim_agents.scenario import load_scenario
from utm.core import separation_core
from utm.loopback import free_port
from utm.transport import TlsFiles, ZenohBus, open_session
from utm.transport.zenoh_session import build_config
from utm.wire import Alert, WireDecodeError, decode_alert, keys

if TYPE_CHECKING:
    from utm.audit.findings import AuditReport

__all__ = ["CaseOutcome", "EndToEndRun", "FlightContext", "run_end_to_end"]

OPERATOR = "paper-lab"
FORMULA_1_NAME = "quan-fu-cai-2022/theorem-2"
TRACK_EXPIRY_S = 2.0
"""The monitor forgets a track this long after its last packet arrived (longer than any loss run flown here)."""
Echo = Callable[[str], None]


@dataclasses.dataclass(frozen=True)
class CertifiedPair:
    """One directed pair's certificate as the service issued it (m, s), and the paper's radius beside it."""

    pair: str
    certificate_id: str
    r_s_plus_r_o: float
    r_m_plus_r_o: float
    core_m: float
    """``S + b + b_o`` (m): what Theorem A' asks of ``||e_o||`` before the ages are added."""
    v_m: float
    v_o: float
    condition_iii: bool
    formula: str
    """``name version`` of the formula the certificate states."""
    tau_dm_meaning: str | None
    n_max: int | None
    age_bound_s: float | None
    run_probability: float | None
    paper_r_s_plus_r_o: float
    """Formula 1 (the paper's Theorem 2) on the certificate's own inputs, from ``POST /v1/radius``."""


@dataclasses.dataclass
class CaseOutcome:
    """What the service certified for one case and what the monitor said while it flew."""

    scenario: str
    case: str
    radii: dict[str, float]
    """``r_s + r_o`` (m) per directed pair ``"own <- obs"``, as certified."""
    alerts: Counter[str] = dataclasses.field(default_factory=Counter)
    first_violation_s: float | None = None
    first_violation: Alert | None = None
    certified: list[CertifiedPair] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class _Flight:
    """Shared with the alert printer: the case in flight (alerts count for it) and when it took off."""

    start_ns: int
    outcome: CaseOutcome | None = None


@dataclasses.dataclass
class EndToEndRun:
    out_dir: Path
    outcomes: list[CaseOutcome]
    recordings: list[Path]
    report_html: Path | None
    report: AuditReport | None = None


def _utm(*args: str) -> list[str]:
    return [sys.executable, "-m", "utm", *args]


@dataclasses.dataclass(frozen=True)
class FlightContext:
    """What a ``during_flight`` hook gets: the case, the bus endpoint, the service, a way to issue credentials."""

    case: str
    endpoint: str
    airspace: str
    base_url: str
    admin: httpx.Client
    issue: Callable[..., Path]
    """``issue(role, operator_id=None)``: a credential of the run's CA, once the router has loaded it."""
    operator: str
    origin: tuple[float, float, float]
    """The airspace's ENU origin (WGS84 lat, lon, height), as the monitor has it."""
    registry_url: str = ""
    """The registry's database URL (the service's), for a hook that registers vehicles itself."""


@dataclasses.dataclass
class _Bus:
    """The run's secured bus: its directory, the router's endpoint and status file, the registry it reads."""

    path: Path
    endpoint: str
    status_file: Path
    registry_url: str


def _tls(credential: Path) -> TlsFiles:
    return TlsFiles(ca=credential / "ca.pem", cert=credential / "cert.pem", key=credential / "key.pem")


def _issue(bus: _Bus, role: str, operator_id: str | None = None) -> Path:
    """Issue a credential of the run's CA for ``role`` (recorded in the registry); its directory."""
    from utm.bus.deployment import BusDir, issue_credential
    from utm.registry.db import create_engine_for, session_factory, unit_of_work

    engine = create_engine_for(bus.registry_url)
    try:
        with unit_of_work(session_factory(engine)) as s:
            cred = issue_credential(BusDir.open(bus.path), s, role=role, operator_id=operator_id, label="make run")
    finally:
        engine.dispose()
    return cred.path


def _router_has(bus: _Bus, credentials: list[Path], proc: subprocess.Popen[bytes], log: Path) -> None:
    """Wait until the router has (re)loaded an ACL that names every credential in ``credentials``."""
    names = {json.loads((c / "credential.json").read_text())["common_name"] for c in credentials}
    deadline = time.monotonic() + 60
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"utm router exited with {proc.returncode}; see {log}")
        with contextlib.suppress(OSError, ValueError):
            if names <= set(json.loads(bus.status_file.read_text())["common_names"]):
                return
        if time.monotonic() > deadline:
            raise RuntimeError(f"utm router did not load the run's credentials in 60 s; see {log}")
        time.sleep(0.1)


@contextlib.contextmanager
def _router(bus: _Bus, env: dict[str, str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """``utm router --bus`` as a child process (checks the registry twice a second); stopped with SIGTERM."""
    cmd = _utm("router", "--bus", str(bus.path), "--registry", bus.registry_url, "--listen", bus.endpoint)
    cmd += ["--reload-s", "0.5", "--status-file", str(bus.status_file)]
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


@contextlib.contextmanager
def _service(env: dict[str, str], port: int, log: Path) -> Iterator[str]:
    """``utm serve`` as a child process; stopped with SIGINT (the recorder finishes its files)."""
    base = f"http://127.0.0.1:{port}"
    with log.open("wb") as out:
        proc = subprocess.Popen(_utm("serve", "--port", str(port)), env=env, stdout=out, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"utm serve exited with {proc.returncode}; see {log}")
                with contextlib.suppress(httpx.HTTPError):
                    if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                        break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"utm serve did not become healthy in 60 s; see {log}")
                time.sleep(0.2)
            yield base
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def _client(base: str, key: str) -> httpx.Client:
    return httpx.Client(base_url=base, headers={"Authorization": f"Bearer {key}"}, timeout=30)


def _create_key(admin: httpx.Client, role: str, operator_id: str | None = None) -> str:
    body: dict[str, object] = {"role": role, "label": "make run"}
    if operator_id:
        body["operator_id"] = operator_id
    r = admin.post("/v1/keys", json=body)
    r.raise_for_status()
    return str(r.json()["secret"])


def _format_alert(alert: Alert, t0_ns: int) -> str:
    t = (alert.eval_time_ns - t0_ns) / 1e9
    pair = f"{alert.ownship_id} <- {alert.obstacle_id}" if alert.obstacle_id else alert.ownship_id
    text = f"  [t={t:6.2f} s] {alert.kind.upper():<20} {pair}"
    if alert.e_o_norm is not None and alert.radius is not None:
        text += f"  ||e_o|| = {alert.e_o_norm:6.2f} m  vs threshold {alert.radius:6.2f} m"
    if alert.certificate_id:
        text += f"  (certificate {alert.certificate_id[:8]})"
    if alert.detail:
        text += f"  {alert.detail}"
    return text


def run_end_to_end(
    out_dir: Path,
    *,
    scenario: str = "paper_one_obstacle",
    cases: tuple[str, ...] = ("B", "C"),
    keep_serving: bool = False,
    echo: Echo = print,
    formula: str | None = None,
    risk_per_hour: float | None = None,
    during_flight: Callable[[FlightContext], contextlib.AbstractContextManager[object]] | None = None,
    before_certify: Callable[[FlightContext], list[str]] | None = None,
) -> EndToEndRun:
    """Start ``utm serve``, certify and fly ``cases`` of ``scenario``, print live alerts, then audit.

    ``formula`` / ``risk_per_hour`` go into the certification request as given
    (``None``: the service's default, formula 2 at 1e-6 per flight hour).
    An alert counts for a case when it arrives during its flight or the few seconds after; alerts
    between flights (e.g. tracks going stale) are printed but counted for none.
    ``during_flight`` (tests: an attacker) is entered before each case's flight and left after it,
    with the service still up.  ``before_certify`` (the Zurich demo: a crewed aircraft) is called after
    the scenario's vehicles are registered; the vehicle ids it returns are certified with them.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    data_dir = out_dir / "data"
    if data_dir.exists():
        shutil.rmtree(data_dir)
    spec0 = load_scenario(scenario, case=cases[0])
    api_port = free_port()
    zenoh_port = free_port()
    while zenoh_port == api_port:  # two asks can get the same freed port: the service would then fail to bind
        zenoh_port = free_port()
    endpoint = f"tls/127.0.0.1:{zenoh_port}"
    # The embedded SQLite default; no development bus, no other credential from the caller's environment.
    env = {k: v for k, v in os.environ.items() if k not in ("UTM_DATABASE_URL", "UTM_BUS_DEV", "UTM_BUS_CREDENTIAL")}
    env |= {
        "UTM_DATA_DIR": str(data_dir),
        "UTM_ZENOH_MODE": "client",
        "UTM_ZENOH_LISTEN": "[]",
        "UTM_ZENOH_CONNECT": json.dumps([endpoint]),
        "UTM_AIRSPACE": spec0.airspace.name,
        "UTM_AIRSPACE_LAT0": str(spec0.airspace.lat0),
        "UTM_AIRSPACE_LON0": str(spec0.airspace.lon0),
        "UTM_AIRSPACE_ALT0": str(spec0.airspace.alt0),
        "UTM_MONITOR_RELOAD_S": "1",
        # A flight's tracks expire soon after it ends: under the held-age threshold (Theorem A') a silent
        # track's radius grows with its age, so kept for the default 60 s it turns into a violation that
        # is still open when the next case takes off and is then counted for no one.
        "UTM_MONITOR_TRACK_EXPIRY_S": str(TRACK_EXPIRY_S),
    }
    echo(f"utm run: output in {out_dir}")
    made = subprocess.run(
        _utm("keys", "create", "--role", "admin", "--label", "make run"),
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    admin_key = next(line for line in made.stdout.splitlines() if line.startswith("utm_"))

    # A throw-away deployment CA: the router's certificate, and the service's and this process's credentials.
    from utm.bus.deployment import init_bus
    from utm.settings import Settings

    bus_dir = out_dir / "bus"
    if bus_dir.exists():
        shutil.rmtree(bus_dir)
    init_bus(bus_dir, hosts=["127.0.0.1"], simulation=True, name="make run")
    bus = _Bus(bus_dir, endpoint, bus_dir / "router-status.json", Settings(data_dir=data_dir).resolved_database_url())
    service_cred, auditor_cred = _issue(bus, "service"), _issue(bus, "auditor")
    env["UTM_BUS_CREDENTIAL"] = str(service_cred)

    outcomes: list[CaseOutcome] = []
    live = _Flight(start_ns=time.time_ns())

    with (
        _router(bus, env, out_dir / "router.log") as router_proc,
        contextlib.ExitStack() as up,
    ):
        _router_has(bus, [service_cred, auditor_cred], router_proc, out_dir / "router.log")
        base = up.enter_context(_service(env, api_port, out_dir / "service.log"))
        admin = up.enter_context(_client(base, admin_key))
        echo(
            f"bus: TLS + mutual TLS + ACL router (deny by default, rules from the registry) at {endpoint}; "
            f"throw-away CA and credentials in {bus_dir}"
        )
        echo(f"service up at {base} (a client of the router, credential {service_cred.name}); live page: {base}/")
        admin.post("/v1/operators", json={"id": OPERATOR, "name": "Paper reproduction lab"}).raise_for_status()
        sim_cred = _issue(bus, "simulator", OPERATOR)  # the operator exists now: the router reloads with its rules
        _router_has(bus, [sim_cred], router_proc, out_dir / "router.log")
        operator_key = _create_key(admin, "operator", OPERATOR)
        authority_key = _create_key(admin, "authority")
        auditor_key = _create_key(admin, "auditor")
        (out_dir / "keys.txt").write_text(
            f"admin {admin_key}\noperator {operator_key}\nauthority {authority_key}\nauditor {auditor_key}\n"
        )
        echo(f"keys (admin, operator '{OPERATOR}', authority, auditor) written to {out_dir / 'keys.txt'}")

        with (
            open_session(build_config(mode="client", connect=[endpoint], tls=_tls(auditor_cred))) as session,
            ZenohBus(session).subscribe(keys.alerts_all(spec0.airspace.name)) as alerts,
            _client(base, operator_key) as operator,
            _client(base, authority_key) as authority,
        ):
            stop_printing = threading.Event()

            def print_alerts() -> None:
                while not stop_printing.is_set():
                    got = alerts.get(timeout=0.2)
                    if got is None:
                        continue
                    try:
                        alert = decode_alert(got.payload)
                    except WireDecodeError as exc:
                        echo(f"  (undecodable alert on {got.key}: {exc})")
                        continue
                    echo(_format_alert(alert, live.start_ns))
                    case = live.outcome
                    if case is not None:
                        case.alerts[alert.kind] += 1
                        if alert.kind == "violation" and case.first_violation_s is None:
                            case.first_violation_s = (alert.eval_time_ns - live.start_ns) / 1e9
                            case.first_violation = alert

            printer = threading.Thread(target=print_alerts, name="alert-printer", daemon=True)
            printer.start()
            try:
                for case in cases:
                    spec = load_scenario(scenario, case=case)
                    records = registry_records(spec)
                    register_through_api(records, operator, operator_id=None)
                    ids = [rec.vehicle_id for rec in records]

                    def issue(role: str, operator_id: str | None = None) -> Path:
                        cred = _issue(bus, role, operator_id)
                        _router_has(bus, [cred], router_proc, out_dir / "router.log")
                        return cred

                    air = spec.airspace
                    context = FlightContext(
                        case, endpoint, air.name, base, admin, issue, OPERATOR, (air.lat0, air.lon0, air.alt0),
                        bus.registry_url,
                    )  # fmt: skip
                    if before_certify is not None:
                        ids += before_certify(context)
                    order: dict[str, object] = {"vehicle_ids": ids, "validity_s": 3600}
                    if formula is not None:
                        order["formula"] = formula
                    if risk_per_hour is not None:
                        order["risk_per_hour"] = risk_per_hour
                    cert = authority.post("/v1/certifications/fleet", json=order)
                    if cert.status_code != 201:  # e.g. an unknown --formula: say what the service said
                        raise RuntimeError(f"certification refused ({cert.status_code}): {cert.text}")
                    certified = _certified(authority, ids)
                    outcome = CaseOutcome(
                        scenario, case, {c.pair: c.r_s_plus_r_o for c in certified}, certified=certified
                    )
                    echo(f"\n== {scenario} case {case}: {spec.description}")
                    for c in certified:
                        echo(_format_certified(c))
                    time.sleep(2.5)  # the monitor reloads certificates every UTM_MONITOR_RELOAD_S
                    flight = contextlib.ExitStack()
                    if during_flight is not None:
                        flight.enter_context(during_flight(context))
                    live.start_ns, live.outcome = time.time_ns(), outcome
                    sim = subprocess.run(
                        _utm(
                            "sim",
                            "run",
                            scenario,
                            "--case",
                            case,
                            "--no-register",
                            "--operator",
                            OPERATOR,
                            "--connect",
                            endpoint,
                            "--realtime",
                            "--no-progress",
                            "--wait-subscribers",
                            "5",
                            *_flown_by(certified, risk_per_hour),
                        ),
                        env={**env, "UTM_BUS_CREDENTIAL": str(sim_cred)},
                        capture_output=True,
                        text=True,
                    )
                    if sim.returncode != 0:
                        raise RuntimeError(f"utm sim run failed: {sim.stderr.strip()[-2000:]}")
                    time.sleep(3.0)  # late packets (tau_d) and the last evaluation cycles
                    flight.close()
                    live.outcome = None
                    outcomes.append(outcome)
                    verdict = "violation raised" if outcome.alerts["violation"] else "no violation"
                    echo(f"   case {case}: {verdict}; alerts by kind: {dict(outcome.alerts) or 'none'}")
                if keep_serving:
                    echo(f"\nserving on {base}; auditor key in {out_dir / 'keys.txt'}; Ctrl-C to stop")
                    with contextlib.suppress(KeyboardInterrupt):
                        while True:
                            time.sleep(1)
            finally:
                stop_printing.set()
                printer.join(timeout=2)

    recordings = sorted((data_dir / "recordings").glob("*.mcap"))
    report, report_html = _audit(recordings, out_dir / "report", echo)
    return EndToEndRun(out_dir, outcomes, recordings, report_html, report)


_OWNSHIP_FIELDS = ("r_m", "l", "v_m", "b", "v_b")
_OBSTACLE_FIELDS = ("r_o", "v_o", "b_o", "v_bo")
_LINK_FIELDS = ("T_s", "tau_dm", "theta_m")


def _certified(authority: httpx.Client, ids: list[str]) -> list[CertifiedPair]:
    """The valid certificates of every ownship among ``ids``, each with formula 1 on its inputs beside it."""
    out: list[CertifiedPair] = []
    for own in ids:
        params: dict[str, str | int] = {"vehicle_id": own, "as_role": "ownship", "status": "valid", "limit": 100}
        r = authority.get("/v1/certifications", params=params)
        r.raise_for_status()
        for c in r.json()["items"]:
            inputs = c["inputs"]
            paper = authority.post(
                "/v1/radius",
                json={
                    "formula": FORMULA_1_NAME,
                    "ownship": {k: inputs[k] for k in _OWNSHIP_FIELDS},
                    "obstacle": {k: inputs[k] for k in _OBSTACLE_FIELDS},
                    "link": {k: inputs[k] for k in _LINK_FIELDS},
                },
            )
            paper.raise_for_status()
            held = c.get("held_age") or {}
            out.append(
                CertifiedPair(
                    pair=f"{c['ownship_id']} <- {c['obstacle_id']}",
                    certificate_id=c["id"],
                    r_s_plus_r_o=float(c["r_s_plus_r_o"]),
                    r_m_plus_r_o=float(inputs["r_m"]) + float(inputs["r_o"]),
                    core_m=float(separation_core(inputs["r_m"], inputs["r_o"], c["r_v"]) + inputs["b"] + inputs["b_o"]),
                    v_m=float(inputs["v_m"]),
                    v_o=float(inputs["v_o"]),
                    condition_iii=bool(c["condition_iii"]["holds"]),
                    formula=f"{c['formula']['name']} {c['formula']['version']}",
                    tau_dm_meaning=c["formula"].get("tau_dm_meaning"),
                    n_max=held.get("n_max"),
                    age_bound_s=held.get("age_bound"),
                    run_probability=held.get("run_probability"),
                    paper_r_s_plus_r_o=float(paper.json()["r_s_plus_r_o"]),
                )
            )
    return out


def _flown_by(certified: list[CertifiedPair], risk_per_hour: float | None) -> list[str]:
    """``utm sim run`` options so the controllers avoid with the radii just certified (Theorem B's premise)."""
    names = {c.formula.split()[0] for c in certified}
    if len(names) != 1:
        return []
    args = ["--formula", names.pop()]
    if risk_per_hour is not None and args[1] != FORMULA_1_NAME:
        args += ["--risk-per-hour", repr(risk_per_hour)]
    return args


def _format_certified(c: CertifiedPair) -> str:
    text = f"   certified over REST: {c.pair}  r_s + r_o = {c.r_s_plus_r_o:.2f} m  ({c.formula}"
    if c.n_max is not None and c.age_bound_s is not None and c.run_probability is not None:
        text += f": n_max = {c.n_max}, age bound {c.age_bound_s:.3f} s, P(longer run) <= {c.run_probability:.1e}/h"
    text += f")\n      the paper's formula 1 on the same inputs: r_s + r_o = {c.paper_r_s_plus_r_o:.2f} m"
    return text


def _audit(recordings: list[Path], html_dir: Path, echo: Echo) -> tuple[AuditReport | None, Path | None]:
    from utm.audit.render import render_html, render_text
    from utm.audit.report import report_files

    if not recordings:
        echo("no recordings were written; nothing to audit")
        return None, None
    report = report_files(recordings)
    echo("\n== audit report of the recordings")
    echo(render_text(report).rstrip())
    path = render_html(report, html_dir)
    echo(f"\nHTML report with plots: {path}")
    return report, Path(path)


def default_out_dir() -> Path:
    return Path("var") / "run" / datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
