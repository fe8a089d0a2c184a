"""Altitudes in their datums: WGS84 ellipsoid, mean sea level, barometric — converted or refused, never mixed.

The wire's ``alt`` is height above the WGS84 ellipsoid (HAE).  Sources report
other things, and a bridge converts them here or refuses the state:

- ``Datum.ELLIPSOID``: HAE already (GNSS ``alt_ellipsoid``, F3411 geodetic
  altitude, ADS-B TC 20-22 GNSS height).  Passed through.
- ``Datum.MSL``: orthometric height above the geoid, what GNSS receivers and
  autopilots call "MSL"/"AMSL" (MAVLink ``GLOBAL_POSITION_INT.alt``, PX4
  ``alt`` in ULog).  ``h = H + N`` with ``N`` the EGM96 geoid height at the
  point, interpolated by PROJ (through pyproj) in the 15' EGM96 grid
  ``egm96_15.gtx`` that Debian's ``proj-data`` installs.  A receiver whose
  own geoid model is EGM2008 or a coarser table differs from EGM96 by
  typically well under a metre and up to a few metres in high mountains;
  when the source carries its own separation (``alt_ellipsoid - alt``), use
  that instead — it is the receiver's own model at the same place.
- ``Datum.BAROMETRIC``: pressure altitude (standard atmosphere, 1013.25 hPa).
  It is not a height above any surface: the offset to geometric height
  depends on the weather at the aircraft, tens to hundreds of metres.  It is
  converted **only** with the aircraft's own geometric-minus-barometric
  difference (ADS-B TC 19 "difference from baro altitude"), recent enough;
  otherwise refused (``altitude_baro_only``).  No standard-atmosphere guess.

Refusals raise :class:`DatumError`, whose ``reason`` is the bridges' drop
reason.  A missing or unreadable grid raises :class:`GeoidGridMissingError`,
naming the file and the fix, when the :class:`Geoid` is loaded — a bridge
that needs it loads it at start and refuses to start without it.

The grid is ``$UTM_GEOID_GRID`` when set, else ``/usr/share/proj/egm96_15.gtx``.
It is read with an absolute path in a PROJ pipeline, so neither the network
nor ``PROJ_DATA`` is involved (the pyproj wheel's own ``proj.db`` stays in use).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Mapping
from enum import StrEnum
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyproj
from pyproj.exceptions import ProjError

from utm.errors import DomainError

__all__ = [
    "DEFAULT_GEOID_GRID",
    "GEOID_GRID_ENV",
    "MAX_GEO_MINUS_BARO_AGE_S",
    "REASON_BARO_ONLY",
    "REASON_DATUM",
    "REASON_GEOID_MISSING",
    "Datum",
    "DatumError",
    "Geoid",
    "GeoidGridMissingError",
    "baro_to_ellipsoid",
    "geoid_grid_path",
    "load_geoid",
    "to_ellipsoid",
]

FloatArray = npt.NDArray[np.float64]

GEOID_GRID_ENV = "UTM_GEOID_GRID"
DEFAULT_GEOID_GRID = Path("/usr/share/proj/egm96_15.gtx")
#: How old the aircraft's own geometric-minus-baro difference may be (s).  It
#: changes with the weather and the altitude band; ADS-B sends it about every 0.5 s.
MAX_GEO_MINUS_BARO_AGE_S = 30.0

#: Drop reasons (the bridges' shared vocabulary).
REASON_BARO_ONLY = "altitude_baro_only"
REASON_DATUM = "altitude_datum"
REASON_GEOID_MISSING = "geoid_grid_missing"


class Datum(StrEnum):
    """What an altitude is measured from."""

    ELLIPSOID = "ellipsoid"
    MSL = "msl"
    BAROMETRIC = "barometric"


class DatumError(DomainError):
    """An altitude that cannot be placed on the WGS84 ellipsoid; ``reason`` is the drop reason."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__("alt", message)
        self.reason = reason


class GeoidGridMissingError(DatumError):
    """The EGM96 grid file is absent or not a grid PROJ can read."""

    def __init__(self, path: Path, detail: str) -> None:
        super().__init__(
            REASON_GEOID_MISSING,
            f"EGM96 geoid grid {path} {detail}: install Debian's proj-data (apt-get install proj-data) "
            f"or set {GEOID_GRID_ENV} to an EGM96 grid file (.gtx or .tif); MSL altitudes are refused without it",
        )
        self.path = path


def geoid_grid_path(environ: Mapping[str, str] | None = None) -> Path:
    """``$UTM_GEOID_GRID`` if set and not empty, else Debian's ``/usr/share/proj/egm96_15.gtx``."""
    env = os.environ if environ is None else environ
    value = env.get(GEOID_GRID_ENV, "").strip()
    return Path(value) if value else DEFAULT_GEOID_GRID


def _check_position(lat: FloatArray, lon: FloatArray) -> None:
    if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon))):
        raise DomainError("lat", "latitude or longitude is NaN or infinite")
    if np.any(np.abs(lat) > 90.0):
        raise DomainError("lat", "latitude outside [-90, 90]")
    if np.any(np.abs(lon) > 180.0):
        raise DomainError("lon", "longitude outside [-180, 180]")


def _finite_alt(value: float) -> float:
    if not math.isfinite(value):
        raise DatumError(REASON_DATUM, f"altitude {value!r} is not a finite number")
    return float(value)


class Geoid:
    """The EGM96 geoid from one grid file: ``N`` (m, geoid above ellipsoid) at WGS84 positions.

    Thread-safe (pyproj transformers are, since 3.1).  Build it with
    :func:`load_geoid`, which caches one per file.
    """

    def __init__(self, path: Path) -> None:
        path = Path(path).expanduser().resolve()
        if not path.is_file():
            raise GeoidGridMissingError(path, "not found")
        if '"' in str(path):
            raise GeoidGridMissingError(path, "has a double quote in its path, which a PROJ pipeline cannot carry")
        # vgridshift with multiplier +1: z_out = z_in + N, i.e. orthometric (MSL) -> ellipsoidal.
        pipeline = (
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f'+step +proj=vgridshift +grids="{path}" +multiplier=1 '
            "+step +proj=unitconvert +xy_in=rad +xy_out=deg"
        )
        try:
            self._transformer = pyproj.Transformer.from_pipeline(pipeline)
            # A file PROJ opens but cannot interpolate in shows here, not on the first state.
            _, _, n0 = self._transformer.transform(0.0, 0.0, 0.0, errcheck=True)
        except ProjError as exc:
            raise GeoidGridMissingError(path, f"is not a vertical grid PROJ can read ({exc})") from None
        if not (math.isfinite(n0) and -120.0 < n0 < 100.0):
            raise GeoidGridMissingError(path, f"gives a geoid height of {n0!r} m at (0, 0), not an EGM96 grid")
        self.path = path

    def heights(self, lat: npt.ArrayLike, lon: npt.ArrayLike) -> FloatArray:
        """Geoid heights ``N`` (m) at ``n`` positions (deg), shape ``(n,)``."""
        lat_ = np.atleast_1d(np.asarray(lat, dtype=np.float64))
        lon_ = np.atleast_1d(np.asarray(lon, dtype=np.float64))
        if lat_.shape != lon_.shape or lat_.ndim != 1:
            raise DomainError("lat", f"lat and lon must be 1-D of one length, got {lat_.shape} and {lon_.shape}")
        _check_position(lat_, lon_)
        _, _, n = self._transformer.transform(lon_, lat_, np.zeros_like(lat_), errcheck=True)
        return np.asarray(n, dtype=np.float64)

    def height(self, lat: float, lon: float) -> float:
        """Geoid height ``N`` (m) at one position (deg).

        Scalars go to PROJ as scalars: through 1-element arrays a call costs
        about 35x more (``bench/bench_datum.py``), too much for a bridge.
        """
        la, lo = float(lat), float(lon)
        if not (-90.0 <= la <= 90.0 and -180.0 <= lo <= 180.0):  # NaN fails both
            _check_position(np.array([la]), np.array([lo]))  # raises, naming what is wrong
        _, _, n = self._transformer.transform(lo, la, 0.0, errcheck=True)
        return float(n)

    def msl_to_ellipsoid(self, lat: float, lon: float, alt_msl: float) -> float:
        """Height above the ellipsoid (m) of an altitude above mean sea level (EGM96), ``h = H + N``."""
        return _finite_alt(alt_msl) + self.height(lat, lon)

    def ellipsoid_to_msl(self, lat: float, lon: float, alt_ellipsoid: float) -> float:
        """Altitude above mean sea level (EGM96) of a height above the ellipsoid (m), ``H = h - N``."""
        return _finite_alt(alt_ellipsoid) - self.height(lat, lon)


@functools.lru_cache(maxsize=4)
def _load(path: Path) -> Geoid:
    return Geoid(path)


def load_geoid(path: str | Path | None = None) -> Geoid:
    """The :class:`Geoid` of ``path`` (default :func:`geoid_grid_path`), loaded once per file.

    Raises :class:`GeoidGridMissingError` (not cached: installing the grid and
    calling again works).
    """
    return _load(Path(path if path is not None else geoid_grid_path()).expanduser().resolve())


def baro_to_ellipsoid(
    alt_baro: float,
    *,
    geo_minus_baro: float | None,
    difference_age_s: float = 0.0,
    max_age_s: float = MAX_GEO_MINUS_BARO_AGE_S,
) -> float:
    """Height above the ellipsoid (m) of a pressure altitude (m), with the aircraft's own difference.

    ``geo_minus_baro`` is the same aircraft's geometric (GNSS, HAE) minus
    barometric altitude (m), measured ``difference_age_s`` ago.  Without it,
    or older than ``max_age_s``, raises :class:`DatumError`
    (``altitude_baro_only``): a pressure altitude is never published as if it
    were geometric.
    """
    alt = _finite_alt(alt_baro)
    if geo_minus_baro is None:
        raise DatumError(
            REASON_BARO_ONLY,
            "barometric altitude without the aircraft's own geometric-minus-barometric difference",
        )
    if not math.isfinite(geo_minus_baro):
        raise DatumError(REASON_BARO_ONLY, f"geometric-minus-barometric difference {geo_minus_baro!r} is not finite")
    if not (math.isfinite(difference_age_s) and 0.0 <= difference_age_s <= max_age_s):
        raise DatumError(
            REASON_BARO_ONLY,
            f"the aircraft's geometric-minus-barometric difference is {difference_age_s:g} s old"
            f" (at most {max_age_s:g} s)",
        )
    return alt + float(geo_minus_baro)


def to_ellipsoid(
    alt: float,
    datum: Datum | str,
    lat: float,
    lon: float,
    *,
    geoid: Geoid | None = None,
    geo_minus_baro: float | None = None,
    difference_age_s: float = 0.0,
    max_age_s: float = MAX_GEO_MINUS_BARO_AGE_S,
) -> float:
    """Height above the WGS84 ellipsoid (m) of ``alt`` (m) in ``datum`` at ``(lat, lon)`` (deg).

    ``geoid`` is needed for ``Datum.MSL`` (default :func:`load_geoid`);
    ``geo_minus_baro`` for ``Datum.BAROMETRIC``.  Raises :class:`DatumError`
    (``reason`` = drop reason) when the altitude cannot be converted.
    """
    try:
        d = Datum(datum)
    except ValueError:
        known = [x.value for x in Datum]
        raise DatumError(REASON_DATUM, f"unknown altitude datum {datum!r} (one of {known})") from None
    if d is Datum.ELLIPSOID:
        return _finite_alt(alt)
    if d is Datum.MSL:
        return (geoid if geoid is not None else load_geoid()).msl_to_ellipsoid(lat, lon, alt)
    return baro_to_ellipsoid(alt, geo_minus_baro=geo_minus_baro, difference_age_s=difference_age_s, max_age_s=max_age_s)
