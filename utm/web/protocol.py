"""The page's stream protocol: one binary frame of tracks per tick, JSON for everything else.

Server to client (after ``hello``), per tick::

    {"type": "ids", "from": k, "ids": [...]}      new vehicle ids; track row r is ids[r] (rows never reused)
    <binary frame>                                every track, columnar (below)
    {"type": "status", ...}                       open conflicts, open assumption alerts, the watched pair
    {"type": "alerts", "items": [Alert, ...]}     alerts published since the last tick (wire schema)
    {"type": "link", "report": LinkReport}        latest measured link of the selected vehicle

Binary frame, little-endian, every section 4-byte aligned (so the browser
reads it with zero-copy typed-array views)::

    0   4s   magic b"UTMF"
    4   u16  version (1)
    6   u16  flags (bit 0: replay)
    8   f64  t_s, picture time (s since the Unix epoch)
    16  u32  n, tracks in this frame
    20  u32  n_ids, ids the client must know (rows < n_ids)
    24  u32  seq, frame counter of this stream
    28  u32  reserved
    32  u32[n] row | f32[3n] pos ENU (m) | f32[3n] vel ENU (m/s)
        f32[n] radius r_m / r_o (m, NaN unknown) | f32[n] r_s (largest certified as ownship, m, NaN none)
        f32[n] data age (s) | u8[n] flags (uav 1, registered 2, complete 4, stale 8, own 16), zero-padded

41 bytes per vehicle: 1,000 vehicles at 10 Hz are 410 kB/s.  float32 keeps
about 4 mm at 50 km from the origin, well below any radius.
"""

from __future__ import annotations

import math
import struct
from typing import Any, Final

import msgspec
import numpy as np
import numpy.typing as npt

from utm.monitor.picture import PairValue, TrackPicture
from utm.web.access import Viewer
from utm.wire import Alert, LinkReport

__all__ = [
    "FLAG_OWN",
    "HEADER",
    "MAGIC",
    "VERSION",
    "FrameEncoder",
    "alert_items",
    "decode_header",
    "link_message",
    "status_message",
]

MAGIC: Final = b"UTMF"
VERSION: Final = 1
HEADER: Final = struct.Struct("<4sHHdIIII")
FLAG_OWN: Final = 16
FLAG_REPLAY: Final = 1


def _pad4(n: int) -> int:
    return (-n) % 4


class FrameEncoder:
    """Encodes pictures into frames, once per picture and kind of viewer (read-all, or one operator)."""

    def __init__(self) -> None:
        self._picture: TrackPicture | None = None
        self._cache: dict[str | None, bytes] = {}
        self._own_rows: dict[frozenset[str], tuple[int, npt.NDArray[np.bool_]]] = {}
        self._status_of: TrackPicture | None = None
        self._status: dict[tuple[str, str | None], dict[str, Any]] = {}

    def own_mask(self, picture: TrackPicture, own: frozenset[str]) -> npt.NDArray[np.bool_]:
        """Boolean mask over track rows ``[0, n_ids)``: the rows of vehicles in ``own`` (built incrementally)."""
        done, mask = self._own_rows.get(own, (0, np.zeros(0, dtype=bool)))
        if done < picture.n_ids:
            ids = picture.ids
            grown = np.zeros(picture.n_ids, dtype=bool)
            grown[:done] = mask[:done]
            for r in range(done, picture.n_ids):
                grown[r] = ids[r] in own
            if len(self._own_rows) > 64:
                self._own_rows.clear()
            self._own_rows[own] = (picture.n_ids, grown)
            mask = grown
        return mask

    def status(self, picture: TrackPicture, viewer: Viewer, watch: PairValue | None) -> dict[str, Any]:
        """:func:`status_message`, its conflict lists built once per picture and kind of viewer."""
        if self._status_of is not picture:
            self._status_of, self._status = picture, {}
        key = ("status", viewer.key)
        base = self._status.get(key)
        if base is None:
            base = status_message(picture, viewer, None)
            self._status[key] = base
        out = dict(base)
        if watch is not None:
            out["watch"] = status_message(picture, viewer, watch, with_lists=False)["watch"]
        return out

    def frame(self, picture: TrackPicture, viewer: Viewer, *, seq: int, replay: bool = False) -> bytes:
        """The binary frame of ``picture`` as ``viewer`` may see it."""
        if picture is not self._picture:
            self._picture, self._cache = picture, {}
        key = viewer.key
        cached = self._cache.get(key)
        if cached is not None:
            return cached[:24] + struct.pack("<I", seq & 0xFFFFFFFF) + cached[28:]
        flags = picture.flags
        r_s = picture.r_s_max
        if viewer.own is not None:
            mine = self.own_mask(picture, viewer.own)[picture.rows]
            flags = flags | (mine * FLAG_OWN).astype(np.uint8)
            r_s = np.where(mine, r_s, np.nan)
        n = len(picture)
        head = HEADER.pack(
            MAGIC, VERSION, FLAG_REPLAY if replay else 0, picture.t_ns / 1e9, n, picture.n_ids, seq & 0xFFFFFFFF, 0
        )
        parts = [
            head,
            picture.rows.astype("<u4").tobytes(),
            picture.pos.astype("<f4").tobytes(),
            picture.vel.astype("<f4").tobytes(),
            picture.radius.astype("<f4").tobytes(),
            r_s.astype("<f4").tobytes(),
            picture.age_s.astype("<f4").tobytes(),
            flags.astype(np.uint8).tobytes(),
            bytes(_pad4(n)),
        ]
        data = b"".join(parts)
        self._cache[key] = data
        return data


def decode_header(data: bytes) -> dict[str, Any]:
    """The header fields of a frame (for tests and tools)."""
    magic, version, flags, t_s, n, n_ids, seq, _ = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ValueError(f"not a frame: magic {magic!r}")
    return {"version": version, "flags": flags, "t_s": t_s, "n": n, "n_ids": n_ids, "seq": seq}


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def status_message(
    picture: TrackPicture, viewer: Viewer, watch: PairValue | None, *, with_lists: bool = True
) -> dict[str, Any]:
    """Open conflicts, open assumption alerts and the watched pair, as ``viewer`` may see them.

    Conflict rows: ``[own_row, obs_row, kind, ||e_o|| (m), r_s + r_o (m), r_s (m), certificate_id, since (s)]``.
    ``with_lists=False`` leaves the two lists empty (only the watched pair).
    """
    ids = picture.ids
    cf = picture.conflicts
    shown = range(len(cf.kind)) if with_lists else range(0)
    conflicts = [
        [
            int(cf.own[k]),
            int(cf.obs[k]),
            cf.kind[k],
            _num(cf.e_norm[k]),
            _num(cf.radius[k]),
            _num(cf.r_s[k]),
            cf.cert_ids[k],
            int(cf.since_ns[k]) / 1e9,
        ]
        for k in shown
        if viewer.sees_pair(ids[int(cf.own[k])], ids[int(cf.obs[k])])
    ]
    assumptions = [
        [a.own, a.obs, a.certificate_id, list(a.reasons)]
        for a in (picture.assumptions if with_lists else ())
        if viewer.sees_pair(ids[a.own], ids[a.obs])
    ]
    out: dict[str, Any] = {
        "type": "status",
        "t": picture.t_ns / 1e9,
        "tracks": len(picture),
        "conflicts": conflicts,
        "assumptions": assumptions,
        "watch": None,
    }
    if watch is not None and viewer.sees_pair(ids[watch.own], ids[watch.obs]):
        out["watch"] = {
            "own": watch.own,
            "obs": watch.obs,
            "e_o": _num(watch.e_norm),
            "radius": _num(watch.radius),
            "r_s": _num(watch.r_s),
            "certificate_id": watch.certificate_id,
            "kind": watch.kind,
        }
    return out


def alert_items(alerts: list[Alert], viewer: Viewer) -> list[Any]:
    """The wire alerts ``viewer`` may see, as JSON-ready objects (``schemas/alert.schema.json``)."""
    return [msgspec.to_builtins(a) for a in alerts if viewer.sees_pair(a.ownship_id, a.obstacle_id)]


def link_message(report: LinkReport) -> dict[str, Any]:
    """A measured link report (``schemas/link_report.schema.json``) of the selected vehicle."""
    return {"type": "link", "report": msgspec.to_builtins(report)}
