"""The airspace's local ENU frame: WGS84 geodetic <-> east/north/up metres, vectorised.

The wire speaks WGS84 (what fleets already broadcast); the monitor and the
simulator work in one local tangent frame per airspace, whose origin is the
airspace's ``(lat0, lon0, alt0)``.  The conversions are pymap3d's (exact
WGS84 ellipsoid, not a flat-earth approximation) on numpy arrays.

Velocities on the wire are east/north/up in the level frame *at the
vehicle*; 50 km from the origin that frame is turned by about 0.45 deg from
the origin's, so :meth:`EnuFrame.velocity_to_enu` rotates them rather than
copying components (0.16 m/s of error at 20 m/s otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pymap3d

from utm.errors import DomainError

__all__ = ["EnuFrame"]

FloatArray = npt.NDArray[np.float64]


def _column(name: str, values: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise DomainError(name, f"expected a scalar or a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DomainError(name, "contains NaN or infinity")
    return arr


def _vectors(name: str, values: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr.reshape(1, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise DomainError(name, f"expected shape (n, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DomainError(name, "contains NaN or infinity")
    return arr


def _same_length(*columns: FloatArray) -> tuple[FloatArray, ...]:
    # Scalars broadcast against arrays; arrays of different lengths are an error.
    try:
        return tuple(np.broadcast_arrays(*columns))
    except ValueError:
        raise DomainError("lat", f"lat, lon, alt lengths differ: {[len(c) for c in columns]}") from None


def _rows(n: int, lat: FloatArray, lon: FloatArray) -> tuple[FloatArray, FloatArray]:
    # One (lat, lon) per velocity row, or a single one for all of them.
    if len(lat) not in (1, n) or len(lon) not in (1, n):
        raise DomainError("lat", f"{len(lat)} latitudes / {len(lon)} longitudes for {n} velocities")
    return np.broadcast_to(lat, (n,)), np.broadcast_to(lon, (n,))


@dataclass(frozen=True, slots=True)
class EnuFrame:
    """Local east/north/up frame with origin at WGS84 ``(lat0, lon0, alt0)``.

    ``lat0``, ``lon0`` in degrees, ``alt0`` in metres above the ellipsoid.
    Positions in the frame are metres, shape ``(n, 3)`` with columns
    ``(east, north, up)``.
    """

    lat0: float
    lon0: float
    alt0: float

    def __post_init__(self) -> None:
        for name, value, lo, hi in (
            ("lat0", self.lat0, -90.0, 90.0),
            ("lon0", self.lon0, -180.0, 180.0),
            ("alt0", self.alt0, -500.0, 100_000.0),
        ):
            if not (math.isfinite(value) and lo <= value <= hi):
                raise DomainError(name, f"{value!r} outside [{lo}, {hi}]")
        if abs(self.lat0) == 90.0:
            raise DomainError("lat0", "an ENU frame at a pole has no defined east")

    def to_enu(self, lat: npt.ArrayLike, lon: npt.ArrayLike, alt: npt.ArrayLike) -> FloatArray:
        """Geodetic (deg, deg, m) of ``n`` points -> ENU positions (m), shape ``(n, 3)``."""
        lat_, lon_, alt_ = _same_length(_column("lat", lat), _column("lon", lon), _column("alt", alt))
        e, n, u = pymap3d.geodetic2enu(lat_, lon_, alt_, self.lat0, self.lon0, self.alt0)
        return np.column_stack((e, n, u))

    def to_geodetic(self, enu: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """ENU positions (m), shape ``(n, 3)`` -> ``(lat, lon, alt)`` arrays (deg, deg, m)."""
        p = _vectors("enu", enu)
        lat, lon, alt = pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], self.lat0, self.lon0, self.alt0)
        return (np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64), np.asarray(alt, dtype=np.float64))

    def velocity_to_enu(self, lat: npt.ArrayLike, lon: npt.ArrayLike, v_local: npt.ArrayLike) -> FloatArray:
        """Velocities (m/s) in the level frame at each vehicle ``(lat, lon)`` -> this frame, shape ``(n, 3)``.

        ``v_local`` has shape ``(n, 3)`` with columns ``(v_east, v_north, v_up)``.
        """
        lat_, lon_, v = _column("lat", lat), _column("lon", lon), _vectors("v_local", v_local)
        lat_, lon_ = _rows(len(v), lat_, lon_)
        x, y, z = pymap3d.enu2uvw(v[:, 0], v[:, 1], v[:, 2], lat_, lon_)
        e, n, u = pymap3d.uvw2enu(x, y, z, self.lat0, self.lon0)
        return np.column_stack((e, n, u))

    def velocity_from_enu(self, lat: npt.ArrayLike, lon: npt.ArrayLike, v_enu: npt.ArrayLike) -> FloatArray:
        """Inverse of :meth:`velocity_to_enu`: this frame -> level frame at each vehicle, shape ``(n, 3)``."""
        lat_, lon_, v = _column("lat", lat), _column("lon", lon), _vectors("v_enu", v_enu)
        lat_, lon_ = _rows(len(v), lat_, lon_)
        x, y, z = pymap3d.enu2uvw(v[:, 0], v[:, 1], v[:, 2], self.lat0, self.lon0)
        e, n, u = pymap3d.uvw2enu(x, y, z, lat_, lon_)
        return np.column_stack((e, n, u))
