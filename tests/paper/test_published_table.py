"""The radius table of `utm paper radii`/`reproduce`: five of seven published radii follow from the formula."""

import json

from typer.testing import CliRunner

from utm.cli.paper import app
from utm.paper.published import reproduce


def test_which_radii_match() -> None:
    rows = {r.published.name: r for r in reproduce()}
    matching = {name for name, r in rows.items() if r.matches}
    assert matching == {
        "Table I case A",
        "Table I case B",
        "Table I case C",
        "Cooperative simulation",
        "Flight experiment 2",
    }
    assert round(rows["Flight experiment 1"].computed, 2) == 0.44
    assert round(rows["Flight experiment 3"].computed, 2) == 0.24
    for name in ("Flight experiment 1", "Flight experiment 3"):
        assert rows[name].published.note  # every mismatch carries its explanation


def test_condition_iii_as_the_paper_sets_it() -> None:
    rows = {r.published.name: r for r in reproduce()}
    assert rows["Table I case B"].condition_iii
    assert not rows["Table I case C"].condition_iii
    assert not rows["Cooperative simulation"].condition_iii


def test_cli_json_lists_every_radius() -> None:
    out = CliRunner().invoke(app, ["radii", "--json"])
    assert out.exit_code == 0, out.output
    data = json.loads(out.output)
    assert len(data) == 7
    assert sum(row["matches"] for row in data) == 5
