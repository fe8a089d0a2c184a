"""``utm sim list`` / ``report`` and the refusals of ``utm sim run`` (no sockets)."""

from typer.testing import CliRunner

from utm.cli import app

runner = CliRunner()


def test_list_shows_the_paper_scenarios_and_their_cases():
    result = runner.invoke(app, ["sim", "list"])
    assert result.exit_code == 0, result.output
    assert "paper_one_obstacle" in result.output and "A,B,C" in result.output


def test_report_prints_the_pair_and_its_radius():
    result = runner.invoke(app, ["sim", "report", "paper_one_obstacle", "--case", "A", "--duration", "2"])
    assert result.exit_code == 0, result.output
    line = next(row for row in result.output.splitlines() if row.startswith("uav"))
    assert line.split()[:3] == ["uav", "obstacle", "15.30"]  # r_s + r_o = 5.30 + 10 (Table I, case A)


def test_bad_input_is_refused_before_anything_runs(tmp_path):
    for args, needle in (
        (["sim", "report", "no_such_scenario"], "neither"),
        (["sim", "report", "paper_one_obstacle", "--case", "Z"], "no case 'Z'"),
        (["sim", "run", "paper_one_obstacle", "--no-register", "--origin", "moon"], "--origin"),
        (["sim", "run", "paper_one_obstacle", "--api", "http://127.0.0.1:9", "--api-key", ""], "--api-key"),
        (["sim", "report", "paper_one_obstacle", "--noise", "adversarial", "--noise-option", "mode"], "KEY=VALUE"),
    ):
        result = runner.invoke(app, args, env={"UTM_DATA_DIR": str(tmp_path)})
        assert result.exit_code == 2, (args, result.output)
        assert needle in result.output, (args, result.output)
