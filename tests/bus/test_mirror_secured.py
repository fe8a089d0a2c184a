"""The issue's mirror attack during case C, against the secured bus of ``make run``: nothing gets through.

``run_end_to_end`` flies case C over ``utm router --bus`` (TLS, mutual TLS, ACL from the registry) exactly
as ``make run`` does; during the flight :mod:`tests.bus.mirror_attacker` runs in its own process with the
credential of another operator, ``intruder``.  It tries to mirror the obstacle's broadcasts (next sequence
numbers, 3 km away) and to lock it out blindly (sequence numbers from 1,000,000), on the victim's key and on
its own.  An anonymous session is refused at connect.  Then:

- the router denied its subscription (it saw none of the real broadcasts) and every put on the victim's key
  (the service's recording, which holds everything the service received, has none of them);
- what it put on its own key reached the monitor and was refused as ``foreign_operator``: 0 accepted;
- the real broadcaster was not locked out (no duplicate or replayed refusals beyond the flight's own), and
  case C's violation was raised.
"""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.bus.mirror_attacker import FORGED_SEQ
from utm.audit.reading import iter_recording
from utm.endtoend import FlightContext, run_end_to_end
from utm.wire import decode_state

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
VICTIM = "obstacle"
FOREIGN = "utm_monitor_rejections_total:foreign_operator"


def _metrics(text: str) -> dict[str, float]:
    out = {}
    for name, label, value in re.findall(r'^(utm_monitor_\w+)(?:\{kind="([^"]*)"\})? (\S+)$', text, re.M):
        out[f"{name}:{label}" if label else name] = float(value)
    return out


def test_the_mirror_attack_during_case_c_gets_nothing_accepted_and_the_violation_is_raised(tmp_path: Path) -> None:
    seen: dict[str, object] = {}

    @contextlib.contextmanager
    def attacker(ctx: FlightContext) -> Iterator[None]:
        r = ctx.admin.post("/v1/operators", json={"id": "intruder", "name": "Another fleet"})
        assert r.status_code == 201, r.text
        cred = ctx.issue("operator", "intruder")
        # Without a credential it would not even get a session.
        ca = cred / "ca.pem"
        anon = subprocess.run(
            [sys.executable, "-m", "tests.bus.bus_client", "--connect", ctx.endpoint, "--ca", str(ca)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        seen["anonymous"] = (anon.returncode, anon.stdout)
        before = _metrics(ctx.admin.get("/metrics").text)
        cmd = [sys.executable, "-m", "tests.bus.mirror_attacker", "--connect", ctx.endpoint]
        cmd += ["--credential", str(cred), "--airspace", ctx.airspace, "--victim-operator", ctx.operator]
        cmd += ["--vehicle", VICTIM, "--own-operator", "intruder", "--for", "120"]
        cmd += ["--lat0", str(ctx.origin[0]), "--lon0", str(ctx.origin[1]), "--alt0", str(ctx.origin[2])]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "attacking", proc.stderr
            yield
        finally:
            proc.terminate()
            out, _ = proc.communicate(timeout=60)
        attack = json.loads(out.strip().splitlines()[-1])
        seen["attacker"], seen["before"] = attack, before
        # Wait (bounded) until the monitor has taken in the last of them, then read its counters.
        deadline = time.monotonic() + 20
        while True:
            after = _metrics(ctx.admin.get("/metrics").text)
            refused = after.get(FOREIGN, 0.0) - before.get(FOREIGN, 0.0)
            if refused >= attack["own_key"] or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        seen["after"] = after

    lines: list[str] = []
    result = run_end_to_end(tmp_path / "run", cases=("C",), echo=lines.append, during_flight=attacker)
    text = "\n".join(lines)

    assert seen["anonymous"][0] == 3 and "refused" in seen["anonymous"][1], seen["anonymous"]  # type: ignore[index]
    attack = seen["attacker"]
    assert isinstance(attack, dict)
    assert attack["victim_key"] > 1000 and attack["own_key"] > 1000, attack  # it did attack, all flight long
    assert attack["real_seen"] == 0, attack  # its subscription to the victim's states was denied
    before, after = seen["before"], seen["after"]
    assert isinstance(before, dict) and isinstance(after, dict)

    def delta(name: str) -> float:
        return after.get(name, 0.0) - before.get(name, 0.0)

    # What reached the monitor from it (its own key) was refused, none accepted ...
    refusals = {k: delta(k) for k in after if k.startswith("utm_monitor_rejections_total") and delta(k)}
    assert delta(FOREIGN) == attack["own_key"], (refusals, attack)
    # ... and the real broadcasts were not locked out (the flight's own late packets only, a handful at most).
    accepted = delta("utm_monitor_accepted_total")
    locked_out = delta("utm_monitor_rejections_total:duplicate") + delta("utm_monitor_rejections_total:replayed")
    assert accepted > 1000 and locked_out <= 0.01 * accepted, (accepted, locked_out)
    # The service's recording: nothing forged on the victim's key; the own-key forgeries were received.
    forged_on_victim = forged_on_own = 0
    for rec in iter_recording(result.recordings):
        if rec.kind != "state" or not rec.topic.endswith(f"/{VICTIM}"):
            continue
        st = decode_state(rec.data)
        if st.seq >= FORGED_SEQ:
            if "/state/intruder/" in rec.topic:
                forged_on_own += 1
            else:
                forged_on_victim += 1
    assert forged_on_victim == 0 and forged_on_own > 0
    # Case C's violation is raised, as without an attacker.
    (outcome,) = result.outcomes
    assert outcome.alerts["violation"] >= 1, text
    assert "bus: TLS + mutual TLS + ACL router" in text
