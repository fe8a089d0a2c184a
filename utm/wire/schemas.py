"""JSON Schemas (Draft 2020-12) of the wire messages, generated from :mod:`utm.wire.messages`.

``utm schemas export`` writes them into ``schemas/``; ``--check`` (in
``make check``) fails when a checked-in file no longer matches the code.
The same documents are registered in every MCAP channel, so each schema is
self-contained: ``$schema``, ``$id``, ``title``, ``description`` at the top,
the message's own definition inlined at the root and the types it refers to
under ``$defs``.
"""

from __future__ import annotations

from typing import Any, Final

import msgspec

from utm.wire.messages import Alert, LinkReport, Rejection, StateBatch, VehicleState

__all__ = ["DRAFT", "MESSAGES_VERSION", "SCHEMA_FILES", "export_wire_schemas", "schema_for", "schema_id"]

DRAFT: Final = "https://json-schema.org/draft/2020-12/schema"
MESSAGES_VERSION: Final = "v1"
"""Version of the message types (``$id``, ``title``).  The key layout has its own version
(:data:`utm.wire.keys.VERSION`, ``v2`` since the operator chunk); the messages did not change with it."""

SCHEMA_FILES: Final[dict[str, type[msgspec.Struct]]] = {
    "vehicle_state.schema.json": VehicleState,
    "state_batch.schema.json": StateBatch,
    "alert.schema.json": Alert,
    "link_report.schema.json": LinkReport,
    "rejection.schema.json": Rejection,
}
"""File name in ``schemas/`` -> message type."""


def schema_id(file_name: str) -> str:
    """The ``$id`` of a schema file: a URN, so nothing pretends to be a resolvable URL."""
    return f"urn:utm:wire:{MESSAGES_VERSION}:{file_name.removesuffix('.schema.json')}"


def schema_for(file_name: str) -> dict[str, Any]:
    """The self-contained JSON Schema document of one file in :data:`SCHEMA_FILES`."""
    type_ = SCHEMA_FILES[file_name]
    generated = msgspec.json.schema(type_)
    defs: dict[str, Any] = dict(generated["$defs"])
    root = defs.pop(type_.__name__)
    doc: dict[str, Any] = {
        "$schema": DRAFT,
        "$id": schema_id(file_name),
        "title": f"utm/{MESSAGES_VERSION} {root.pop('title')}",
        "description": root.pop("description"),
    }
    doc.update(root)
    if defs:
        doc["$defs"] = defs
    return doc


def export_wire_schemas() -> dict[str, dict[str, Any]]:
    """Every wire schema, ``{file name: document}``, for ``utm schemas export``."""
    return {name: schema_for(name) for name in SCHEMA_FILES}
