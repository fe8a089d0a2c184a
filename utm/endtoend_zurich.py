"""The real-data demo (issue 14 §4): ``utm run --scenario zurich``.

The paper's end-to-end run (:mod:`utm.endtoend`: secured router, ``utm serve``, REST registration
and certification, ``utm sim run``, live alerts, audit) with real crewed traffic beside the
simulated drones of ``sim_agents/scenarios/zurich.toml``:

- before certification, the Rega helicopter of the recording (``icao-4b43ac``) is registered as a
  *provisional crewed obstacle* through the ADS-B bridge's registrar
  (:class:`utm.bridge.adsb_registry.CrewedRegistrar` → :func:`utm.registry.provisional.register_crewed`:
  the recording has no emitter category, so the table's worst row, and its fastest observed ground
  speed), under its own operator ``rega-feed``, and a link is declared for it (below); the
  authority then certifies every drone against it with the drones' own pairs;
- during the flight, ``utm bridge adsb`` replays the recording (``traffic``'s
  ``ambulances/rega_zh.json.gz``, read from the installed package) in real time from 270 s in,
  time stamps shifted to now, onto the secured bus with an operator credential of ``rega-feed``
  (and ``--registry``, the same idempotent registration);
- the monitor judges the real trajectory against the drones and raises its alerts.

The declared link of the helicopter is an assumption of the demo, printed with it: OpenSky state
vectors every ``T_s`` = 1 s (the recording's spacing), ``tau_dm`` = 2 s, ``theta_m`` = 0.1; ``b_o``
= 30 m and ``v_bo`` = 3 m/s are the 95 % figures of NACp 9 and NACv 2, typical of a current
transponder, because the sample carries no accuracy fields.
"""

from __future__ import annotations

import contextlib
import gzip
import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from utm.endtoend import EndToEndRun, FlightContext, run_end_to_end

__all__ = ["CREWED_OPERATOR", "FROM_S", "HELICOPTER", "SCENARIO", "run_zurich"]

SCENARIO = "zurich"
HELICOPTER = "icao-4b43ac"
CREWED_OPERATOR = "rega-feed"
FROM_S = 270.0
"""Seconds into the recording where the replay starts: the helicopter turns onto its approach."""
LINK = {"T_s": 1.0, "tau_dm": 2.0, "theta_m": 0.1, "b_o": 30.0, "v_bo": 3.0}
LINK_SOURCE = "zurich demo: OpenSky 1 s state vectors; b_o, v_bo = NACp 9 / NACv 2 (95 %), the sample has none"
Echo = Callable[[str], None]


def _recording() -> Path:
    from utm.bridge.samples import REGA_ZH, traffic_sample

    return traffic_sample(REGA_ZH)


def _fastest_ground_speed(path: Path) -> float:
    from utm.bridge.adsb import StateVector
    from utm.bridge.adsb_sources import traffic_records_events

    with gzip.open(path, "rt", encoding="utf-8") as f:
        rows = json.load(f)
    speeds = [ev.ground_speed for ev in traffic_records_events(rows) if isinstance(ev, StateVector)]
    return max(v for v in speeds if v is not None)


def _before_certify(echo: Echo) -> Callable[[FlightContext], list[str]]:
    def register(ctx: FlightContext) -> list[str]:
        from utm.bridge.adsb_registry import CrewedRegistrar

        r = ctx.admin.post("/v1/operators", json={"id": CREWED_OPERATOR, "name": "Crewed traffic (ADS-B bridge)"})
        if r.status_code not in (201, 409):
            raise RuntimeError(f"operator {CREWED_OPERATOR} refused ({r.status_code}): {r.text}")
        speed = _fastest_ground_speed(_recording())
        registrar = CrewedRegistrar(ctx.registry_url, operator_id=CREWED_OPERATOR)
        try:
            action = registrar.register(HELICOPTER, None, speed)
        finally:
            registrar.close()
        if action is None:
            raise RuntimeError(f"the provisional registration of {HELICOPTER} was refused")
        got = ctx.admin.get(f"/v1/vehicles/{HELICOPTER}")
        got.raise_for_status()
        row = got.json()
        link = ctx.admin.post(f"/v1/vehicles/{HELICOPTER}/links", json={**LINK, "source": LINK_SOURCE})
        if link.status_code != 201:
            raise RuntimeError(f"link declaration of {HELICOPTER} refused ({link.status_code}): {link.text}")
        echo(
            f"   crewed obstacle {HELICOPTER} (REGA1, real ADS-B via OpenSky): provisional registration {action}, "
            f"r_o = {row.get('r_o')} m, v_o = {row.get('v_o'):.1f} m/s (fastest seen {speed:.1f} m/s); "
            f"declared link {LINK} ({LINK_SOURCE})"
        )
        return [HELICOPTER]

    return register


def _during_flight(echo: Echo, from_s: float) -> Callable[[FlightContext], contextlib.AbstractContextManager[object]]:
    @contextlib.contextmanager
    def replay(ctx: FlightContext) -> Iterator[object]:
        cred = ctx.issue("operator", CREWED_OPERATOR)
        env = {k: v for k, v in os.environ.items() if k not in ("UTM_BUS_DEV", "UTM_DATABASE_URL")}
        env["UTM_BUS_CREDENTIAL"] = str(cred)
        cmd = [
            sys.executable, "-m", "utm", "bridge", "adsb", "--recording", str(_recording()),
            "--realtime", "--retime", "--from-s", repr(from_s), "--registry", ctx.registry_url,
            "--operator", CREWED_OPERATOR, "--airspace", ctx.airspace, "--mode", "client",
            "--connect", ctx.endpoint, "--no-progress",
        ]  # fmt: skip
        echo(f"   replaying {_recording().name} from {from_s:g} s in (real time, retimed to now)")
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)  # our own child: stops cleanly and prints its summary
            try:
                _, err = proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
            summary = [line for line in (err or "").splitlines() if line.strip()]
            echo("   ADS-B bridge: " + " | ".join(summary[-4:]))

    return replay


def run_zurich(
    out_dir: Path,
    *,
    echo: Echo = print,
    keep_serving: bool = False,
    from_s: float = FROM_S,
    scenario: str | Path = SCENARIO,
) -> EndToEndRun:
    """Fly ``zurich.toml``'s drones with the real Rega flight replayed beside them; see the module docstring.

    ``scenario``/``from_s``: another scenario file (the test's shorter flight) and replay start.
    """
    _recording()  # a clear error before anything starts when 'traffic' is not installed
    return run_end_to_end(
        out_dir,
        scenario=str(scenario),
        cases=("live",),
        keep_serving=keep_serving,
        echo=echo,
        before_certify=_before_certify(echo),
        during_flight=_during_flight(echo, from_s),
    )
