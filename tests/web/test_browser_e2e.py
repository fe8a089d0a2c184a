"""The page in a real headless browser against the real service flying the paper's case C.

``utm serve`` (REST API, monitor, page) runs in a subprocess on loopback
with a temporary data directory and a Zenoh peer listening on a free
loopback port; ``utm sim run paper_one_obstacle --case C`` registers and
certifies the pair through the REST API and publishes over Zenoh in real
time.  Debian's ``chromium`` (never a downloaded browser build) is driven
by ``playwright-core`` from the npm registry (``tests/web/node``, installed
with ``npm ci`` into ``~/.cache/utm/web-node/<lock hash>``): the page loads,
asks for the key, shows both vehicles and then the violation alert the
monitor raises, and makes no request off the service's origin.  The
screenshot is kept in ``test-artifacts/web/``.

Skipped, with the reason, when chromium or Node.js is missing — unless
``UTM_REQUIRE_BROWSER=1`` (set by ``.ci/run``), which turns the skip into a failure.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from utm.core import separation_core
from utm.loopback import free_port

ROOT = Path(__file__).resolve().parents[2]
NODE_DIR = Path(__file__).resolve().parent / "node"
ARTIFACTS = ROOT / "test-artifacts" / "web"
UTM = str(Path(sys.executable).with_name("utm"))
CHROMIUM = os.environ.get("UTM_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
NODE, NPM = shutil.which("node"), shutil.which("npm")

# The scenario's airspace and ENU origin (sim_agents/scenarios/paper_one_obstacle.toml).
AIRSPACE = {"UTM_AIRSPACE": "paper", "UTM_AIRSPACE_LAT0": "39.98", "UTM_AIRSPACE_LON0": "116.35"}
AIRSPACE["UTM_AIRSPACE_ALT0"] = "50"


def _missing() -> str | None:
    if not Path(CHROMIUM).exists():
        return f"no chromium at {CHROMIUM} (apt-get install -y chromium)"
    if NODE is None or NPM is None:
        return "Node.js/npm not installed: cannot run playwright-core"
    return None


@pytest.fixture(scope="module")
def driver() -> Path:
    """playwright-core installed from the lock file into a cache folder (no browser download)."""
    reason = _missing()
    if reason is not None:
        if os.environ.get("UTM_REQUIRE_BROWSER") == "1":
            pytest.fail(f"UTM_REQUIRE_BROWSER=1 but {reason}")
        pytest.skip(reason)
    lock = (NODE_DIR / "package-lock.json").read_bytes()
    cache_root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    target = cache_root / "utm" / "web-node" / hashlib.sha256(lock).hexdigest()[:16]
    target.mkdir(parents=True, exist_ok=True)
    for name in ("package.json", "package-lock.json", "e2e.mjs", "replay.mjs"):
        shutil.copy(NODE_DIR / name, target / name)
    if not (target / "node_modules" / "playwright-core" / "package.json").exists():
        assert NPM is not None
        done = subprocess.run(
            [NPM, "ci", "--no-audit", "--no-fund", "--ignore-scripts"],
            cwd=target,
            capture_output=True,
            text=True,
            timeout=300,
            env=os.environ | {"PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD": "1"},
        )
        assert done.returncode == 0, f"npm ci failed:\n{done.stderr}"
    return target


def _key(env: dict[str, str], role: str) -> str:
    out = subprocess.run(
        [UTM, "keys", "create", "--role", role], env=env, capture_output=True, text=True, check=True, timeout=60
    )
    return out.stdout.strip()


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def _serving(data_dir: Path, env: dict[str, str], log_path: Path) -> Iterator[str]:
    """``utm serve`` on a free loopback port with ``env``, until the block ends; yields its base URL."""
    port = free_port()
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            [UTM, "serve", "--port", str(port)],
            env=env | {"UTM_DATA_DIR": str(data_dir)},
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 60
            while True:
                assert proc.poll() is None, log_path.read_text()
                try:
                    health = httpx.get(f"{base}/healthz", timeout=1)
                    if health.status_code == 200 and all(health.json()["checks"].values()):
                        break
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, "utm serve did not come up:\n" + log_path.read_text()
                time.sleep(0.2)
            yield base
        finally:
            _stop(proc)


def _clean_env(data_dir: Path) -> dict[str, str]:
    return (
        {k: v for k, v in os.environ.items() if not k.startswith("UTM_")}
        | AIRSPACE
        | {"UTM_DATA_DIR": str(data_dir), "UTM_BUS_DEV": "1"}
    )


@pytest.fixture
def service(tmp_path: Path) -> Iterator[tuple[str, dict[str, str], str, str]]:
    """``utm serve`` on loopback: (base URL, environment for clients, admin key, auditor key)."""
    zenoh = f"tcp/127.0.0.1:{free_port()}"
    data = tmp_path / "data"
    base_env = _clean_env(data)
    admin, auditor = _key(base_env, "admin"), _key(base_env, "auditor")
    log_path = tmp_path / "serve.log"
    with _serving(data, base_env | {"UTM_ZENOH_LISTEN": json.dumps([zenoh])}, log_path) as base:
        yield base, base_env | {"UTM_SIM_ZENOH": zenoh}, admin, auditor
    text = log_path.read_text()
    assert admin not in text and auditor not in text, "a secret reached the service log"


def _node(driver: Path, script: str, key: str, *args: str, timeout: float = 120) -> dict[str, object]:
    assert NODE is not None
    done = subprocess.run(
        [NODE, script, *args],
        cwd=driver,
        input=key,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=os.environ | {"UTM_CHROMIUM": CHROMIUM},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result: dict[str, object] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.integration
@pytest.mark.slow
def test_page_shows_case_c_vehicles_and_violation(driver: Path, service: tuple[str, dict[str, str], str, str]) -> None:
    base, env, admin, auditor = service
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "live-case-c.png"
    shot.unlink(missing_ok=True)
    assert NODE is not None
    browser = subprocess.Popen(
        [NODE, "e2e.mjs", base + "/", str(shot), "90", "uav", "obstacle"],
        cwd=driver,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"UTM_CHROMIUM": CHROMIUM},
    )
    assert browser.stdin is not None
    browser.stdin.write(auditor)
    browser.stdin.close()
    browser.stdin = None  # written and closed: communicate() only reads
    try:
        sim_env = {k: v for k, v in env.items() if k != "UTM_SIM_ZENOH"}
        fly = ["sim", "run", "paper_one_obstacle", "--case", "C", "--duration", "16", "--api", base, "--certify"]
        fly.append("--no-progress")  # 16 s of the scenario: the obstacle passes at 8 s, the violation follows
        sim = subprocess.run(
            [UTM, *fly, "--connect", env["UTM_SIM_ZENOH"]],
            env=sim_env | {"UTM_API_KEY": admin},
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert sim.returncode == 0, sim.stderr[-3000:]
        out, err = browser.communicate(timeout=120)
    finally:
        if browser.poll() is None:
            browser.kill()
            browser.communicate()
    assert browser.returncode == 0, err[-3000:]
    result = json.loads(out.strip().splitlines()[-1])
    (ARTIFACTS / "live-case-c.json").write_text(json.dumps(result, indent=1))
    assert result.get("ok"), result.get("error")
    assert result["dataBeforeKey"] is False  # no key, no data
    assert result["vehiclesShown"] == 2 and sorted(result["ids"]) == ["obstacle", "uav"]
    kind, pair, _e_o_now, radius, cert = result["violationRow"].split("\t")  # open (with hysteresis): e_o now
    assert kind == "violation" and pair == "uav ← obstacle" and cert
    # the threshold is the monitor's default, Theorem A': S + b + b_o of Table I case C (22.30 m) plus
    # v_m a_own + v_o a_o, with both tracks at least the injected 2 s old (10 and 5 m/s)
    core = float(separation_core(5.0, 10.0, (10.0 + 5.0) / 5.0)) + 5.0 + 2.0
    assert core + 15.0 * 2.0 <= float(radius) <= core + 15.0 * 3.0, radius
    assert result["violationLogged"] >= 1
    # the alert itself: ||e_o|| below the threshold when the monitor raised it (the row shows it now: the ages,
    # and with them the threshold, move a little from cycle to cycle)
    found = re.search(r"uav ← obstacle ‖e_o‖ ([\d.]+) m vs ([\d.]+) m · cert (\S+)", result["violationAlert"])
    assert found, result["violationAlert"]
    assert float(found[1]) < float(found[2]) and cert.startswith(found[3][:8])
    assert float(found[2]) == pytest.approx(float(radius), abs=1.0)
    assert "22.31" in result["pairValues"] and result["seriesPoints"] > 10
    assert "v_m\n10.00 m/s" in result["vehicleDetails"] and "CERTIFICATES IN FORCE (1)" in result["vehicleDetails"]
    assert result["offOrigin"] == [], "the page contacted something other than the service"
    assert all(u.startswith((base, base.replace("http", "ws", 1))) for u in result["requests"])
    assert result["consoleErrors"] == [] and result["pageErrors"] == []
    assert shot.stat().st_size > 10_000


@pytest.mark.integration
@pytest.mark.slow
def test_page_replays_a_recording_of_case_c(driver: Path, tmp_path: Path) -> None:
    """A recording in the data directory, picked in the source menu, replays with its recorded violation."""
    from tests.audit.paper_cases import record_paper_case

    data = tmp_path / "data"
    _, path, _ = record_paper_case(data / "recordings", "paper_one_obstacle", "C", duration_s=12.0)
    env = _clean_env(data) | {"UTM_MONITOR_ENABLED": "false", "UTM_AUDIT_ENABLED": "false"}
    auditor = _key(env, "auditor")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "replay-case-c.png"
    name = f"recordings/{path.name}"
    with _serving(data, env, tmp_path / "serve.log") as base:
        result = _node(driver, "replay.mjs", auditor, base + "/", name, str(shot))
    (ARTIFACTS / "replay-case-c.json").write_text(json.dumps(result, indent=1))
    assert result.get("ok"), result.get("error")
    assert result["sourceLabel"] == f"replay: {name}"
    assert str(result["violationRow"]).startswith("violation\tuav ← obstacle")
    assert result["ended"] and result["offOrigin"] == [] and result["consoleErrors"] == []
