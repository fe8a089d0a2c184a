"""``utm cluster up`` as a user runs it: endpoints printed, running until SIGTERM, every part stopped by pid."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from utm.cli.main import app

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_cluster_up_prints_its_endpoints_and_stops_every_part_on_sigterm(tmp_path: Path) -> None:
    where = tmp_path / "c"
    cmd = [sys.executable, "-m", "utm", "cluster", "up", "--workers", "1", "--routers", "2", "--dir", str(where)]
    cmd += ["--recorder"]
    out = (tmp_path / "out.log").open("w+b")
    proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while b"Ctrl-C or SIGTERM stops it." not in (tmp_path / "out.log").read_bytes():
            assert proc.poll() is None, (tmp_path / "out.log").read_text()
            assert time.monotonic() < deadline, (tmp_path / "out.log").read_text()
            time.sleep(0.2)
        about = json.loads((where / "cluster.json").read_text())
        printed = (tmp_path / "out.log").read_text()
        for r in about["routers"]:
            assert r["endpoint"] in printed
        assert about["api"] in printed and len(about["routers"]) == 2 and len(about["workers"]) == 1
        assert httpx.get(f"{about['api']}/healthz", timeout=5).json()["status"] == "ok"
        pids = [r["pid"] for r in about["routers"]] + [w["pid"] for w in about["workers"]]
        pids.append(about["recorder"]["pid"])
        assert all(not _gone(pid) for pid in pids)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 0, (tmp_path / "out.log").read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        out.close()
    assert all(_gone(pid) for pid in pids), "a part of the cluster outlived utm cluster up"
    assert "cluster stopped" in (tmp_path / "out.log").read_text()
    assert list((where / "recordings").glob("*.mcap")), "the recorder wrote no recording"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--routers", "0"], "--routers"),
        (["--database", "sqlite:///x.sqlite3"], "PostgreSQL"),
        (["--airspace", "a/b"], "airspace"),
    ],
)
def test_bad_input_is_refused_before_anything_starts(tmp_path: Path, args: list[str], message: str) -> None:
    from typer.testing import CliRunner

    where = tmp_path / "c"
    result = CliRunner().invoke(app, ["cluster", "up", "--dir", str(where), *args])
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert not where.exists()


def test_a_directory_that_holds_something_is_refused(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    (tmp_path / "keep.txt").write_text("mine")
    result = CliRunner().invoke(app, ["cluster", "up", "--dir", str(tmp_path)])
    assert result.exit_code == 2 and "not empty" in result.output, result.output
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_a_part_that_dies_stops_the_cluster_with_exit_code_1(tmp_path: Path) -> None:
    where = tmp_path / "c"
    cmd = [sys.executable, "-m", "utm", "cluster", "up", "--workers", "1", "--routers", "1", "--no-api"]
    out = (tmp_path / "out.log").open("w+b")
    proc = subprocess.Popen([*cmd, "--dir", str(where)], stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while not (where / "cluster.json").exists():
            assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "out.log").read_text()
            time.sleep(0.2)
        about = json.loads((where / "cluster.json").read_text())
        os.kill(about["workers"][0]["pid"], signal.SIGKILL)  # a crash of a part utm cluster up started
        assert proc.wait(timeout=60) == 1
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        out.close()
    printed = (tmp_path / "out.log").read_text()
    assert "worker-w1 exited" in printed and "cluster stopped" in printed, printed
    assert _gone(about["routers"][0]["pid"])
