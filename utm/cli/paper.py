"""``utm paper``: reproduce the paper's published numbers."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from utm.paper.published import reproduce

app = typer.Typer(help="Reproduce the paper (Quan, Fu, Cai 2022).", no_args_is_help=True)


@app.command("radii")
def radii(as_json: Annotated[bool, typer.Option("--json", help="JSON instead of a table.")] = False) -> None:
    """Every radius the paper reports: inputs, computed value, paper value."""
    rows = reproduce()
    if as_json:
        typer.echo(
            json.dumps(
                [
                    {
                        "name": r.published.name,
                        "section": r.published.section,
                        "paper": r.published.paper,
                        "computed": r.computed,
                        "matches": r.matches,
                        "condition_iii": r.condition_iii,
                        "note": r.published.note,
                        "inputs": {k: float(v) for k, v in vars(r.published.inputs).items()},
                    }
                    for r in rows
                ],
                indent=2,
            )
        )
        return
    typer.echo(f"{'case':<26} {'section':<8} {'paper':>7} {'computed':>9}  {'match':<5} cond.(iii)")
    for r in rows:
        typer.echo(
            f"{r.published.name:<26} {r.published.section:<8} {r.published.paper:>7.2f} {r.computed:>9.4f}  "
            f"{'yes' if r.matches else 'NO':<5} {'holds' if r.condition_iii else 'fails'}"
        )
    for r in rows:
        if not r.matches:
            typer.echo(f"\n{r.published.name}: {r.published.note}")
