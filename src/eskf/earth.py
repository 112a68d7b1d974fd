r"""Earth models: WGS-84 constants, gravitation (not plumb-bob gravity) and geodetic helpers.

The ECEF measurement model of conventions.md §7 needs the *gravitational* (mass-attraction)
acceleration ``g_G``: the centripetal term ``⌊ω_G×⌋² p_G`` is part of the accelerometer model,
so using normal ("plumb-bob") gravity there would count it twice (erratum E15).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "WGS84_A",
    "WGS84_F",
    "WGS84_E2",
    "WGS84_GM",
    "WGS84_J2",
    "EARTH_RATE",
    "ConstantGravity",
    "Wgs84Gravitation",
    "geodetic_to_ecef",
    "R_ecef_enu",
]

WGS84_A = 6378137.0  #: semi-major axis [m]
WGS84_F = 1.0 / 298.257223563  #: flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  #: first eccentricity squared
WGS84_GM = 3.986004418e14  #: gravitational constant incl. atmosphere [m³/s²]
WGS84_J2 = 1.082629821313e-3  #: second zonal harmonic (= -√5 C̄20)
EARTH_RATE = 7.292115e-5  #: Earth rotation rate [rad/s]


@dataclass(frozen=True, slots=True)
class ConstantGravity:
    """A constant gravitational acceleration vector ``g_G`` [m/s²] (gradient zero)."""

    vector: tuple[float, float, float] = (0.0, 0.0, -9.81)

    position_dependent = False

    def __post_init__(self):
        v = tuple(float(x) for x in np.asarray(self.vector, dtype=float).reshape(3))
        object.__setattr__(self, "vector", v)

    def at(self, p_G) -> np.ndarray:
        """``g_G`` (3,) or (N, 3) for positions ``p_G`` (3,) or (N, 3) [m]."""
        p = np.asarray(p_G)
        return np.broadcast_to(np.asarray(self.vector), p.shape).astype(np.result_type(p, float))

    def gradient(self, p_G) -> np.ndarray:
        """``∂g/∂p`` (3, 3): zero."""
        return np.zeros((3, 3))


@dataclass(frozen=True, slots=True)
class Wgs84Gravitation:
    r"""WGS-84 point-mass + J2 gravitation in ECEF (or ECI at the same instant), [m/s²].

    .. math::
        g = -\frac{GM}{r^3}\Big[x(1 + \tfrac32 J_2 \tfrac{a^2}{r^2}(1 - 5\tfrac{z^2}{r^2})),\;
        y(\cdot),\; z(1 + \tfrac32 J_2 \tfrac{a^2}{r^2}(3 - 5\tfrac{z^2}{r^2}))\Big]

    The gradient ``∂g/∂p`` enters ``F[ṽ, p̃]`` (conventions.md §7, remark); it is evaluated by
    complex-step differentiation of this formula, exact to round-off.
    """

    gm: float = WGS84_GM
    a: float = WGS84_A
    j2: float = WGS84_J2

    position_dependent = True

    def at(self, p_G) -> np.ndarray:
        """Gravitation (3,) or (N, 3) at ECEF positions ``p_G`` [m]; accepts complex input."""
        p = np.asarray(p_G)
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        r2 = x * x + y * y + z * z
        r = np.sqrt(r2)
        k = -self.gm / (r2 * r)
        c = 1.5 * self.j2 * self.a**2 / r2
        zz = z * z / r2
        fxy = k * (1.0 + c * (1.0 - 5.0 * zz))
        fz = k * (1.0 + c * (3.0 - 5.0 * zz))
        return np.stack([fxy * x, fxy * y, fz * z], axis=-1)

    def gradient(self, p_G) -> np.ndarray:
        """``∂g/∂p`` (3, 3) at one ECEF position, by complex step (h = 1e-20 |p|)."""
        p = np.asarray(p_G, dtype=float).reshape(3)
        h = 1e-20 * max(float(np.linalg.norm(p)), 1.0)
        jac = np.empty((3, 3))
        for j in range(3):
            pc = p.astype(complex)
            pc[j] += 1j * h
            jac[:, j] = self.at(pc).imag / h
        return jac


def geodetic_to_ecef(lat_rad: float, lon_rad: float, height_m: float = 0.0) -> np.ndarray:
    """ECEF position [m] of a WGS-84 geodetic point (latitude, longitude in rad, ellipsoidal height)."""
    s, c = np.sin(lat_rad), np.cos(lat_rad)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
    return np.array(
        [(n + height_m) * c * np.cos(lon_rad), (n + height_m) * c * np.sin(lon_rad), (n * (1.0 - WGS84_E2) + height_m) * s]
    )


def R_ecef_enu(lat_rad: float, lon_rad: float) -> np.ndarray:
    """Rotation (3, 3) mapping East-North-Up vectors at (lat, lon) into ECEF: ``x_E = R @ x_ENU``."""
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    east = np.array([-so, co, 0.0])
    north = np.array([-sl * co, -sl * so, cl])
    up = np.array([cl * co, cl * so, sl])
    return np.column_stack([east, north, up])
