"""Message types that only the audit log carries: certificate events and the recorder's status.

Wire messages (broadcasts, alerts, link reports, rejections) are
:mod:`utm.wire`'s; these two exist because nothing else puts them on a
channel.  Like the wire types they are closed msgspec Structs, and their
JSON Schemas are exported into ``schemas/`` (``utm schemas export``) and
registered on their MCAP channels.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec

__all__ = [
    "AUDIT_SCHEMA_FILES",
    "CERTIFICATE_EVENTS",
    "SCENE_SCHEMA_FILE",
    "CertificateEvent",
    "CertificateEventKind",
    "ClockRead",
    "RecorderStatus",
    "RegistryLoad",
    "export_audit_schemas",
]

_INT64_MAX = 2**63 - 1
TimeNs = Annotated[int, msgspec.Meta(ge=0, le=_INT64_MAX, description="Nanoseconds since the Unix epoch (UTC).")]
Metres = Annotated[float, msgspec.Meta(ge=0.0, le=1e9, description="Distance (m).")]
Count = Annotated[int, msgspec.Meta(ge=0, le=_INT64_MAX)]
Ident = Annotated[str, msgspec.Meta(min_length=1, max_length=128)]

CertificateEventKind = Literal["issued", "superseded", "revoked"]
CERTIFICATE_EVENTS: tuple[str, ...] = CertificateEventKind.__args__  # type: ignore[attr-defined]


class CertificateEvent(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A certificate of the directed pair ownship <- obstacle was issued, superseded or revoked.

    ``r_s`` and ``r_s_plus_r_o`` (m) are the certified radius and the
    threshold the monitor compares ``||e_o||`` with; ``r_m`` (m) is the
    ownship's own radius, so the true-distance guarantee ``r_m + r_o`` can
    be audited against ground truth.  ``inputs`` is the certificate's input
    snapshot (every ``utm.core.RadiusInputs`` field: ``T_s``, ``tau_dm``,
    ``theta_m`` ...) as the registry stored it.  ``at_ns`` is when the event
    happened; ``expires_at_ns`` when a valid certificate stops being in force.
    """

    event: CertificateEventKind
    certificate_id: Ident
    ownship_id: Ident
    obstacle_id: Ident
    r_s: Metres
    r_s_plus_r_o: Metres
    at_ns: TimeNs
    r_m: Metres | None = None
    r_o: Metres | None = None
    expires_at_ns: TimeNs | None = None
    formula_name: str = ""
    formula_version: str = ""
    reason: Annotated[str, msgspec.Meta(max_length=4096)] = ""
    inputs: dict[str, Any] = msgspec.field(default_factory=dict)


class RecorderStatus(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The recorder's own heartbeat, written at every flush (topic ``utm/v2/<airspace>/audit/recorder``).

    Counts are since the recorder started (across rotated files):
    ``written`` messages reached a chunk, ``dropped`` were refused because
    the queue was full (the monitor is never blocked), ``queued`` wait in
    memory.  A gap between two heartbeats longer than the flush interval
    means the recorder was not running or not scheduled.
    """

    at_ns: TimeNs
    file_index: Count
    written: Count
    dropped: Count
    queued: Count
    flush_interval_s: Annotated[float, msgspec.Meta(gt=0.0, le=3600.0)]


class ClockRead(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The in-process monitor read its clock (topic ``utm/v2/<airspace>/audit/clock``): one per cycle, one at start.

    ``at_ns`` is the value it read (the cycle's evaluation time).
    ``samples`` broadcasts were drained by the monitor in that cycle, just
    before the read; they precede this record in the file, in the order the
    monitor ingested them, except the ``samples_dropped`` of them that the
    recorder's full queue had to refuse (an exact replay is then
    impossible, and says so); ``index`` counts the reads
    since the monitor started (a file that does not begin at 0 starts
    mid-run).  Together these let
    ``utm audit replay`` drive a fresh monitor through the very same cycles.
    """

    at_ns: TimeNs
    samples: Count
    samples_dropped: Count = 0
    index: Count = 0
    """0 for the read at monitor start, then one more per cycle."""


class RegistryLoad(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The in-process monitor loaded a registry snapshot that differs from the previous one (``.../audit/registry``).

    ``now_ns`` is the clock value the load was made at; ``snapshot`` is the
    monitor's view (``vehicles``: vehicle parameters and declared links,
    ``certificates``: radius and link assumptions of each certificate in
    force), as :func:`utm.audit.monitor_tap.snapshot_to_doc` writes it.
    """

    now_ns: TimeNs
    snapshot: dict[str, Any]


AUDIT_SCHEMA_FILES: dict[str, type[msgspec.Struct]] = {
    "certificate_event.schema.json": CertificateEvent,
    "recorder_status.schema.json": RecorderStatus,
    "clock_read.schema.json": ClockRead,
    "registry_load.schema.json": RegistryLoad,
}
"""File name in ``schemas/`` -> audit message type (the Foxglove scene is added by :func:`export_audit_schemas`)."""

SCENE_SCHEMA_FILE = "foxglove_scene_update.schema.json"


def export_audit_schemas() -> dict[str, dict[str, Any]]:
    """``{file name: JSON Schema}`` of the audit-only message types, for ``utm schemas export``."""
    from utm.audit.foxglove import scene_update_schema

    out = {name: _standalone_schema(name, type_) for name, type_ in AUDIT_SCHEMA_FILES.items()}
    out[SCENE_SCHEMA_FILE] = scene_update_schema()
    return out


def _standalone_schema(file_name: str, type_: type[msgspec.Struct]) -> dict[str, Any]:
    """Self-contained schema in the layout of :mod:`utm.wire.schemas`: root inlined, the rest under ``$defs``."""
    generated = msgspec.json.schema(type_)
    defs: dict[str, Any] = dict(generated["$defs"])
    root = defs.pop(type_.__name__)
    doc: dict[str, Any] = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"urn:utm:audit:v1:{file_name.removesuffix('.schema.json')}",
        "title": f"utm/v1 {root.pop('title')}",
        "description": root.pop("description"),
    }
    doc.update(root)
    if defs:
        doc["$defs"] = defs
    return doc
