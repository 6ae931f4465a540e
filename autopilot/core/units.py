"""The MAVLink wire's units, converted here and nowhere else (DESIGN.md, "Frames, units, names").

Inside, everything is SI in the local NED frame. MAVLink (the ground-station links and the HIL simulator link
alike) wants degrees, centidegrees, millimetres, cm/s and 1e7-degree integers; the geodesy that turns local NED
into latitude and longitude is ``autopilot.core.frames.GeoOrigin``.
"""

from __future__ import annotations

import math

from autopilot.core.frames import GRAVITY_M_S2

INT16_MAX = 32767
INT32_MAX = 2**31 - 1
UINT16_MAX = 65535


def down_from_height(height_m: float, ref_down_m: float) -> float:
    """A height above a reference at local z ``ref_down_m`` -> local NED z: GLOBAL_RELATIVE_ALT frames,
    whose reference is home."""
    return ref_down_m - height_m


# --- mission items (MISSION_ITEM_INT, MISSION_ITEM) ---
E7 = 1e7  # latitude and longitude in an int32 field: degrees x 1e7
LOCAL_E4 = 1e4  # local-frame x, y in an int32 field: metres x 1e4 (the mission protocol's rule)


def valid_lat_lon(lat_deg: float, lon_deg: float) -> bool:
    return -90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0  # False for NaN too


def int_field(value: float, scale: float) -> int:
    """A value for an int32 wire field (degrees x 1e7, metres x 1e4, or 1 for a raw parameter); NaN,
    which an integer cannot carry, goes out as 0 (the field's "not given")."""
    return 0 if math.isnan(value) else _clamp_int(value * scale, INT32_MAX)


def yaw_from_deg(degrees: float) -> float:
    """A mission yaw in degrees (any range; NaN: heading free) -> radians in [-pi, pi]."""
    return math.remainder(math.radians(degrees), 2.0 * math.pi) if math.isfinite(degrees) else degrees


def _clamp_int(value: float, limit: int) -> int:
    return max(-limit, min(limit, round(value)))


def mm(metres: float) -> int:
    return _clamp_int(metres * 1000.0, INT32_MAX)


def cm_s(m_s: float) -> int:
    """m/s -> cm/s in an int16 (GLOBAL_POSITION_INT's velocities)."""
    return _clamp_int(m_s * 100.0, INT16_MAX)


def cm_s_speed(m_s: float) -> int:
    """A speed (m/s, >= 0) -> cm/s in a uint16 whose UINT16_MAX means "unknown" (HIL_STATE_QUATERNION's
    airspeeds): clamped below it; NaN is 0."""
    return 0 if not math.isfinite(m_s) else min(UINT16_MAX - 1, max(0, round(m_s * 100.0)))


def milli_g(m_s2: float) -> int:
    """An acceleration (m/s²) -> mG in an int16 (HIL_STATE_QUATERNION, HIGHRES-style raw units); one g is
    ``frames.GRAVITY_M_S2``; NaN is 0."""
    return 0 if not math.isfinite(m_s2) else _clamp_int(m_s2 * 1000.0 / GRAVITY_M_S2, INT16_MAX)


def deg(rad: float) -> float:
    return math.degrees(rad)


def rad(degrees: float) -> float:
    return math.radians(degrees)


def heading_deg(yaw_rad: float) -> float:
    """Yaw (rad, any range) -> compass heading 0 <= h < 360 degrees."""
    h = math.degrees(yaw_rad) % 360.0
    return 0.0 if h >= 360.0 else h


def heading_cdeg(yaw_rad: float) -> int:
    """Yaw (rad) -> heading in centidegrees 0..35999; UINT16_MAX (unknown) for NaN."""
    if not math.isfinite(yaw_rad):
        return UINT16_MAX
    return round(heading_deg(yaw_rad) * 100.0) % 36000
