"""``utm schemas export``: write the generated JSON Schemas and OpenAPI document into ``schemas/``.

``--check`` regenerates in memory and fails if a checked-in file differs,
which is how CI keeps ``schemas/`` true to the code.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

app = typer.Typer(help="Generated schema files.", no_args_is_help=True)

# Each exporter returns {file name: JSON document}.
Exporter = Callable[[], dict[str, Any]]


def _exporters() -> list[Exporter]:
    # Imported here, not at module level: `utm --help` need not load the API and the wire types.
    from utm.api.openapi import export_openapi
    from utm.audit.records import export_audit_schemas
    from utm.wire.schemas import export_wire_schemas

    return [export_openapi, export_wire_schemas, export_audit_schemas]


def render(doc: Any) -> str:
    return json.dumps(doc, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


@app.command("export")
def export(
    out_dir: Annotated[Path, typer.Option(help="Target folder.")] = Path("schemas"),
    check: Annotated[bool, typer.Option(help="Fail if a file would change instead of writing it.")] = False,
) -> None:
    """Regenerate every schema file from the code's own types."""
    stale: list[str] = []
    for exporter in _exporters():
        for name, doc in exporter().items():
            path = out_dir / name
            text = render(doc)
            if check:
                if not path.exists() or path.read_text(encoding="utf-8") != text:
                    stale.append(str(path))
            else:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(text, encoding="utf-8")
                typer.echo(f"wrote {path}")
    if stale:
        typer.echo("out of date (run `make schemas`): " + ", ".join(stale), err=True)
        raise typer.Exit(1)
