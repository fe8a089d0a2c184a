"""The airspace ENU frame: sub-millimetre round trips within 50 km, and values against textbook geodesy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from utm.errors import DomainError
from utm.wire.geodesy import EnuFrame

A = 6_378_137.0  # WGS84 semi-major axis (m)
F = 1 / 298.257223563
E2 = F * (2 - F)

ORIGINS = [EnuFrame(47.3977, 8.5456, 488.0), EnuFrame(-33.9, 151.2, 30.0), EnuFrame(69.6, -179.9, 0.0)]


@pytest.mark.parametrize("frame", ORIGINS)
def test_dense_round_trip_under_a_millimetre_within_50_km(frame: EnuFrame) -> None:
    rng = np.random.default_rng(3)
    n = 20_000
    enu = np.column_stack((rng.uniform(-50e3, 50e3, n), rng.uniform(-50e3, 50e3, n), rng.uniform(-400.0, 5_000.0, n)))
    enu = enu[np.hypot(enu[:, 0], enu[:, 1]) <= 50e3]
    lat, lon, alt = frame.to_geodetic(enu)
    back = frame.to_enu(lat, lon, alt)
    assert np.max(np.linalg.norm(back - enu, axis=1)) < 1e-3
    # and the other way round, from geodetic points
    lat2, lon2, alt2 = frame.to_geodetic(frame.to_enu(lat, lon, alt))
    assert np.max(np.abs(alt2 - alt)) < 1e-3
    assert np.max(np.abs(lat2 - lat)) < 1e-8  # deg, ~1 mm
    assert np.max(np.abs((lon2 - lon + 180.0) % 360.0 - 180.0)) < 3e-8  # deg, wraps at the antimeridian


@settings(max_examples=200, deadline=None)
@given(
    lat0=st.floats(-85, 85),
    lon0=st.floats(-180, 180),
    e=st.floats(-50e3, 50e3),
    n=st.floats(-50e3, 50e3),
    u=st.floats(-400, 10_000),
)
def test_round_trip_anywhere(lat0: float, lon0: float, e: float, n: float, u: float) -> None:
    frame = EnuFrame(lat0, lon0, 100.0)
    back = frame.to_enu(*frame.to_geodetic([e, n, u]))
    assert np.linalg.norm(back[0] - [e, n, u]) < 1e-3


@pytest.mark.parametrize("frame", ORIGINS)
def test_against_the_ellipsoids_radii_of_curvature(frame: EnuFrame) -> None:
    phi = math.radians(frame.lat0)
    w = math.sqrt(1 - E2 * math.sin(phi) ** 2)
    m = A * (1 - E2) / w**3  # meridional radius (m)
    nu = A / w  # prime-vertical radius (m)
    d = 1e-3  # deg, ~111 m: linearisation error ~1e-5 m
    enu = frame.to_enu(
        [frame.lat0, frame.lat0 + d, frame.lat0, frame.lat0],
        [frame.lon0, frame.lon0, frame.lon0 + d, frame.lon0],
        [frame.alt0, frame.alt0, frame.alt0, frame.alt0 + 100.0],
    )
    np.testing.assert_allclose(enu[0], [0, 0, 0], atol=1e-6)
    assert enu[1, 1] == pytest.approx((m + frame.alt0) * math.radians(d), abs=1e-3)
    assert enu[2, 0] == pytest.approx((nu + frame.alt0) * math.cos(phi) * math.radians(d), abs=1e-3)
    np.testing.assert_allclose(enu[3], [0, 0, 100.0], atol=1e-6)
    # Earth curvature: 111 m north drops below the tangent plane by about d^2 / 2R.
    assert enu[1, 2] == pytest.approx(-(enu[1, 1] ** 2) / (2 * m), abs=1e-4)


def test_velocity_is_rotated_into_the_origin_frame() -> None:
    frame = ORIGINS[0]
    lat, lon, _ = frame.to_geodetic([[50e3, 0.0, 0.0]])
    v = frame.velocity_to_enu(lat, lon, [[0.0, 0.0, 10.0]])  # climbing at 10 m/s, 50 km east
    tilt = 50e3 / 6.39e6  # rad, the angle between the two verticals
    assert v[0, 0] == pytest.approx(10.0 * tilt, rel=0.01)  # leans east in the origin's frame
    assert np.linalg.norm(v) == pytest.approx(10.0, rel=1e-12)
    np.testing.assert_allclose(frame.velocity_from_enu(lat, lon, v), [[0.0, 0.0, 10.0]], atol=1e-12)


def test_shapes() -> None:
    frame = ORIGINS[0]
    assert frame.to_enu(47.4, 8.5, 500.0).shape == (1, 3)
    assert frame.to_enu(np.full(5, 47.4), np.full(5, 8.5), np.full(5, 500.0)).shape == (5, 3)
    lat, lon, alt = frame.to_geodetic(np.zeros((7, 3)))
    assert lat.shape == lon.shape == alt.shape == (7,)


@pytest.mark.parametrize(
    ("args", "field"),
    [((float("nan"), 8.5, 0.0), "lat0"), ((91.0, 8.5, 0.0), "lat0"), ((90.0, 0.0, 0.0), "lat0"), ((0, 200, 0), "lon0")],
)
def test_bad_origin(args: tuple[float, float, float], field: str) -> None:
    with pytest.raises(DomainError) as info:
        EnuFrame(*args)
    assert info.value.field == field


def test_bad_inputs_are_refused() -> None:
    frame = ORIGINS[0]
    with pytest.raises(DomainError, match="lat"):
        frame.to_enu([47.0, float("nan")], [8.0, 8.0], [0.0, 0.0])
    with pytest.raises(DomainError, match="enu"):
        frame.to_geodetic(np.zeros((4, 2)))
    with pytest.raises(DomainError, match="enu"):
        frame.to_geodetic([[0.0, 0.0, float("inf")]])


def test_lengths_must_agree_but_scalars_broadcast() -> None:
    frame = ORIGINS[0]
    assert frame.to_enu([47.4, 47.5], [8.5, 8.6], 500.0).shape == (2, 3)
    with pytest.raises(DomainError, match="lengths"):
        frame.to_enu([47.4, 47.5], [8.5, 8.6, 8.7], 500.0)


def test_velocity_rows_must_match_positions() -> None:
    frame = ORIGINS[0]
    assert frame.velocity_to_enu(47.4, 8.5, np.zeros((3, 3))).shape == (3, 3)
    with pytest.raises(DomainError, match="velocities"):
        frame.velocity_to_enu([47.4, 47.5], [8.5, 8.6], np.zeros((3, 3)))
