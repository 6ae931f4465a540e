"""Frames and physics the whole stack shares: quaternions, Euler angles, NED <-> body, geodesy, constants.

World frame NED (x north, y east, z down), body frame FRD; quaternions (w, x, y, z), Hamilton, rotating body
vectors into NED. Written out in plain floats: these run in the loop.

Geodesy: ``GeoOrigin`` maps local NED metres to latitude, longitude and altitude with a flat-earth model
(equirectangular with the WGS-84 radii of curvature at the origin, altitude straight up). The simulator uses
the same model, so the positions we report in SIL land exactly where JSBSim has the vehicle. Altitudes are
geodetic, reported as MSL: no geoid model.
"""

from __future__ import annotations

import math
from math import asin, atan2, cos, sin
from typing import Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

GRAVITY_M_S2: Final = 9.80665  # standard gravity (the MPU-6050's "g" too); the only definition in the flight stack

# ISA troposphere (valid below 11 km).
ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
_ISA_EXP = GRAVITY_M_S2 * 0.0289644 / (8.3144598 * ISA_LAPSE_K_M)  # g M / (R L), about 5.2559

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3

_INT32_MAX = 2**31 - 1


def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure at an altitude above mean sea level."""
    p_pa: float = ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt_m / ISA_T0_K) ** _ISA_EXP  # float ** float: Any to mypy
    return p_pa


def isa_altitude_m(pressure_pa: float) -> float:
    """The altitude above mean sea level at which the ISA has this pressure (inverse of the above)."""
    alt_m: float = ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_pa / ISA_P0_PA) ** (1.0 / _ISA_EXP))
    return alt_m


# --- rotations -----------------------------------------------------------------------------------


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Body->NED quaternion of the aerospace (yaw, then pitch, then roll) angles, radians."""
    cr, sr = cos(0.5 * roll), sin(0.5 * roll)
    cp, sp = cos(0.5 * pitch), sin(0.5 * pitch)
    cy, sy = cos(0.5 * yaw), sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of a body->NED quaternion; yaw in (-pi, pi], clockwise from north."""
    w, x, y, z = q
    s = 2.0 * (w * y - x * z)
    # Rounding can push |s| a hair past 1 at +-90 deg pitch, where asin would raise.
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return (
        atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
        asin(s),
        atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
    )


def qmul(a: tuple[float, float, float, float], b: tuple[float, float, float, float]
         ) -> tuple[float, float, float, float]:
    """The Hamilton product a (x) b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def ned_to_body(q: tuple[float, float, float, float], n: float, e: float, d: float) -> tuple[float, float, float]:
    """R^T v: a NED vector in the body frame, for q rotating body vectors into NED (w, x, y, z)."""
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z)) * n + 2.0 * (x * y + w * z) * e + 2.0 * (x * z - w * y) * d,
        2.0 * (x * y - w * z) * n + (1.0 - 2.0 * (x * x + z * z)) * e + 2.0 * (y * z + w * x) * d,
        2.0 * (x * z + w * y) * n + 2.0 * (y * z - w * x) * e + (1.0 - 2.0 * (x * x + y * y)) * d,
    )


# --- geodesy -------------------------------------------------------------------------------------


@mypyc_attr(serializable=True)
class GeoOrigin:
    """The geodetic point (lat deg, lon deg, alt m) where local NED is (0, 0, 0)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        if not (-90.0 < lat_deg < 90.0 and -180.0 <= lon_deg <= 180.0 and math.isfinite(alt_m)):
            raise ValueError(f"origin must be lat -90..90, lon -180..180 deg and a finite altitude, "
                             f"got ({lat_deg!r}, {lon_deg!r}, {alt_m!r})")
        self.lat_deg, self.lon_deg, self.alt_m = float(lat_deg), float(lon_deg), float(alt_m)
        self.lat_rad = math.radians(lat_deg)
        self.lon_rad = math.radians(lon_deg)
        k = math.sqrt(1.0 - WGS84_E2 * math.sin(self.lat_rad) ** 2)
        self.m_per_rad_lat = WGS84_A_M * (1.0 - WGS84_E2) / k**3 + self.alt_m  # meridian radius
        self.m_per_rad_lon = (WGS84_A_M / k + self.alt_m) * math.cos(self.lat_rad)  # prime vertical radius

    def to_global(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """Local NED metres -> (lat deg, lon deg, alt m)."""
        return (math.degrees(self.lat_rad + x_m / self.m_per_rad_lat),
                math.degrees(self.lon_rad + y_m / self.m_per_rad_lon),
                self.alt_m - z_m)

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m) -> local NED metres."""
        return ((math.radians(lat_deg) - self.lat_rad) * self.m_per_rad_lat,
                (math.radians(lon_deg) - self.lon_rad) * self.m_per_rad_lon,
                self.alt_m - alt_m)

    def to_global_int(self, x_m: float, y_m: float, z_m: float) -> tuple[int, int, int]:
        """Local NED metres -> (lat 1e7 deg, lon 1e7 deg, alt mm): the *_INT messages' encoding."""
        lat, lon, alt = self.to_global(x_m, y_m, z_m)
        return round(lat * 1e7), round(lon * 1e7), max(-_INT32_MAX, min(_INT32_MAX, round(alt * 1000.0)))

    def to_local_int(self, lat_e7: int, lon_e7: int, alt_mm: int) -> tuple[float, float, float]:
        return self.to_local(lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3)

    def down_m(self, alt_m: float) -> float:
        """An altitude AMSL (m) -> local NED z (m, down)."""
        return self.alt_m - alt_m
