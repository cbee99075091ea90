"""The local map frame against oracles that are not it: the ellipsoid's geodesic (pyproj.Geod),
UTM from the EPSG database, PROJ's other transverse Mercator algorithm, ECEF -> ENU, and the
textbook scale factor and meridian convergence of a transverse Mercator."""

import numpy as np
import pytest
from pyproj import CRS, Geod, Transformer

from pipeline.profile.geodesy import convergence, geodetic_from_local, heading_from_yaw, local_from_geodetic, yaw_from_heading

LAT0, LON0 = 48.137, 11.575  # the issue's figures are at 48 deg latitude
GEOD = Geod(ellps="WGS84")
_A, _F = 6378137.0, 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _gauss_radius(lat_deg: float) -> float:
    """sqrt(meridian radius x prime-vertical radius) of WGS-84 at a latitude [m]."""
    w = 1.0 - _E2 * np.sin(np.deg2rad(lat_deg)) ** 2
    return float(_A * np.sqrt(1.0 - _E2) / w)


def _fwd(lon, lat, az, dist):
    lon2, lat2, _ = GEOD.fwd(lon, lat, az, dist)
    return np.asarray(lat2, float), np.asarray(lon2, float)


def _drive() -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) of a 60 km drive: a straight geodesic through the reference at azimuth 60 deg,
    then a loop 25 km out (every 10 m on the line, every ~20 m on the loop)."""
    lat_a, lon_a = _fwd(LON0, LAT0, 240.0, 30_000.0)
    _, az_start, _ = GEOD.inv(LON0, LAT0, lon_a, lat_a)  # the back azimuth, at A: towards the reference
    d = np.arange(0.0, 60_000.0 + 1.0, 10.0)
    lat_l, lon_l = _fwd(np.full(d.size, lon_a), np.full(d.size, lat_a), np.full(d.size, az_start), d)
    az = np.linspace(0.0, 360.0, 7855)
    lat_c, lon_c = _fwd(np.full(az.size, LON0), np.full(az.size, LAT0), az, np.full(az.size, 25_000.0))
    return np.concatenate((lat_l, lat_c)), np.concatenate((lon_l, lon_c))


def _mean_scale(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """A transverse Mercator's scale, 1 + x^2 / (2 R^2) (x east of its meridian), averaged along a chord from x1 to x2."""
    r2 = _gauss_radius(LAT0) ** 2
    return 1.0 + (x1 * x1 + x1 * x2 + x2 * x2) / (6.0 * r2)


def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive points and distant ones (every 250th against every 250th, 125 points apart and more)."""
    i = np.arange(n - 1)
    far = np.arange(0, n, 250)
    a, b = np.meshgrid(far, far, indexing="ij")
    keep = b > a
    return np.concatenate((i, a[keep])), np.concatenate((i + 1, b[keep]))


def test_distances_on_a_60_km_drive_match_the_geodesic_within_1e_5():
    lat, lon = _drive()
    x, y = local_from_geodetic(lat, lon, LAT0, LON0)
    assert np.abs(x).max() < 27_000.0 and np.hypot(x, y).max() > 29_000.0  # the drive reaches 30 km out
    i, j = _pairs(lat.size)
    _, _, d_geod = GEOD.inv(lon[i], lat[i], lon[j], lat[j])
    d_map = np.hypot(x[j] - x[i], y[j] - y[i])
    assert np.all(d_geod > 9.0) and d_geod.max() > 59_000.0
    rel = np.abs(d_map - d_geod) / d_geod
    assert rel.max() < 1e-5
    # What is left is the projection's scale, as a transverse Mercator has it: none besides.
    np.testing.assert_allclose(d_map / _mean_scale(x[i], x[j]), d_geod, rtol=2e-9)


def test_the_scale_grows_east_of_the_meridian_as_a_transverse_mercator():
    # 30 and 60 km east: the map metres are longer than the ground's by (x/R)^2/2, 1.1e-5 and 4.4e-5,
    # and kept so (a position cannot be rescaled by a factor that varies from point to point).
    for east in (30_000.0, 60_000.0):
        lat1, lon1 = _fwd(LON0, LAT0, 90.0, east)
        lat2, lon2 = _fwd(lon1, lat1, 0.0, 20.0)  # a 20 m step north there
        x, y = local_from_geodetic(np.array([lat1, lat2]), np.array([lon1, lon2]), LAT0, LON0)
        _, _, d = GEOD.inv(lon1, lat1, lon2, lat2)
        step = np.hypot(np.diff(x), np.diff(y))[0]
        assert step / d - 1.0 == pytest.approx(x[0] ** 2 / (2 * _gauss_radius(LAT0) ** 2), rel=1e-3)


def test_yaw_from_the_ins_heading_is_the_direction_of_travel_on_the_map():
    lat, lon = _drive()
    az, _, _ = GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])  # true heading of travel at each point [deg]
    ok = np.abs(np.diff(lon)) + np.abs(np.diff(lat)) > 0  # not the line's last point against the loop's first
    lat, lon, az = lat[:-1][ok], lon[:-1][ok], np.asarray(az)[ok]
    lat_q, lon_q = _fwd(lon, lat, az, np.full(az.size, 1.0))  # 1 m ahead along the heading
    x, y = local_from_geodetic(lat, lon, LAT0, LON0)
    xq, yq = local_from_geodetic(lat_q, lon_q, LAT0, LON0)
    travel = np.arctan2(yq - y, xq - x)
    gamma = convergence(lat, lon, LAT0, LON0)
    yaw = yaw_from_heading(np.deg2rad(az), gamma)
    err = np.angle(np.exp(1j * (yaw - travel)))
    far = np.hypot(x, y) > 24_000.0
    assert far.sum() > 5000 and np.abs(x[far]).max() > 24_000.0
    assert np.abs(err).max() < 1e-4
    # The convergence matters there (0.2 deg at 20-25 km east), with its sign: either way wrong fails.
    assert np.abs(np.angle(np.exp(1j * (np.pi / 2 - np.deg2rad(az) - travel))))[far].max() > 2e-3
    assert np.abs(np.angle(np.exp(1j * (np.pi / 2 - np.deg2rad(az) - gamma - travel))))[far].max() > 4e-3
    np.testing.assert_allclose(heading_from_yaw(yaw, gamma), np.deg2rad(az), atol=1e-12)


def test_the_convergence_is_a_transverse_mercators_and_0_2_deg_at_20_km_east():
    lat, lon = _fwd(np.full(3, LON0), np.full(3, LAT0), np.array([90.0, 45.0, 270.0]), np.array([20_000.0, 30_000.0, 20_000.0]))
    gamma = convergence(lat, lon, LAT0, LON0)
    # atan(tan(dlon) sin(lat)): the sphere's; the ellipsoid adds ~dlon^3 e'^2 here, 1e-10 rad.
    textbook = np.arctan(np.tan(np.deg2rad(lon - LON0)) * np.sin(np.deg2rad(lat)))
    np.testing.assert_allclose(gamma, textbook, atol=1e-8)
    assert np.rad2deg(gamma[0]) == pytest.approx(0.2, abs=0.005) and gamma[2] == pytest.approx(-gamma[0], rel=1e-3)


@pytest.mark.parametrize("east,north", [(5000.0, 3000.0), (20000.0, 10000.0), (-30000.0, 25000.0)])
def test_positions_equal_utm_from_the_epsg_database(east, north):
    # A reference on UTM zone 32's central meridian (9 deg E): the local frame is UTM less the reference, over k0.
    lat0, lon0, k0 = 48.137, 9.0, 0.9996
    utm = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    e_ref, n_ref = utm.transform(lon0, lat0)
    lon, lat = utm.transform(e_ref + k0 * east, n_ref + k0 * north, direction="INVERSE")
    x, y = local_from_geodetic(np.array([lat]), np.array([lon]), lat0, lon0)
    assert (x[0], y[0]) == (pytest.approx(east, abs=1e-6), pytest.approx(north, abs=1e-6))
    lat2, lon2 = geodetic_from_local(np.array([east]), np.array([north]), lat0, lon0)
    assert (lat2[0], lon2[0]) == (pytest.approx(lat, abs=1e-11), pytest.approx(lon, abs=1e-11))


@pytest.mark.parametrize("east,north", [(5000.0, 3000.0), (20000.0, 10000.0)])
def test_the_issues_points_agree_with_an_independent_tm_and_with_ecef_enu(east, north):
    # The issue's figures: the equirectangular plane was 2.6 m (east) off at 5 km E / 3 km N and 35 m at 20 / 10 km.
    snyder = CRS.from_proj4(f"+proj=tmerc +approx +lat_0={LAT0} +lon_0={LON0} +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m")
    lon, lat = Transformer.from_crs("EPSG:4326", snyder, always_xy=True).transform(east, north, direction="INVERSE")
    x, y = local_from_geodetic(np.array([lat]), np.array([lon]), LAT0, LON0)
    assert np.hypot(x[0] - east, y[0] - north) < 1e-3  # Evenden/Snyder's series, not PROJ's default algorithm
    # ECEF -> ENU on the tangent plane: the tangent plane and the conformal map part at third order in r/R.
    ecef = Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    d = np.subtract(ecef.transform(lon, lat, 0.0), ecef.transform(LON0, LAT0, 0.0))
    p, lam = np.deg2rad(LAT0), np.deg2rad(LON0)
    e = -np.sin(lam) * d[0] + np.cos(lam) * d[1]
    n = -np.sin(p) * np.cos(lam) * d[0] - np.sin(p) * np.sin(lam) * d[1] + np.cos(p) * d[2]
    r = np.hypot(east, north)
    assert np.hypot(x[0] - e, y[0] - n) < r**3 / (2 * _gauss_radius(LAT0) ** 2)  # 2 mm at 5.8 km, 14 cm at 22 km


def test_not_a_position_is_not_finite():
    x, y = local_from_geodetic(np.array([95.0, np.nan, 48.0]), np.array([11.0, 11.0, np.inf]), LAT0, LON0)
    assert not np.isfinite(x).any() and not np.isfinite(y).any()
