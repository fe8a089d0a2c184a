"""``utm audit``: recover a cut-off recording, report on a recording, replay it through a fresh monitor.

Exit codes: 0 done (replay: identical alerts), 1 replay found differences,
2 unusable input (the message says why and what to do).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from utm.errors import DomainError

__all__ = ["app"]

app = typer.Typer(help="Post-flight audit of MCAP recordings.", no_args_is_help=True)

Files = Annotated[list[Path], typer.Argument(help="MCAP files of one recording (rotated files in any order).")]


def _fail(exc: Exception) -> typer.Exit:
    typer.echo(f"error: {exc}", err=True)
    return typer.Exit(2)


def _existing(files: list[Path]) -> list[Path]:
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise DomainError("files", f"not found: {', '.join(missing)}")
    return files


@app.command("recover")
def recover_cmd(
    src: Annotated[Path, typer.Argument(help="A cut-off MCAP file (no summary/footer).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The repaired file to write (must not exist).")],
) -> None:
    """Rewrite a cut-off file into a valid indexed one from its completed chunks."""
    from utm.audit.recover import recover

    try:
        result = recover(_existing([src])[0], out)
    except (DomainError, OSError) as exc:
        raise _fail(exc) from None
    typer.echo(
        f"recovered {result.messages} messages on {result.channels} channels into {out}; "
        f"last log time {result.last_log_time_ns} ns; "
        + ("the file was complete" if result.complete else f"cut: {result.stopped}")
    )


@app.command("report")
def report_cmd(
    files: Files,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the report as JSON here.")] = None,
    html_dir: Annotated[
        Path | None, typer.Option("--html", help="Write index.html and PNG plots into this folder.")
    ] = None,
) -> None:
    """Per directed pair and per broadcaster: what happened, and was it safe."""
    from utm.audit.render import render_html, render_json, render_text
    from utm.audit.report import report_files

    try:
        report = report_files(_existing(files))
    except (DomainError, OSError) as exc:
        raise _fail(exc) from None
    typer.echo(render_text(report), nl=False)
    if json_out is not None:
        json_out.write_text(render_json(report), encoding="utf-8")
        typer.echo(f"wrote {json_out}", err=True)
    if html_dir is not None:
        typer.echo(f"wrote {render_html(report, html_dir)}", err=True)


@app.command("replay")
def replay_cmd(
    files: Files,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the comparison as JSON here.")] = None,
    period: Annotated[
        float, typer.Option(min=0.001, help="Cycle period (s) when the file has no clock records.")
    ] = 0.1,
) -> None:
    """Feed the recorded broadcasts through a fresh monitor and compare its alerts with the recorded ones."""
    from utm.audit.replay import replay

    try:
        result = replay(_existing(files), period_s=period)
    except (DomainError, OSError) as exc:
        raise _fail(exc) from None
    typer.echo(
        f"replay ({result.mode}): {result.cycles} cycles, {result.samples} broadcasts; "
        f"alerts recorded {result.recorded}, replayed {result.replayed}, identical {result.matched}"
    )
    for note in result.notes:
        typer.echo(f"note: {note}")
    for a in result.missing:
        typer.echo(
            f"MISSING (recorded, not reproduced): {a.kind} {a.ownship_id} <- {a.obstacle_id} at {a.eval_time_ns}"
        )
    for a in result.extra:
        typer.echo(f"EXTRA (reproduced, not recorded): {a.kind} {a.ownship_id} <- {a.obstacle_id} at {a.eval_time_ns}")
    if json_out is not None:
        json_out.write_text(json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8")
    if not result.ok:
        raise typer.Exit(1)
