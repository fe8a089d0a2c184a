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
    encounters: Annotated[int, typer.Option("--encounters", "-n", min=1, help="Encounters per arm.")] = 10000,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of every random draw.")] = 2022,
    out: Annotated[Path, typer.Option("--out", help="Docs folder: montecarlo.md, img/, results/.")] = Path("docs"),
    duration: Annotated[float, typer.Option("--duration", min=1.0, help="Simulated seconds per encounter.")] = 40.0,
    risk: Annotated[
        float, typer.Option("--risk", min=1e-15, max=0.5, help="Formula 2 run-bound risk target per flight hour.")
    ] = 1e-6,
    arms: Annotated[str | None, typer.Option("--arms", help="Comma-separated subset of arms (default: all).")] = None,
) -> None:
    """Monte Carlo study: formula 1's gap, formula 2's guarantees, the monitor (writes docs/montecarlo.md)."""
    from utm.paper.mc_report import write_montecarlo
    from utm.paper.montecarlo import ARMS, run_study

    names = None if arms is None else tuple(a.strip() for a in arms.split(",") if a.strip())
    known = {a.name for a in ARMS}
    if names is not None and (not names or set(names) - known):
        raise typer.BadParameter(f"arms must be among {', '.join(sorted(known))}", param_hint="--arms")
    result = run_study(encounters, seed, duration=duration, risk_per_hour=risk, names=names, progress=typer.echo)
    command = f"utm paper montecarlo --encounters {encounters} --seed {seed} --out {out}"
    if duration != 40.0:
        command += f" --duration {duration:g}"
    if risk != 1e-6:
        command += f" --risk {risk:g}"
    if names is not None:
        command += f" --arms {','.join(names)}"
    for path in write_montecarlo(result, out, command):
        typer.echo(f"wrote {path}")
    for a in result.arms:
        typer.echo(
            f"{a.arm}: {a.collisions.k}/{a.n} collisions "
            f"(95 % CI {100 * a.collisions.low:.2f}-{100 * a.collisions.high:.2f} %), {a.silent.k} silent"
        )
    typer.echo(f"wall {result.wall_s:.0f} s")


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
