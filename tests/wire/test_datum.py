"""utm.wire.datum: EGM96 geoid heights against NGA's published values, refusals with their reasons.

The geoid tests need Debian's ``proj-data`` grid (``/usr/share/proj/egm96_15.gtx``).
Without it they skip with the reason, unless ``UTM_REQUIRE_GEOID=1`` (set by
``.ci/run``), where they fail.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from utm.errors import DomainError
from utm.wire import datum
from utm.wire.datum import (
    REASON_BARO_ONLY,
    REASON_DATUM,
    REASON_GEOID_MISSING,
    Datum,
    DatumError,
    Geoid,
    GeoidGridMissingError,
    baro_to_ellipsoid,
    load_geoid,
    to_ellipsoid,
)

# NGA's EGM96 distribution (README of INTPT.F, "OUTINTPT.DAT"): geoid heights (m)
# interpolated from the same 15' grid WW15MGH, at these latitudes / longitudes (deg, east 0-360).
NGA_OUTINTPT = [
    (38.6281550, 269.7791550, -31.628),
    (-14.6212170, 305.0211140, -2.969),
    (46.8743190, 102.4487290, -43.575),
    (-23.6174460, 133.8747120, 15.871),
    (38.6254730, 359.9995000, 50.066),
    (-0.4667440, 0.0023000, 17.329),
]
# NGA interpolates with a bicubic spline, PROJ bilinearly: 6 cm apart at most on these points.
NGA_TOLERANCE_M = 0.1


@pytest.fixture(scope="module")
def geoid() -> Geoid:
    try:
        return load_geoid()
    except GeoidGridMissingError as exc:
        if os.environ.get("UTM_REQUIRE_GEOID") == "1":
            pytest.fail(f"UTM_REQUIRE_GEOID=1 but {exc}")
        pytest.skip(str(exc))


@pytest.mark.parametrize(("lat", "lon_east", "n_nga"), NGA_OUTINTPT)
def test_geoid_height_matches_nga(geoid: Geoid, lat: float, lon_east: float, n_nga: float) -> None:
    lon = lon_east - 360.0 if lon_east > 180.0 else lon_east
    assert geoid.height(lat, lon) == pytest.approx(n_nga, abs=NGA_TOLERANCE_M)


def test_geoid_height_at_the_poles_is_the_grid_node(geoid: Geoid) -> None:
    # EGM96 at the poles: +13.606 m (north), -29.534 m (south); one grid node each, any longitude.
    assert geoid.height(90.0, 0.0) == pytest.approx(13.606, abs=0.005)
    assert geoid.height(90.0, 123.0) == pytest.approx(13.606, abs=0.005)
    assert geoid.height(-90.0, -45.0) == pytest.approx(-29.534, abs=0.005)


def test_antimeridian_is_continuous(geoid: Geoid) -> None:
    assert geoid.height(10.0, 180.0) == pytest.approx(geoid.height(10.0, -180.0), abs=1e-6)
    assert geoid.height(10.0, 179.999) == pytest.approx(geoid.height(10.0, -179.999), abs=0.01)


def test_msl_to_ellipsoid_adds_the_geoid_height(geoid: Geoid) -> None:
    lat, lon = NGA_OUTINTPT[0][0], NGA_OUTINTPT[0][1] - 360.0
    h = geoid.msl_to_ellipsoid(lat, lon, 500.0)
    assert h == pytest.approx(500.0 - 31.628, abs=NGA_TOLERANCE_M)
    assert to_ellipsoid(500.0, Datum.MSL, lat, lon, geoid=geoid) == h
    assert to_ellipsoid(500.0, "msl", lat, lon) == h  # the default grid
    assert geoid.ellipsoid_to_msl(lat, lon, h) == pytest.approx(500.0, abs=1e-9)


def test_heights_vectorised_equal_scalars(geoid: Geoid) -> None:
    lats = [p[0] for p in NGA_OUTINTPT]
    lons = [p[1] - 360.0 if p[1] > 180.0 else p[1] for p in NGA_OUTINTPT]
    many = geoid.heights(lats, lons)
    assert many.shape == (len(lats),)
    assert list(many) == [geoid.height(a, b) for a, b in zip(lats, lons, strict=True)]


@settings(max_examples=200, deadline=None)
@given(
    lat=st.floats(-90.0, 90.0),
    lon=st.floats(-180.0, 180.0),
    alt=st.floats(-500.0, 20_000.0),
)
def test_round_trip_and_range(lat: float, lon: float, alt: float) -> None:
    try:
        g = load_geoid()
    except GeoidGridMissingError as exc:
        pytest.skip(str(exc))
    n = g.height(lat, lon)
    assert -107.0 < n < 86.0  # EGM96's range: -106.99 m (Indian Ocean) to +85.4 m (New Guinea)
    assert g.ellipsoid_to_msl(lat, lon, g.msl_to_ellipsoid(lat, lon, alt)) == pytest.approx(alt, abs=1e-6)


def test_bad_positions_are_refused(geoid: Geoid) -> None:
    with pytest.raises(DomainError, match="latitude outside"):
        geoid.height(90.5, 0.0)
    with pytest.raises(DomainError, match="longitude outside"):
        geoid.height(0.0, 269.0)  # 0-360 longitudes are not accepted silently
    with pytest.raises(DomainError, match="NaN"):
        geoid.height(math.nan, 0.0)
    with pytest.raises(DatumError) as err:
        geoid.msl_to_ellipsoid(0.0, 0.0, math.inf)
    assert err.value.reason == REASON_DATUM


def test_missing_grid_is_refused_naming_the_file_and_the_fix(tmp_path: Path) -> None:
    missing = tmp_path / "egm96_15.gtx"
    with pytest.raises(GeoidGridMissingError) as err:
        load_geoid(missing)
    text = str(err.value)
    assert str(missing) in text
    assert "proj-data" in text
    assert "UTM_GEOID_GRID" in text
    assert err.value.reason == REASON_GEOID_MISSING


def test_unreadable_grid_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "not-a-grid.gtx"
    bad.write_bytes(b"this is not a vertical grid\n" * 10)
    with pytest.raises(GeoidGridMissingError, match="not a vertical grid PROJ can read"):
        Geoid(bad)


def test_environment_points_at_another_grid(geoid: Geoid, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    elsewhere = tmp_path / "a folder with spaces" / "egm96 copy.gtx"
    elsewhere.parent.mkdir()
    shutil.copyfile(geoid.path, elsewhere)
    monkeypatch.setenv("UTM_GEOID_GRID", str(elsewhere))
    assert datum.geoid_grid_path() == elsewhere
    other = load_geoid()
    assert other.path == elsewhere.resolve()
    assert other.height(47.3977, 8.5456) == geoid.height(47.3977, 8.5456)
    monkeypatch.setenv("UTM_GEOID_GRID", str(tmp_path / "absent.gtx"))
    with pytest.raises(GeoidGridMissingError, match=r"absent\.gtx"):
        to_ellipsoid(100.0, Datum.MSL, 47.0, 8.0)


def test_grid_installed_later_is_picked_up(geoid: Geoid, tmp_path: Path) -> None:
    later = tmp_path / "later.gtx"
    with pytest.raises(GeoidGridMissingError):
        load_geoid(later)
    shutil.copyfile(geoid.path, later)
    assert load_geoid(later).height(0.0, 0.0) == geoid.height(0.0, 0.0)  # the refusal was not cached


def test_ellipsoid_passes_through() -> None:
    assert to_ellipsoid(123.4, Datum.ELLIPSOID, 47.0, 8.0) == 123.4
    with pytest.raises(DatumError) as err:
        to_ellipsoid(math.nan, Datum.ELLIPSOID, 47.0, 8.0)
    assert err.value.reason == REASON_DATUM


def test_barometric_needs_the_aircrafts_own_difference() -> None:
    # 10,000 ft pressure altitude, the aircraft's GNSS height 150 ft above it.
    assert baro_to_ellipsoid(3048.0, geo_minus_baro=45.72) == pytest.approx(3093.72)
    assert to_ellipsoid(3048.0, Datum.BAROMETRIC, 47.0, 8.0, geo_minus_baro=-30.0, difference_age_s=5.0) == 3018.0
    for kwargs in (
        {"geo_minus_baro": None},
        {"geo_minus_baro": 45.0, "difference_age_s": 31.0},
        {"geo_minus_baro": 45.0, "difference_age_s": -1.0},
        {"geo_minus_baro": math.nan},
    ):
        with pytest.raises(DatumError) as err:
            to_ellipsoid(3048.0, Datum.BAROMETRIC, 47.0, 8.0, **kwargs)  # type: ignore[arg-type]
        assert err.value.reason == REASON_BARO_ONLY
    with pytest.raises(DatumError, match="40 s old"):
        baro_to_ellipsoid(3048.0, geo_minus_baro=45.0, difference_age_s=40.0)
    assert baro_to_ellipsoid(3048.0, geo_minus_baro=45.0, difference_age_s=40.0, max_age_s=60.0) == 3093.0


def test_unknown_datum_is_refused() -> None:
    with pytest.raises(DatumError, match="unknown altitude datum 'above_home'") as err:
        to_ellipsoid(10.0, "above_home", 47.0, 8.0)
    assert err.value.reason == REASON_DATUM
