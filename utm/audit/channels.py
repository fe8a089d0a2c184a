"""Which JSON Schema each MCAP channel registers, by the kind of its topic.

The schema bytes are the documents of ``schemas/`` exactly as ``utm schemas
export`` writes them (same generator, same rendering), so a recorded file
carries the very schemas CI checks; ``tests/audit`` compares them byte for
byte with the files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from typing import Any, Final

from mcap.well_known import MessageEncoding, SchemaEncoding

from utm.audit.foxglove import SCENE_SCHEMA_NAME
from utm.audit.records import SCENE_SCHEMA_FILE, export_audit_schemas
from utm.wire.schemas import export_wire_schemas

__all__ = ["RAW_ENCODING", "SCHEMA_FILE_OF_KIND", "ChannelSchema", "schema_for_kind"]

SCHEMA_FILE_OF_KIND: Final[dict[str, str]] = {
    "state": "vehicle_state.schema.json",
    "truth": "vehicle_state.schema.json",
    "batch": "state_batch.schema.json",
    "alerts": "alert.schema.json",
    "links": "link_report.schema.json",
    "audit/rejections": "rejection.schema.json",
    "audit/certificates": "certificate_event.schema.json",
    "audit/recorder": "recorder_status.schema.json",
    "audit/scene": SCENE_SCHEMA_FILE,
    "audit/clock": "clock_read.schema.json",
    "audit/registry": "registry_load.schema.json",
}
"""Topic kind (:func:`utm.audit.topics.kind_of`) -> file in ``schemas/``."""

_TYPE_NAMES: Final[dict[str, str]] = {
    "vehicle_state.schema.json": "utm.v1.VehicleState",
    "state_batch.schema.json": "utm.v1.StateBatch",
    "alert.schema.json": "utm.v1.Alert",
    "link_report.schema.json": "utm.v1.LinkReport",
    "rejection.schema.json": "utm.v1.Rejection",
    "certificate_event.schema.json": "utm.v1.CertificateEvent",
    "recorder_status.schema.json": "utm.v1.RecorderStatus",
    "clock_read.schema.json": "utm.v1.ClockRead",
    "registry_load.schema.json": "utm.v1.RegistryLoad",
    SCENE_SCHEMA_FILE: SCENE_SCHEMA_NAME,
}

RAW_ENCODING: Final = "application/octet-stream"
"""Message encoding of a channel whose topic is outside the key space: bytes kept, nothing claimed."""


@dataclass(frozen=True, slots=True)
class ChannelSchema:
    """What to register for one channel: schema ``name``, ``encoding``, ``data`` and the message encoding."""

    name: str
    encoding: str
    data: bytes
    message_encoding: str


def render(doc: Any) -> bytes:
    """The bytes ``utm schemas export`` writes for ``doc`` (sorted keys, two-space indent, final newline)."""
    return (json.dumps(doc, indent=2, sort_keys=True, ensure_ascii=False) + "\n").encode("utf-8")


@cache
def _documents() -> dict[str, bytes]:
    docs = {**export_wire_schemas(), **export_audit_schemas()}
    return {name: render(doc) for name, doc in docs.items()}


def schema_for_kind(kind: str | None) -> ChannelSchema | None:
    """The schema of a topic kind, or ``None`` for a topic outside the key space (raw channel, no schema)."""
    if kind is None:
        return None
    file_name = SCHEMA_FILE_OF_KIND[kind]
    return ChannelSchema(
        name=_TYPE_NAMES[file_name],
        encoding=SchemaEncoding.JSONSchema,
        data=_documents()[file_name],
        message_encoding=MessageEncoding.JSON,
    )
