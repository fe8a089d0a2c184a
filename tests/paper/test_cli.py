"""`utm paper montecarlo` end to end on a tiny study."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from utm.cli.paper import app


@pytest.mark.slow
def test_montecarlo_command_writes_doc_tables_and_figures(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app,
        [
            "montecarlo",
            "-n",
            "3",
            "--seed",
            "5",
            "--duration",
            "4",
            "--arms",
            "f1_iid,f1_lossless",
            "--out",
            str(tmp_path),
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "results" / "montecarlo.json").read_text())
    assert data["seed"] == 5 and data["encounters_per_arm"] == 3
    assert {a["arm"] for a in data["arms"]} == {"f1_iid", "f1_lossless"}
    for name in ("mc-arms", "mc-held-age", "mc-runs", "mc-judges", "mc-ts", "mc-conservatism"):
        png = tmp_path / "img" / f"{name}.png"
        assert png.stat().st_size < 200_000
    text = (tmp_path / "montecarlo.md").read_text()
    assert "utm paper montecarlo --encounters 3 --seed 5" in text


def test_montecarlo_refuses_zero_encounters(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["montecarlo", "-n", "0", "--out", str(tmp_path)])
    assert result.exit_code != 0
    assert not any(tmp_path.iterdir())


def test_montecarlo_refuses_unknown_arms(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["montecarlo", "-n", "2", "--arms", "f1_iid,bogus", "--out", str(tmp_path)])
    assert result.exit_code != 0
    assert not any(tmp_path.iterdir())
