"""Vector rotation by the attitude quaternion, written out in plain floats (it runs in the loop)."""

from __future__ import annotations


def ned_to_body(q: tuple[float, float, float, float], n: float, e: float, d: float) -> tuple[float, float, float]:
    """R^T v: a NED vector in the body frame, for q rotating body vectors into NED (w, x, y, z)."""
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z)) * n + 2.0 * (x * y + w * z) * e + 2.0 * (x * z - w * y) * d,
        2.0 * (x * y - w * z) * n + (1.0 - 2.0 * (x * x + z * z)) * e + 2.0 * (y * z + w * x) * d,
        2.0 * (x * z + w * y) * n + 2.0 * (y * z - w * x) * e + (1.0 - 2.0 * (x * x + y * y)) * d,
    )
