"""Tiles of the ``utm/v3`` key space: H3 cells, a fine *tile* and its coarse *region*.

A state's key carries the H3 cell of its position at two resolutions
(``docs/monitor.md`` "Tiles and workers"):

- the **tile**, H3 resolution :data:`TILE_RES` (8: hexagons of about 0.53 km
  edge, 0.74 km² ), the unit a monitor worker subscribes to around the
  region it owns (its *halo*, as wide as the interaction distance);
- the **region**, the tile's H3 parent at :data:`REGION_RES` (5: about 9.9 km
  edge, 253 km², 343 tiles), the unit of ownership: one worker owns a region
  and subscribes to all of it with one key expression.

Both resolutions are part of key-space version ``v3``: every publisher and
every worker must use the same ones, so they are constants here, not
settings.  Another choice is another key-space version.

The tile of a state is computed by its publisher from the state's own
WGS84 position (:func:`tile_of`); a batch is split by tile
(:func:`split_by_tile`).  H3 (``h3`` 4.x) is the grid: a well-kept global
hierarchical grid with constant-time cell lookup, rings and parents.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Final, TypeVar

import h3

__all__ = [
    "REGION_RES",
    "TILE_RES",
    "is_tile",
    "region_of",
    "ring_width_m",
    "rings_for",
    "split_by_tile",
    "tile_of",
    "tiles_within",
]

TILE_RES: Final = 8
REGION_RES: Final = 5

_SQRT3: Final = math.sqrt(3.0)
_WIDTH_SAFETY: Final = 0.8
"""Share of ``sqrt(3) * shortest edge`` counted as one ring's width (H3 hexagons are not regular)."""

T = TypeVar("T")


def tile_of(lat_deg: float, lon_deg: float) -> str:
    """The tile (H3 cell at :data:`TILE_RES`, hex string) holding a WGS84 position."""
    return str(h3.latlng_to_cell(lat_deg, lon_deg, TILE_RES))


def region_of(tile: str) -> str:
    """The region (H3 parent at :data:`REGION_RES`) of a tile."""
    return str(h3.cell_to_parent(tile, REGION_RES))


def is_tile(chunk: str) -> bool:
    """Whether ``chunk`` is a valid H3 cell at :data:`TILE_RES`."""
    try:
        return bool(h3.is_valid_cell(chunk)) and h3.get_resolution(chunk) == TILE_RES
    except (ValueError, TypeError):
        return False


def is_region(chunk: str) -> bool:
    """Whether ``chunk`` is a valid H3 cell at :data:`REGION_RES`."""
    try:
        return bool(h3.is_valid_cell(chunk)) and h3.get_resolution(chunk) == REGION_RES
    except (ValueError, TypeError):
        return False


def ring_width_m(tiles: Iterable[str]) -> float:
    """A lower bound (m) on the width one ring of neighbours adds around any of ``tiles``.

    A regular hexagon of edge ``e`` is ``sqrt(3) e`` across its flats; H3's
    hexagons are slightly irregular, so the shortest edge among the tiles and
    their neighbours is taken and :data:`_WIDTH_SAFETY` of that width is
    counted (checked by sampling in ``tests/monitor/test_tiles.py``).
    """
    shortest = math.inf
    for t in tiles:
        for cell in h3.grid_disk(t, 1):
            for edge in h3.origin_to_directed_edges(cell):
                shortest = min(shortest, float(h3.edge_length(edge, "m")))
    if not math.isfinite(shortest):
        raise ValueError("no tiles")
    return _WIDTH_SAFETY * _SQRT3 * shortest


def rings_for(distance_m: float, tiles: Iterable[str]) -> int:
    """Rings ``k`` such that every point within ``distance_m`` of any of ``tiles`` lies in their k-ring."""
    if not (math.isfinite(distance_m) and distance_m >= 0):
        raise ValueError(f"distance must be finite and >= 0, got {distance_m!r}")
    width = ring_width_m(tiles)
    return max(1, math.ceil(distance_m / width))


def tiles_within(tiles: Iterable[str], k: int) -> set[str]:
    """The tiles within ``k`` rings of any of ``tiles`` (including them)."""
    out: set[str] = set()
    for t in tiles:
        out.update(str(c) for c in h3.grid_disk(t, k))
    return out


def split_by_tile(items: Sequence[T], lat_lon: Sequence[tuple[float, float]]) -> dict[str, list[T]]:
    """Group ``items`` by the tile of their position (same order within a tile)."""
    out: dict[str, list[T]] = {}
    for item, (lat, lon) in zip(items, lat_lon, strict=True):
        out.setdefault(tile_of(lat, lon), []).append(item)
    return out
