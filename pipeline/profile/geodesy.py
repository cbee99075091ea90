"""WGS-84 latitude/longitude <-> local east/north metres on the tangent plane at a reference.

The synthetic SUV converts its metric positions to lat/lon with `geodetic_from_local`;
ingest converts back with `local_from_geodetic`. Over a few kilometres the
first-order (radii of curvature at the reference) plane errs by millimetres,
far below the INS's 1e-7 degree quantisation.
"""

from __future__ import annotations

import numpy as np

_A = 6378137.0  # WGS-84 semi-major axis [m]
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _radii(lat0_deg: float) -> tuple[float, float]:
    phi = np.deg2rad(lat0_deg)
    w = 1.0 - _E2 * np.sin(phi) ** 2
    meridian = _A * (1.0 - _E2) / w**1.5  # north-south radius of curvature
    normal = _A / np.sqrt(w)  # east-west (prime vertical)
    return float(meridian), float(normal * np.cos(phi))


def local_from_geodetic(lat_deg: np.ndarray, lon_deg: np.ndarray, lat0_deg: float, lon0_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(east, north) metres of (lat, lon) from the reference (lat0, lon0)."""
    r_n, r_e = _radii(lat0_deg)
    east = np.deg2rad(np.asarray(lon_deg, dtype=np.float64) - lon0_deg) * r_e
    north = np.deg2rad(np.asarray(lat_deg, dtype=np.float64) - lat0_deg) * r_n
    return east, north


def geodetic_from_local(east: np.ndarray, north: np.ndarray, lat0_deg: float, lon0_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `local_from_geodetic`: (lat, lon) degrees."""
    r_n, r_e = _radii(lat0_deg)
    lat = lat0_deg + np.rad2deg(np.asarray(north, dtype=np.float64) / r_n)
    lon = lon0_deg + np.rad2deg(np.asarray(east, dtype=np.float64) / r_e)
    return lat, lon
