"""The audit files pass validation by ``@mcap/core`` under Node.js, a reader that is not the Python ``mcap`` package.

The validator (``tests/audit/node/``) is installed with npm from the npm
registry into ``~/.cache/utm/audit-node/<hash of package.json>`` the first
time.  Skipped only when ``node`` is not on the PATH.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.audit.conftest import AIRSPACE, FRAME, T0, alert, state
from utm.audit import Recorder, RecorderConfig
from utm.audit.records import CertificateEvent
from utm.audit.recover import recover
from utm.wire import encode, keys

NODE_DIR = Path(__file__).resolve().parent / "node"
NODE = shutil.which("node")

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(NODE is None, reason="node (Node.js) is not installed: cannot run the @mcap/core validator"),
]


@pytest.fixture(scope="module")
def validator() -> Path:
    package = (NODE_DIR / "package.json").read_bytes()
    cache_root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    target = cache_root / "utm" / "audit-node" / hashlib.sha256(package).hexdigest()[:16]
    target.mkdir(parents=True, exist_ok=True)
    (target / "package.json").write_bytes(package)
    shutil.copy(NODE_DIR / "validate.mjs", target / "validate.mjs")
    if not (target / "node_modules" / "@mcap" / "core" / "package.json").exists():
        npm = shutil.which("npm")
        assert npm is not None, "node is installed but npm is not: cannot install @mcap/core"
        done = subprocess.run(
            [npm, "install", "--no-audit", "--no-fund", "--ignore-scripts"],
            cwd=target,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, f"npm install failed:\n{done.stderr}"
    return target


def _validate(validator: Path, *files: Path) -> subprocess.CompletedProcess[str]:
    assert NODE is not None
    return subprocess.run(
        [NODE, "validate.mjs", *map(str, files)], cwd=validator, capture_output=True, text=True, timeout=120
    )


def _record(tmp_path: Path) -> Path:
    cfg = RecorderConfig(out_dir=tmp_path / "rec", airspace=AIRSPACE, frame=FRAME, flush_interval_s=0.05)
    with Recorder(cfg) as rec:
        rec.record_certificate(CertificateEvent("issued", "c1", "a", "b", 3.0, 4.0, T0, r_m=0.5))
        for i in range(200):
            for k, vid in enumerate(("a", "b")):
                s = state(vid, i, T0 + i * 50_000_000, east_m=20.0 * k - i * 0.05)
                rec.record(keys.state_key(AIRSPACE, "op", vid), encode(s), s.send_time_ns + 3_000_000, s.send_time_ns)
            if i % 50 == 0:
                rec.record_alert(alert("advisory", T0 + i * 50_000_000, 6.0, 4.0), "op", T0 + i * 50_000_000)
    [path] = rec.stats().files
    return path


def _python_view(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, channel, _ in make_reader(f).iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_recorded_file_passes_mcap_core_indexed_and_stream_readers(validator: Path, tmp_path: Path) -> None:
    path = _record(tmp_path)
    done = _validate(validator, path)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    idx, stream = report["indexed"], report["stream"]
    assert idx["byTopic"] == _python_view(path)
    assert idx["messages"] == idx["statisticsMessageCount"] == stream["messages"]
    assert stream["footer"] and stream["done"]
    assert idx["jsonErrors"] == 0 and idx["outOfOrder"] == 0
    assert {s["encoding"] for s in idx["schemas"]} == {"jsonschema"}
    assert {c["messageEncoding"] for c in idx["channels"]} == {"json"}
    names = {c["topic"]: c["schemaName"] for c in idx["channels"]}
    assert names[f"utm/v2/{AIRSPACE}/audit/scene"] == "foxglove.SceneUpdate"
    assert names[keys.state_key(AIRSPACE, "op", "a")] == "utm.v1.VehicleState"
    assert idx["metadata"][:2] == ["utm.recording", "utm.registry"]


def test_cut_file_fails_mcap_core_and_its_recovery_passes(validator: Path, tmp_path: Path) -> None:
    path = _record(tmp_path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert _validate(validator, cut).returncode != 0
    fixed = tmp_path / "fixed.mcap"
    result = recover(cut, fixed)
    done = _validate(validator, fixed)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["indexed"]["messages"] == result.messages > 0
    assert "utm.recovered" in report["indexed"]["metadata"]
