"""The real flight of ``traffic``'s samples (``rs1090/full_flight_short.jsonl``), read from the installed package.

57,793 time-stamped Mode S frames received from one A320 (ICAO ``393322``) flying Paris CDG to
Toulouse on 2024-07-06, each with rs1090's own decoding beside the raw frame: a second,
independent decoder (Rust) that the tests compare pyModeS's results, and the bridge's, against.
``traffic`` is MIT-licensed; nothing of it is committed here.
"""

from __future__ import annotations

import functools
from typing import Any

import msgspec

from utm.bridge.samples import FULL_FLIGHT, traffic_sample

ICAO = "393322"


@functools.cache
def rows() -> tuple[dict[str, Any], ...]:
    """Every line of the recording, decoded (``timestamp``, ``frame``, ``df``, and rs1090's fields)."""
    with traffic_sample(FULL_FLIGHT).open("rb") as f:
        return tuple(msgspec.json.decode(line) for line in f)


@functools.cache
def takeoff_index() -> int:
    """Index of the first airborne position message (BDS 0,5 with a position, per rs1090)."""
    return next(i for i, r in enumerate(rows()) if r.get("bds") == "05" and "latitude" in r)


def window(seconds: float, *, after_takeoff_s: float = 0.0) -> list[dict[str, Any]]:
    """The frames received during ``seconds`` s, starting ``after_takeoff_s`` s after the first airborne position."""
    rs = rows()
    t0 = rs[takeoff_index()]["timestamp"] + after_takeoff_s
    return [r for r in rs[takeoff_index() :] if t0 <= r["timestamp"] < t0 + seconds]


def avr_lines(frames: list[dict[str, Any]]) -> list[str]:
    """The frames as time-stamped AVR lines (``1720249161.8509269 *8D...;``), as a recording file holds them."""
    return [f"{r['timestamp']!r} *{r['frame'].upper()};" for r in frames]


def json_lines(frames: list[dict[str, Any]]) -> list[str]:
    """The frames as the recording's own JSON lines."""
    return [msgspec.json.encode(r).decode() for r in frames]
