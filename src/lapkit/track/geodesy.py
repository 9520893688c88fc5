"""WGS-84 geodetic coordinates <-> a local east-north-up (ENU) tangent plane.

Exact, ECEF-based and vectorised: ``geodetic_to_enu`` converts (lat, lon, alt) to ECEF and
rotates the offset from the origin into the origin's ENU axes; ``enu_to_geodetic`` rotates
back and converts ECEF to geodetic with Bowring's method plus Newton refinement (converged to
well below a micrometre for any point near the Earth's surface). Angles in degrees at the
interface (as in KML and NavSatFix), metres otherwise. See docs/model.md section 1: ``x`` east,
``y`` north, ``z`` up.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: WGS-84 semi-major axis, m.
WGS84_A = 6378137.0
#: WGS-84 flattening.
WGS84_F = 1.0 / 298.257223563
#: WGS-84 semi-minor axis, m.
WGS84_B = WGS84_A * (1.0 - WGS84_F)
#: First eccentricity squared.
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

FloatArray = NDArray[np.float64]


def prime_vertical_radius(lat_deg: ArrayLike) -> FloatArray:
    """Radius of curvature in the prime vertical, N(φ) = a / sqrt(1 − e² sin² φ), m."""
    s = np.sin(np.radians(np.asarray(lat_deg, dtype=float)))
    return WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)


def geodetic_to_ecef(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS-84 geodetic (deg, deg, m above the ellipsoid) to Earth-centred Earth-fixed, m."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    h = np.asarray(alt_m, dtype=float)
    n = prime_vertical_radius(np.degrees(lat))
    cl = np.cos(lat)
    X = (n + h) * cl * np.cos(lon)
    Y = (n + h) * cl * np.sin(lon)
    Z = (n * (1.0 - WGS84_E2) + h) * np.sin(lat)
    return X, Y, Z


def ecef_to_geodetic(
    X: ArrayLike, Y: ArrayLike, Z: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ECEF (m) to WGS-84 geodetic (deg, deg, m). Not for points near the Earth's centre."""
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    Z = np.asarray(Z, dtype=float)
    lon = np.arctan2(Y, X)
    p = np.hypot(X, Y)
    # Bowring's formula via the parametric latitude β, iterated (3 steps: < 1e-12 rad).
    ep2 = WGS84_E2 / (1.0 - WGS84_E2)
    beta = np.arctan2(Z * WGS84_A, p * WGS84_B)
    lat = np.arctan2(
        Z + ep2 * WGS84_B * np.sin(beta) ** 3, p - WGS84_E2 * WGS84_A * np.cos(beta) ** 3
    )
    for _ in range(3):
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
        lat = np.arctan2(
            Z + ep2 * WGS84_B * np.sin(beta) ** 3, p - WGS84_E2 * WGS84_A * np.cos(beta) ** 3
        )
    sl = np.sin(lat)
    cl = np.cos(lat)
    # Height: p cos φ + Z sin φ − a sqrt(1 − e² sin² φ), stable at all latitudes.
    h = p * cl + Z * sl - WGS84_A * np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.degrees(lat), np.degrees(lon), h


def _enu_rotation(lat0_deg: float, lon0_deg: float) -> FloatArray:
    """Rows are the ENU unit vectors (east, north, up) at the origin, in ECEF."""
    lat = np.radians(lat0_deg)
    lon = np.radians(lon0_deg)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    return np.array(
        [
            [-so, co, 0.0],
            [-sl * co, -sl * so, cl],
            [cl * co, cl * so, sl],
        ]
    )


def geodetic_to_enu(
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    alt_m: ArrayLike,
    lat0_deg: float,
    lon0_deg: float,
    alt0_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Geodetic points to ENU (east, north, up) metres about the origin (lat0, lon0, alt0)."""
    X, Y, Z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
    X0, Y0, Z0 = geodetic_to_ecef(lat0_deg, lon0_deg, alt0_m)
    d = np.stack([X - X0, Y - Y0, Z - Z0])
    R = _enu_rotation(lat0_deg, lon0_deg)
    e, n, u = np.tensordot(R, d, axes=1)
    return e, n, u


def enu_to_geodetic(
    x_m: ArrayLike,
    y_m: ArrayLike,
    z_m: ArrayLike,
    lat0_deg: float,
    lon0_deg: float,
    alt0_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Inverse of :func:`geodetic_to_enu`: ENU metres about the origin to (lat, lon, alt)."""
    enu = np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x_m, y_m, z_m))))
    R = _enu_rotation(lat0_deg, lon0_deg)
    dX, dY, dZ = np.tensordot(R.T, enu, axes=1)
    X0, Y0, Z0 = geodetic_to_ecef(lat0_deg, lon0_deg, alt0_m)
    return ecef_to_geodetic(X0 + dX, Y0 + dY, Z0 + dZ)
