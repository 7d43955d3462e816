"""The WGS-84 Earth of the strapdown navigator: radii of curvature, normal gravity, the Earth's
rotation and the transport rate, all in the local north-east-down (NED) frame.

Equations from Groves, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation
Systems*, 2nd ed., §2.3–2.4 and §5.4: the meridian radius R_N and transverse radius R_E of
eq. (2.105–2.106), Somigliana's normal gravity with the free-air height correction of
eq. (2.134, 2.139–2.140), and ω_ie^n, ω_en^n of eq. (5.41–5.44). Latitude and longitude are in
radians, height in metres above the ellipsoid; gravity here is *gravity* (gravitation plus the
centrifugal part), so a level accelerometer at rest reads −g_n.

The functions are compiled scalar kernels (numba) so the mechanization and the filters' kernels
can call them per particle; arrays of latitudes go through numpy's vectorised forms below.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

A_M = 6378137.0  # semi-major axis [m]
F = 1.0 / 298.257223563  # flattening
E2 = F * (2.0 - F)  # first eccentricity squared
B_M = A_M * (1.0 - F)  # semi-minor axis [m]
OMEGA_IE = 7.292115e-5  # Earth rotation rate [rad/s]
MU = 3.986004418e14  # gravitational constant [m^3/s^2]
G_EQUATOR = 9.7803253359  # normal gravity at the equator [m/s^2]
K_SOMIGLIANA = 0.001931853  # Somigliana's constant


@njit(cache=True)
def radii(lat: float) -> tuple[float, float]:
    """Meridian (north–south) and transverse (east–west) radii of curvature [m] at geodetic
    latitude ``lat`` [rad]."""
    s = math.sin(lat)
    w = 1.0 - E2 * s * s
    r_n = A_M * (1.0 - E2) / w**1.5
    r_e = A_M / math.sqrt(w)
    return r_n, r_e


@njit(cache=True)
def ecef_from_llh(lat: float, lon: float, h: float) -> np.ndarray:
    """WGS-84 Earth-centred Earth-fixed position [m] of a geodetic point (rad, rad, m)."""
    _, r_e = radii(lat)
    cl = math.cos(lat)
    out = np.empty(3)
    out[0] = (r_e + h) * cl * math.cos(lon)
    out[1] = (r_e + h) * cl * math.sin(lon)
    out[2] = (r_e * (1.0 - E2) + h) * math.sin(lat)
    return out


@njit(cache=True)
def ecef_from_ned_rotation(lat: float, lon: float) -> np.ndarray:
    """The rotation C_n^e (3, 3) taking a NED vector at (lat, lon) [rad] into ECEF axes
    (its transpose takes ECEF into NED)."""
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    r = np.empty((3, 3))
    r[0, 0], r[0, 1], r[0, 2] = -sl * co, -so, -cl * co
    r[1, 0], r[1, 1], r[1, 2] = -sl * so, co, -cl * so
    r[2, 0], r[2, 1], r[2, 2] = cl, 0.0, -sl
    return r


@njit(cache=True)
def gravity_ned(lat: float, h: float) -> tuple[float, float, float]:
    """Normal gravity in NED [m/s²] at ``lat`` [rad] and ellipsoidal height ``h`` [m]:
    Somigliana at the surface, the free-air correction above it, and the small north
    component of the plumb-line's curvature with height."""
    s = math.sin(lat)
    g0 = G_EQUATOR * (1.0 + K_SOMIGLIANA * s * s) / math.sqrt(1.0 - E2 * s * s)
    m = OMEGA_IE * OMEGA_IE * A_M * A_M * B_M / MU
    g_down = g0 * (1.0 - 2.0 / A_M * (1.0 + F + m - 2.0 * F * s * s) * h + 3.0 * h * h / A_M**2)
    g_north = -8.08e-9 * h * math.sin(2.0 * lat)
    return g_north, 0.0, g_down


@njit(cache=True)
def earth_rate_ned(lat: float) -> tuple[float, float, float]:
    """The Earth's rotation rate ω_ie in NED [rad/s] at ``lat`` [rad]."""
    return OMEGA_IE * math.cos(lat), 0.0, -OMEGA_IE * math.sin(lat)


@njit(cache=True)
def transport_rate_ned(lat: float, h: float, v_n: float, v_e: float) -> tuple[float, float, float]:
    """The transport rate ω_en in NED [rad/s]: how the local-level frame turns as the vehicle
    moves over the curved Earth at north/east velocity ``v_n``, ``v_e`` [m/s]."""
    r_n, r_e = radii(lat)
    return (
        v_e / (r_e + h),
        -v_n / (r_n + h),
        -v_e * math.tan(lat) / (r_e + h),
    )


def radii_array(lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`radii` over an array of latitudes [rad]: meridian and transverse radii [m]."""
    w = 1.0 - E2 * np.sin(np.asarray(lat, float)) ** 2
    return A_M * (1.0 - E2) / w**1.5, A_M / np.sqrt(w)


def gravity_ned_array(lat: np.ndarray, h: np.ndarray) -> np.ndarray:
    """:func:`gravity_ned` over arrays of latitude [rad] and height [m]: (..., 3) [m/s²]."""
    lat, h = np.broadcast_arrays(np.asarray(lat, float), np.asarray(h, float))
    s2 = np.sin(lat) ** 2
    g0 = G_EQUATOR * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    m = OMEGA_IE**2 * A_M**2 * B_M / MU
    g_down = g0 * (1.0 - 2.0 / A_M * (1.0 + F + m - 2.0 * F * s2) * h + 3.0 * h**2 / A_M**2)
    return np.stack([-8.08e-9 * h * np.sin(2.0 * lat), np.zeros_like(lat), g_down], axis=-1)
