"""MSL altitudes of the drone bridges onto the ellipsoid with EGM96 (``utm.wire.datum``), when the source has no better.

MAVLink's ``GLOBAL_POSITION_INT.alt`` and PX4's ``alt`` are above mean sea
level.  The bridges first use the vehicle's GPS receiver's own separation
(``alt_ellipsoid - alt``, its model at that place); only without one do they
come here.  A bridge is given a :data:`GeoidChoice`: a loaded
:class:`~utm.wire.datum.Geoid`; the :class:`~utm.wire.datum.GeoidGridMissingError`
met when loading it (those states are refused as ``geoid_grid_missing``, and
the command said so at start); or ``None``, no geoid model in use (refused as
``altitude_datum``).
"""

from __future__ import annotations

from utm.errors import DomainError
from utm.wire.datum import REASON_DATUM, Geoid, GeoidGridMissingError, load_geoid

__all__ = ["GeoidChoice", "ellipsoid_from_msl", "load_geoid_or_error"]

GeoidChoice = Geoid | GeoidGridMissingError | None


def load_geoid_or_error() -> Geoid | GeoidGridMissingError:
    """The EGM96 geoid (``$UTM_GEOID_GRID`` or Debian's grid), or the error that names what is missing."""
    try:
        return load_geoid()
    except GeoidGridMissingError as exc:
        return exc


def ellipsoid_from_msl(geoid: GeoidChoice, lat: float, lon: float, alt_msl: float) -> float | str:
    """Height above the WGS84 ellipsoid (m) of an MSL altitude, or the drop reason why not."""
    if geoid is None:
        return REASON_DATUM
    if isinstance(geoid, GeoidGridMissingError):
        return geoid.reason
    try:
        return geoid.msl_to_ellipsoid(lat, lon, alt_msl)
    except DomainError as exc:
        return str(getattr(exc, "reason", REASON_DATUM))
