"""``utm paper``: reproduce the paper's published numbers and simulations, and the Monte Carlo study."""

from __future__ import annotations

import json
from pathlib import Path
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


@app.command("montecarlo")
def montecarlo(
    encounters: Annotated[int, typer.Option("--encounters", "-n", min=1, help="Encounters per arm.")] = 2000,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of every random draw.")] = 2022,
    out: Annotated[Path, typer.Option("--out", help="Docs folder: montecarlo.md, img/, results/.")] = Path("docs"),
    duration: Annotated[float, typer.Option("--duration", min=1.0, help="Simulated seconds per encounter.")] = 45.0,
) -> None:
    """Monte Carlo safety study of Theorem 2's radius (writes docs/montecarlo.md, figures and tables)."""
    from utm.paper.mc_report import write_montecarlo
    from utm.paper.montecarlo import run_study

    result = run_study(encounters, seed, duration=duration, progress=typer.echo)
    command = f"utm paper montecarlo --encounters {encounters} --seed {seed} --out {out}"
    if duration != 45.0:
        command += f" --duration {duration:g}"
    for path in write_montecarlo(result, out, command):
        typer.echo(f"wrote {path}")
    c = result.arm("certified")
    typer.echo(
        f"certified r_s, condition (iii): {c.collisions.k}/{c.n} collisions "
        f"(95 % CI {100 * c.collisions.low:.2f}-{100 * c.collisions.high:.2f} %); wall {result.wall_s:.0f} s"
    )


@app.command("reproduce")
def reproduce_cmd(
    out: Annotated[Path, typer.Option("--out", help="Docs folder: reproduction.md, img/, results/.")] = Path("docs"),
) -> None:
    """Reproduce Section IV: radii, simulations, assumption check, formation/deadlock (writes docs/reproduction.md)."""
    from utm.paper.reproduce import run_reproduction, write_reproduction

    rep = run_reproduction(out / "img", progress=typer.echo)
    for path in [*rep.figures, *write_reproduction(rep, out, f"utm paper reproduce --out {out}")]:
        typer.echo(f"wrote {path}")
    typer.echo(f"done in {rep.wall_s:.0f} s")
