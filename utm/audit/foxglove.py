"""A ``foxglove.SceneUpdate`` channel: each vehicle and its safety radius as spheres in the ENU frame.

The types below are the subset of Foxglove's ``SceneUpdate`` JSON message
that the recorder fills (entities with spheres and text labels); the other
primitive lists are written empty.  The schema registered on the channel is
generated from these types and named ``foxglove.SceneUpdate``, which is how
Foxglove recognises the 3D scene message.

Per vehicle the scene holds two spheres centred on the latest broadcast
position (ENU metres, frame ``enu``): the vehicle itself (diameter
``2 r_m``) and, translucent, its largest certified safety radius against any
obstacle (diameter ``2 r_s``).  Radii come from the certificate events and
the registry snapshot seen so far; a vehicle without a certificate shows
only a small marker, coloured orange.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from operator import itemgetter
from typing import Any, Final

import msgspec
import numpy as np
import numpy.typing as npt

from utm.wire import StateBatch, VehicleState, WireDecodeError, decode_batch, decode_state
from utm.wire.geodesy import EnuFrame

__all__ = ["FRAME_ID", "SCENE_SCHEMA_NAME", "RadiusBook", "SceneBuilder", "SceneUpdate", "scene_update_schema"]

FRAME_ID = "enu"
SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
_UNKNOWN_MARKER_M = 1.0


class Time(msgspec.Struct, frozen=True):
    """A time stamp: seconds and nanoseconds since the Unix epoch."""

    sec: int
    nsec: int


class Vector3(msgspec.Struct, frozen=True):
    x: float
    y: float
    z: float


class Quaternion(msgspec.Struct, frozen=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


class Pose(msgspec.Struct, frozen=True):
    position: Vector3
    orientation: Quaternion = Quaternion()


class Color(msgspec.Struct, frozen=True):
    r: float
    g: float
    b: float
    a: float


class KeyValuePair(msgspec.Struct, frozen=True):
    key: str
    value: str


class SpherePrimitive(msgspec.Struct, frozen=True):
    """A sphere; ``size`` is its diameter along each axis (m)."""

    pose: Pose
    size: Vector3
    color: Color


class TextPrimitive(msgspec.Struct, frozen=True):
    pose: Pose
    billboard: bool
    font_size: float
    scale_invariant: bool
    color: Color
    text: str


class SceneEntity(msgspec.Struct, frozen=True):
    timestamp: Time
    frame_id: str
    id: str
    lifetime: Time
    frame_locked: bool
    metadata: list[KeyValuePair]
    spheres: list[SpherePrimitive]
    texts: list[TextPrimitive]
    arrows: list[dict[str, Any]] = msgspec.field(default_factory=list)
    cubes: list[dict[str, Any]] = msgspec.field(default_factory=list)
    cylinders: list[dict[str, Any]] = msgspec.field(default_factory=list)
    lines: list[dict[str, Any]] = msgspec.field(default_factory=list)
    triangles: list[dict[str, Any]] = msgspec.field(default_factory=list)
    models: list[dict[str, Any]] = msgspec.field(default_factory=list)


class SceneEntityDeletion(msgspec.Struct, frozen=True):
    timestamp: Time
    type: int
    id: str


class SceneUpdate(msgspec.Struct, frozen=True):
    """An update of the 3D scene: entities to add or replace, deletions."""

    deletions: list[SceneEntityDeletion]
    entities: list[SceneEntity]


def scene_update_schema() -> dict[str, Any]:
    """JSON Schema of :class:`SceneUpdate`, titled ``foxglove.SceneUpdate``."""
    generated = msgspec.json.schema(SceneUpdate)
    defs = generated.get("$defs", {})
    top = dict(defs.pop("SceneUpdate"))
    top.pop("title", None)
    doc: dict[str, Any] = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "urn:utm:audit:v1:foxglove_scene_update",
        "title": SCENE_SCHEMA_NAME,
        "description": top.pop("description"),
    }
    doc.update(top)
    doc["$defs"] = defs
    return doc


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


_BODY = Color(0.2, 0.4, 1.0, 1.0)
_SAFETY = Color(0.1, 0.8, 0.3, 0.25)
_UNCERTIFIED = Color(1.0, 0.55, 0.0, 0.9)
_LABEL = Color(1.0, 1.0, 1.0, 1.0)


class RadiusBook:
    """What the scene knows of each vehicle's radii (m): ``r_m`` and the largest ``r_s`` in force."""

    def __init__(self) -> None:
        self.r_m: dict[str, float] = {}
        self._r_s: dict[str, dict[str, float]] = {}

    def certificate(self, *, event: str, certificate_id: str, ownship_id: str, r_s: float, r_m: float | None) -> None:
        """Apply one certificate event (``issued`` adds, ``superseded``/``revoked`` remove)."""
        per = self._r_s.setdefault(ownship_id, {})
        if event == "issued":
            per[certificate_id] = r_s
        else:
            per.pop(certificate_id, None)
        if r_m is not None:
            self.r_m[ownship_id] = r_m

    def r_s(self, vehicle_id: str) -> float | None:
        """Largest certified ``r_s`` (m) of ``vehicle_id`` as ownship, or ``None`` without a certificate."""
        per = self._r_s.get(vehicle_id)
        return max(per.values()) if per else None


class SceneBuilder:
    """Keeps the latest raw state payload per channel and renders a :class:`SceneUpdate` at most every ``period_ns``.

    Decoding happens only when a scene is due (10 Hz by default), on the
    latest payload of each tracked state/batch channel.  The recorder's cost
    per batch is one list append: the batches are folded into the latest
    payloads with numpy when a scene is due, or every ``_FOLD`` messages to
    bound what they hold (under 15 ns per message at 1,000 channels).  A scene of a large
    fleet is expensive (7 to 15 us per vehicle to render, 700 bytes each
    to compress and write); the caller reports what a scene cost
    (:meth:`schedule`) and the period stretches so that scenes take at most
    ``duty`` (1 %) of one core: 10 Hz up to about 100 vehicles, one every
    1 to 2 s at 1,000 next to 100,000 messages/s.  Entities live 10 nominal
    periods or 3 actual ones, whichever is longer, so a replay shows no
    blank frames between stretched scenes.
    """

    def __init__(self, frame: EnuFrame, radii: RadiusBook, *, period_ns: int = 100_000_000, duty: float = 0.01) -> None:
        self.frame = frame
        self.radii = radii
        self.period_ns = period_ns
        self.duty = duty
        self._kinds: dict[int, str] = {}
        self._tracked = np.zeros(1 << 16, bool)  # by channel id (MCAP ids are 16-bit)
        self._latest: dict[int, bytes] = {}
        self._pending: list[tuple[npt.NDArray[np.uint16], Sequence[bytes]]] = []
        self._pending_count = 0
        self._next_ns: int | None = None
        self._interval_ns = period_ns  # from the last scene to the next

    def track(self, channel_id: int, kind: str) -> None:
        """Show what arrives on channel ``channel_id`` in the scene (``kind`` is ``state`` or ``batch``)."""
        self._kinds[channel_id] = kind
        self._tracked[channel_id] = True

    def observe(self, channel_ids: npt.NDArray[np.uint16], payloads: Sequence[bytes]) -> None:
        """Remember a batch, in arrival order: message ``i`` is ``payloads[i]`` on ``channel_ids[i]``."""
        self._pending.append((channel_ids, payloads))
        self._pending_count += len(payloads)
        if self._pending_count >= _FOLD:
            self._fold()

    def _fold(self) -> None:
        """Keep the last payload of each tracked channel in the pending batches, and drop the batches.

        Only the chosen payloads are touched: a per-message pass over the
        payload objects would cost a cache miss each.
        """
        if not self._pending:
            return
        pending, self._pending, self._pending_count = self._pending, [], 0
        ids = np.concatenate([c for c, _ in pending])
        starts = np.cumsum([0] + [len(c) for c, _ in pending])
        order = np.argsort(ids, kind="stable")  # 16-bit ids: a radix sort; each channel's messages stay in order
        grouped = ids[order]
        ends = np.flatnonzero(np.append(grouped[1:] != grouped[:-1], True))  # each channel's last message
        present, where = grouped[ends], order[ends]
        tracked = self._tracked[present]
        present, where = present[tracked], where[tracked]
        batch = np.searchsorted(starts, where, side="right") - 1
        for b in np.flatnonzero(np.bincount(batch, minlength=len(pending))).tolist():
            mine = batch == b  # the channels whose last message is in batch b: gathered in C
            channels, local = present[mine].tolist(), (where[mine] - starts[b]).tolist()
            chosen = itemgetter(*local)(pending[b][1]) if len(local) > 1 else (pending[b][1][local[0]],)
            self._latest.update(zip(channels, chosen, strict=True))

    def due(self, log_time_ns: int) -> bool:
        """Whether a scene should be written at ``log_time_ns`` (ns, the recorder's clock)."""
        if self._next_ns is None:
            self._next_ns = log_time_ns
        return log_time_ns >= self._next_ns and bool(self._kinds)

    def render(self, log_time_ns: int) -> bytes:
        """Encode the scene at ``log_time_ns`` (call :meth:`schedule` once it is written)."""
        self._fold()
        states = self._states()
        return msgspec.json.encode(SceneUpdate(deletions=[], entities=self._entities(states, log_time_ns)))

    def schedule(self, log_time_ns: int, spent_ns: int) -> None:
        """The scene at ``log_time_ns`` cost ``spent_ns`` of CPU to render and write: when the next is due."""
        self._interval_ns = max(self.period_ns, int(spent_ns / self.duty))
        self._next_ns = log_time_ns + self._interval_ns

    def _states(self) -> dict[str, VehicleState]:
        latest: dict[str, VehicleState] = {}
        for channel, kind in self._kinds.items():
            payload = self._latest.get(channel)
            if payload is None:
                continue
            try:
                found: list[VehicleState] = (
                    [decode_state(payload)] if kind == "state" else list(_batch(decode_batch(payload)))
                )
            except WireDecodeError:
                continue  # malformed input is the monitor's to reject; the scene shows what decodes
            for s in found:
                old = latest.get(s.vehicle_id)
                if old is None or s.send_time_ns >= old.send_time_ns:
                    latest[s.vehicle_id] = s
        return latest

    def _entities(self, states: Mapping[str, VehicleState], log_time_ns: int) -> list[SceneEntity]:
        if not states:
            return []
        ids = sorted(states)
        lat = np.array([states[i].lat for i in ids])
        lon = np.array([states[i].lon for i in ids])
        alt = np.array([states[i].alt for i in ids])
        enu = self.frame.to_enu(lat, lon, alt)
        stamp = _time(log_time_ns)
        # Until well after the next scene, whose period stretches with the fleet: no blank frames in between.
        lifetime = _time(max(10 * self.period_ns, 3 * self._interval_ns))
        out = []
        for vid, (e, n, u) in zip(ids, enu.tolist(), strict=True):
            pose = Pose(Vector3(e, n, u))
            r_m = self.radii.r_m.get(vid)
            r_s = self.radii.r_s(vid)
            spheres = []
            if r_s is None:
                d = 2 * (r_m if r_m is not None else _UNKNOWN_MARKER_M)
                spheres.append(SpherePrimitive(pose, Vector3(d, d, d), _UNCERTIFIED))
            else:
                d_body = 2 * (r_m if r_m is not None else _UNKNOWN_MARKER_M)
                spheres.append(SpherePrimitive(pose, Vector3(d_body, d_body, d_body), _BODY))
                spheres.append(SpherePrimitive(pose, Vector3(2 * r_s, 2 * r_s, 2 * r_s), _SAFETY))
            label = TextPrimitive(Pose(Vector3(e, n, u + 1.5)), True, 14.0, True, _LABEL, vid)
            meta = [KeyValuePair("r_s", "" if r_s is None else f"{r_s:.3f}")]
            out.append(SceneEntity(stamp, FRAME_ID, vid, lifetime, False, meta, spheres, [label]))
        return out


_FOLD: Final = 65_536
"""Pending messages that trigger a fold: bounds what the scene holds between scenes (about 16 MB of payloads)."""


def _batch(batch: StateBatch) -> list[VehicleState]:
    return batch.states
