"""``utm run``: the main job (``make run``): the paper's scenarios end to end through the service."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from utm.endtoend import default_out_dir, run_end_to_end
from utm.endtoend_explain import explain_case


def run(
    out: Annotated[Path | None, typer.Option(help="Output folder (default var/run/<UTC time>).")] = None,
    scenario: Annotated[str, typer.Option(help="Scenario to fly.")] = "paper_one_obstacle",
    cases: Annotated[str, typer.Option(help="Comma-separated cases, flown one after the other.")] = "B,C",
    keep_serving: Annotated[bool, typer.Option(help="Keep the service running after the flights (Ctrl-C).")] = False,
    formula: Annotated[
        str | None,
        typer.Option(help="Certify by this formula (default: the service's, utm/held-age-bound = formula 2)."),
    ] = None,
    risk_per_hour: Annotated[
        float | None, typer.Option(help="Formula 2: risk per flight hour of a longer loss run (default 1e-6).")
    ] = None,
) -> None:
    """Start utm serve, certify the paper's vehicles over REST, fly them over Zenoh, print live alerts, audit.

    ``--scenario zurich`` is the real-data demo: the recorded Rega helicopter flight of the ``traffic``
    package's samples replayed by the ADS-B bridge among simulated drones (docs/bridges.md).
    """
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per request would bury the alerts
    if scenario == "zurich":
        from utm.bridge.samples import SampleDataMissingError
        from utm.endtoend_zurich import run_zurich

        try:
            result = run_zurich(out or default_out_dir(), echo=typer.echo, keep_serving=keep_serving)
        except SampleDataMissingError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
    else:
        result = run_end_to_end(
            out or default_out_dir(),
            scenario=scenario,
            cases=tuple(c.strip() for c in cases.split(",") if c.strip()),
            keep_serving=keep_serving,
            echo=typer.echo,
            formula=formula,
            risk_per_hour=risk_per_hour,
        )
    typer.echo("\n== summary")
    for o in result.outcomes:
        first = f", first at {o.first_violation_s:.2f} s after take-off" if o.first_violation_s is not None else ""
        formulas = ", ".join(sorted({c.formula for c in o.certified})) or "?"
        typer.echo(f"  {o.scenario} case {o.case} ({formulas}): {o.alerts['violation']} violation alert(s){first}")
        for line in explain_case(o, result.report):
            typer.echo(line)
    typer.echo(f"  recordings: {', '.join(str(p) for p in result.recordings) or 'none'}")
    if result.report_html:
        typer.echo(f"  report: {result.report_html}")
