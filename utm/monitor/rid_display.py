"""The InterUSS Remote ID *observation* interface, served from the monitor's tracks.

InterUSS's "Remote ID Display Data Observation" API (0.3.0, the models in
``uas_standards.interuss.automated_testing.rid.v1.observation``) is what
uss_qualifier calls on a Display Provider to see what its users see.
Mounted under :data:`PREFIX` (so the observation base URL is
``http://<service>/rid/observation``):

- ``GET /rid/observation/display_data?view=lat1,lng1,lat2,lng2``: the tracks
  inside the view box (``GetDisplayDataResponse``).  As F3411 asks of a
  Display Provider: a view whose diagonal is over 7 km
  (``NetMaxDisplayAreaDiagonalKm``) is refused (422, field ``view``); over
  2 km (``NetDetailsMaxDisplayAreaDiagonalKm``) it shows ``clusters`` (the
  view cut in 5 x 5 cells, each non-empty cell a cluster with its count,
  so every cluster's diagonal is 20 % of the view's, over
  ``NetMinClusterSizePercent``), not flights;
- ``GET /rid/observation/display_data/{id}``: ``GetDetailsResponse`` of a
  track: ``uas.id`` is the vehicle id, ``operator.id`` the operator owning
  the track (the registry's, or the one whose key first carried it); 404
  for an id with no track in the picture.

Each flight is a track of the monitor's latest traffic picture
(:mod:`utm.monitor.picture`, hold-last-value, tracks received within
``track_expiry_s``): ``id`` the vehicle id, ``most_recent_position`` its
held WGS84 position (height above the ellipsoid), ``current_state`` its
send time, and its velocity turned back into F3411's terms at the vehicle:
``track`` clockwise from true north (361, "unknown", when the ground speed
is below F3411's 0.25 m/s resolution), ``speed`` capped at 254.25 m/s,
``vertical_speed`` up-positive capped at +-62 m/s; ``msl_alt`` is the EGM96
height (``alt - N``, :mod:`utm.wire.datum`), left out when the grid is not
installed.  What the picture does not hold is left out, never invented:
accuracies, ``aircraft_type`` (``NotDeclared``), ``operational_status``,
recent paths.

Visibility: any valid key, every track (broadcast positions are public, as
Remote ID; :mod:`utm.web.access`).  Antimeridian-crossing views are not
supported (the box is ``min..max`` of each coordinate).
"""

from __future__ import annotations

import asyncio
import datetime as dt
import logging
import math
from typing import Annotated, Any, Final

import numpy as np
from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool
from uas_standards.astm.f3411.v22a import constants as f3411c
from uas_standards.interuss.automated_testing.rid.v1 import observation as obs

from utm.api.deps import PrincipalDep
from utm.api.problems import problem_response, problem_responses
from utm.errors import DomainError, NotFoundError
from utm.monitor.picture import TrackPicture
from utm.monitor.service import Monitor
from utm.wire.datum import Geoid, GeoidGridMissingError, load_geoid
from utm.wire.geodesy import EnuFrame

__all__ = ["CLUSTER_GRID", "PREFIX", "View", "build_rid_router", "details", "display_data", "parse_view"]

PREFIX: Final = "/rid/observation"
CLUSTER_GRID: Final = 5
"""Cells per side of the cluster grid: each cell's diagonal is 1/5 of the view's (F3411 asks >= 15 %)."""
logger = logging.getLogger(__name__)

_PICTURE_WAIT_PERIODS: Final = 5.0
_PICTURE_WAIT_MIN_S: Final = 1.0


class View:
    """A view box ``lat1,lng1,lat2,lng2`` (the smallest box bounded by the two corners) and its diagonal."""

    def __init__(self, lat1: float, lng1: float, lat2: float, lng2: float) -> None:
        self.lat_lo, self.lat_hi = sorted((lat1, lat2))
        self.lng_lo, self.lng_hi = sorted((lng1, lng2))
        corner = EnuFrame(self.lat_lo, self.lng_lo, 0.0)
        far = corner.to_enu([self.lat_hi], [self.lng_hi], [0.0])[0]
        self.diagonal_m = float(np.hypot(far[0], far[1]))
        self.width_m, self.height_m = float(abs(far[0])), float(abs(far[1]))


def parse_view(view: str) -> View:
    """``lat1,lng1,lat2,lng2`` -> :class:`View`; :class:`DomainError` (field ``view``) if not that."""
    parts = view.split(",")
    if len(parts) != 4:
        raise DomainError("view", f"expected lat1,lng1,lat2,lng2, got {len(parts)} values")
    try:
        lat1, lng1, lat2, lng2 = (float(p) for p in parts)
    except ValueError:
        raise DomainError("view", "every value must be a number in degrees") from None
    if not all(-90.0 <= v <= 90.0 for v in (lat1, lat2)) or not all(-180.0 <= v <= 180.0 for v in (lng1, lng2)):
        raise DomainError("view", "latitudes must be in [-90, 90] and longitudes in [-180, 180]")
    v = View(lat1, lng1, lat2, lng2)
    if v.diagonal_m > f3411c.NetMaxDisplayAreaDiagonalKm * 1000:
        raise DomainError(
            "view", f"diagonal {v.diagonal_m / 1000:.1f} km is over F3411's {f3411c.NetMaxDisplayAreaDiagonalKm} km"
        )
    return v


def _rfc3339(t_ns: int) -> str:
    when = dt.datetime.fromtimestamp(t_ns // 1_000_000_000, tz=dt.UTC).replace(microsecond=(t_ns // 1000) % 1_000_000)
    return when.isoformat().replace("+00:00", "Z")


def _f3411_motion(v_east: float, v_north: float, v_up: float) -> tuple[float, float, float]:
    """Velocity at the vehicle -> F3411 ``track`` (deg clockwise from true north), ``speed``, ``vertical_speed``."""
    speed = math.hypot(v_east, v_north)
    if speed >= f3411c.MinSpeedResolution:
        track = math.degrees(math.atan2(v_east, v_north)) % 360.0
        if track >= 360.0:  # a tiny negative angle % 360 rounds to 360.0; F3411's range is [0, 360)
            track = 0.0
    else:
        track = float(f3411c.SpecialTrackDirection)  # F3411: not moving horizontally -> track unknown
    vs = max(-f3411c.MaxAbsVerticalSpeed, min(f3411c.MaxAbsVerticalSpeed, v_up))
    return track, min(speed, f3411c.MaxSpeed), vs


def _geodetic(picture: TrackPicture, frame: EnuFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Latitude, longitude, height (WGS84) and velocity at the vehicle ``(m, 3)`` of every track."""
    if len(picture) == 0:
        empty = np.zeros(0)
        return empty, empty, empty, np.zeros((0, 3))
    lat, lon, alt = frame.to_geodetic(picture.pos)
    vel = frame.velocity_from_enu(lat, lon, picture.vel)
    return lat, lon, alt, vel


def display_data(picture: TrackPicture, frame: EnuFrame, view: View, geoid: Geoid | None = None) -> dict[str, Any]:
    """``GetDisplayDataResponse`` (as JSON-ready dicts) of the tracks of ``picture`` inside ``view``.

    With a ``geoid``, each position also carries its EGM96 ``msl_alt`` (``alt - N``).
    """
    lat, lon, alt, vel = _geodetic(picture, frame)
    inside = np.flatnonzero((lat >= view.lat_lo) & (lat <= view.lat_hi) & (lon >= view.lng_lo) & (lon <= view.lng_hi))
    if view.diagonal_m > f3411c.NetDetailsMaxDisplayAreaDiagonalKm * 1000:
        return dict(obs.GetDisplayDataResponse(flights=[], clusters=_clusters(view, lat[inside], lon[inside])))
    n_geoid = geoid.heights(lat[inside], lon[inside]) if geoid is not None and inside.size else None
    flights = []
    for i, k in enumerate(inside.tolist()):
        position = obs.Position(lat=float(lat[k]), lng=float(lon[k]), alt=float(alt[k]))
        if n_geoid is not None:
            meters = float(alt[k] - n_geoid[i])
            position.msl_alt = obs.MSLAltitude(meters=meters, reference_datum=obs.AltitudeReference.EGM96)
        track, speed, vs = _f3411_motion(float(vel[k, 0]), float(vel[k, 1]), float(vel[k, 2]))
        t_ns = picture.t_ns - round(float(picture.age_s[k]) * 1e9)
        flights.append(
            obs.Flight(
                id=picture.ids[int(picture.rows[k])],
                aircraft_type=obs.UAType.NotDeclared,
                current_state=obs.CurrentState(timestamp=_rfc3339(t_ns), track=track, speed=speed, vertical_speed=vs),
                most_recent_position=position,
            )
        )
    return dict(obs.GetDisplayDataResponse(flights=flights, clusters=[]))


def _clusters(view: View, lat: np.ndarray, lon: np.ndarray) -> list[obs.Cluster]:
    n = CLUSTER_GRID
    dlat = (view.lat_hi - view.lat_lo) / n
    dlng = (view.lng_hi - view.lng_lo) / n
    i = np.clip(((lat - view.lat_lo) / dlat).astype(int), 0, n - 1) if dlat > 0 else np.zeros(lat.size, dtype=int)
    j = np.clip(((lon - view.lng_lo) / dlng).astype(int), 0, n - 1) if dlng > 0 else np.zeros(lon.size, dtype=int)
    cells, counts = np.unique(i * n + j, return_counts=True)
    area = (view.width_m / n) * (view.height_m / n)
    out = []
    for cell, count in zip(cells.tolist(), counts.tolist(), strict=True):
        ci, cj = divmod(cell, n)
        lo = obs.Position(lat=view.lat_lo + ci * dlat, lng=view.lng_lo + cj * dlng)
        hi = obs.Position(lat=view.lat_lo + (ci + 1) * dlat, lng=view.lng_lo + (cj + 1) * dlng)
        out.append(obs.Cluster(corners=[lo, hi], area_sqm=area, number_of_flights=int(count)))
    return out


def details(picture: TrackPicture, vehicle_id: str, owner: str | None) -> dict[str, Any] | None:
    """``GetDetailsResponse`` of a track in ``picture``, or ``None`` if it has none."""
    n = picture.n_ids
    ids = picture.ids
    rows = {int(r) for r in picture.rows.tolist()}
    row = next((r for r in rows if r < n and ids[r] == vehicle_id), None)
    if row is None:
        return None
    return dict(obs.GetDetailsResponse(operator=obs.Operator(id=owner), uas=obs.UAS(id=vehicle_id)))


async def _picture(monitor: Monitor) -> TrackPicture | None:
    """The monitor's latest picture, waiting (as one more viewer) for the next cycle if none is held."""
    tap = monitor.picture
    with tap.watching():
        loop = asyncio.get_running_loop()
        deadline = loop.time() + max(_PICTURE_WAIT_MIN_S, _PICTURE_WAIT_PERIODS * monitor.config.period_s)
        while tap.latest is None and loop.time() < deadline:
            await asyncio.sleep(min(0.02, monitor.config.period_s))
        return tap.latest


_geoid_warned = False


def _geoid() -> Geoid | None:
    """The EGM96 grid for ``msl_alt``, or ``None`` (then ``msl_alt`` is left out) if it is not installed."""
    global _geoid_warned
    try:
        return load_geoid()
    except GeoidGridMissingError as exc:
        if not _geoid_warned:
            _geoid_warned = True
            logger.warning("display_data without msl_alt: %s", exc)
        return None


def _monitor(request: Request) -> Monitor:
    monitor: Monitor | None = getattr(request.app.state, "monitor", None)
    if monitor is None:
        raise NotFoundError("monitor", "in this service (UTM_MONITOR_ENABLED=false?)")
    return monitor


def _no_picture(request: Request) -> JSONResponse:
    return problem_response(request, 503, "monitor-unavailable", "the monitor produced no traffic picture in time")


_JSON: Final[dict[str, dict[str, Any]]] = {"application/json": {}}


def build_rid_router() -> APIRouter:
    """The observation routes (they need ``app.state.monitor``)."""
    router = APIRouter(prefix=PREFIX, tags=["remote id"], responses=problem_responses(401, 404, 422))

    @router.get(
        "/display_data",
        summary="Remote ID display data (InterUSS observation API 0.3.0)",
        response_model=None,
        responses={
            200: {"description": "`GetDisplayDataResponse` of the InterUSS observation API", "content": _JSON},
            **problem_responses(503),
        },
    )
    async def get_display_data(
        request: Request,
        principal: PrincipalDep,
        view: Annotated[str, Query(max_length=200, description="lat1,lng1,lat2,lng2 (degrees, WGS84)")],
    ) -> JSONResponse:
        box = parse_view(view)
        monitor = _monitor(request)
        picture = await _picture(monitor)
        if picture is None:
            return _no_picture(request)
        geoid = await run_in_threadpool(_geoid)
        return JSONResponse(display_data(picture, monitor.config.frame, box, geoid))

    @router.get(
        "/display_data/{id}",
        summary="Details of a Remote ID flight (InterUSS observation API 0.3.0)",
        response_model=None,
        responses={
            200: {"description": "`GetDetailsResponse` of the InterUSS observation API", "content": _JSON},
            **problem_responses(503),
        },
    )
    async def get_details(
        request: Request,
        principal: PrincipalDep,
        flight_id: Annotated[str, Path(alias="id", max_length=200, description="`id` of a flight of display_data")],
    ) -> JSONResponse:
        monitor = _monitor(request)
        picture = await _picture(monitor)
        if picture is None:
            return _no_picture(request)
        owner = monitor.engine.tracks.registered_owner(flight_id)
        if owner is None:
            row = monitor.engine.tracks.index_of(flight_id)
            owner = monitor.engine.tracks.owner_of(row) if row is not None else None
        out = details(picture, flight_id, owner)
        if out is None:
            raise NotFoundError("flight", flight_id)
        return JSONResponse(out)

    return router
