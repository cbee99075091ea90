import numpy as np
import pytest

from pipeline.profile.geodesy import geodetic_from_local, local_from_geodetic


def test_round_trip_over_kilometres():
    e = np.linspace(-5000, 5000, 41)
    n = np.linspace(3000, -3000, 41)
    lat, lon = geodetic_from_local(e, n, 48.137, 11.575)
    e2, n2 = local_from_geodetic(lat, lon, 48.137, 11.575)
    np.testing.assert_allclose(e2, e, atol=1e-6)
    np.testing.assert_allclose(n2, n, atol=1e-6)


def test_one_arcminute_of_latitude_is_a_nautical_mile_at_45_deg():
    # At 45 deg the meridian arc per minute is 1852.2 m (WGS-84), close to the nautical mile.
    _, north = local_from_geodetic(np.array([45.0 + 1 / 60]), np.array([0.0]), 45.0, 0.0)
    assert north[0] == pytest.approx(1852.2, abs=0.5)


def test_east_shrinks_with_cos_latitude():
    e0, _ = local_from_geodetic(np.array([0.0]), np.array([0.001]), 0.0, 0.0)
    e60, _ = local_from_geodetic(np.array([60.0]), np.array([0.001]), 60.0, 0.0)
    assert e60[0] / e0[0] == pytest.approx(0.5, rel=3e-3)
