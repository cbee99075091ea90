"""WGS-84 latitude/longitude <-> local map metres (x east, y north), and the heading correction.

The local frame is a transverse Mercator projection of the WGS-84 ellipsoid
centred at the reference (lat_0, lon_0 at it, scale 1 on its meridian), computed
by PROJ through pyproj. Why this projection:

- conformal: angles and shapes are kept at every point, so a vehicle's yaw,
  curvature and side slip mean in x/y what they mean on the ground; only the
  scale grows, by (x/R)^2 / 2 with x the distance east of the reference's
  meridian (1.1e-5 at 30 km, 4.4e-5 at 60 km; none north-south). The map
  metres are not rescaled by it: a position cannot be (the scale varies from
  point to point), and against the INS's 1e-7 degree (1 cm) quantisation it is
  0.2 mm on a 20 m step at 30 km;
- exact on the ellipsoid (PROJ's extended transverse Mercator is nanometre
  accurate this close to its meridian), where the equirectangular plane it
  replaces, with the radii of curvature at the reference, erred by metres at
  5 km and tens of metres at 20 km.

Grid north (the y axis) is true north (the meridian) only on the reference's
meridian: elsewhere it is turned by the meridian convergence gamma (about
Delta-lon * sin(lat), 0.2 deg at 20 km east at 48 deg latitude). An INS heading
is clockwise from true north, so its direction in the map frame, counter-clockwise
from grid east, is yaw = pi/2 - heading + gamma (`yaw_from_heading`); the
synthetic SUV writes heading = pi/2 - yaw + gamma (`heading_from_yaw`). Without
it, yaw and the direction of travel in x/y disagree by gamma.

The synthetic SUV converts its metric positions to lat/lon with
`geodetic_from_local` (PROJ's inverse projection); ingest converts back with
`local_from_geodetic`, and the gridder turns a compass heading into map yaw with
the convergence at each row's x/y (`convergence_at_local`).
"""

from __future__ import annotations

import functools

import numpy as np
from pyproj import Proj


@functools.lru_cache(maxsize=32)
def _projection(lat0_deg: float, lon0_deg: float) -> Proj:
    """The transverse Mercator centred at (lat0, lon0), built once per reference (a Proj is a pyproj Transformer)."""
    return Proj(proj="tmerc", lat_0=lat0_deg, lon_0=lon0_deg, k_0=1.0, x_0=0.0, y_0=0.0, ellps="WGS84", units="m")


def _f(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def local_from_geodetic(lat_deg: np.ndarray, lon_deg: np.ndarray, lat0_deg: float, lon0_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(east, north) map metres of (lat, lon) from the reference (lat0, lon0); inf/NaN where the input is not a position."""
    east, north = _projection(float(lat0_deg), float(lon0_deg))(_f(lon_deg), _f(lat_deg))
    return _f(east), _f(north)


def geodetic_from_local(east: np.ndarray, north: np.ndarray, lat0_deg: float, lon0_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `local_from_geodetic`: (lat, lon) degrees."""
    lon, lat = _projection(float(lat0_deg), float(lon0_deg))(_f(east), _f(north), inverse=True)
    return _f(lat), _f(lon)


def convergence(lat_deg: np.ndarray, lon_deg: np.ndarray, lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """[rad] the meridian convergence at (lat, lon): the angle from true north to grid north, clockwise positive.

    Positive east of the reference's meridian in the northern hemisphere (PROJ's sign);
    a direction's grid bearing is its true bearing minus it.
    """
    factors = _projection(float(lat0_deg), float(lon0_deg)).get_factors(_f(lon_deg), _f(lat_deg))
    return np.deg2rad(np.asarray(factors.meridian_convergence, dtype=np.float64))


def convergence_at_local(east: np.ndarray, north: np.ndarray, lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """[rad] `convergence` at the map point (east, north)."""
    lat, lon = geodetic_from_local(east, north, lat0_deg, lon0_deg)
    return convergence(lat, lon, lat0_deg, lon0_deg)


def yaw_from_heading(heading_rad: np.ndarray, gamma_rad: np.ndarray) -> np.ndarray:
    """Map yaw (counter-clockwise from grid east) [rad] of a heading clockwise from true north [rad], gamma: `convergence`."""
    return np.pi / 2.0 - _f(heading_rad) + _f(gamma_rad)


def heading_from_yaw(yaw_rad: np.ndarray, gamma_rad: np.ndarray) -> np.ndarray:
    """Inverse of `yaw_from_heading`: the true heading, clockwise from north [rad], of a map yaw."""
    return np.pi / 2.0 - _f(yaw_rad) + _f(gamma_rad)
