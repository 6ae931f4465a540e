"""Figures of merit for the experiments, over sampled time series.

Every function takes numpy-compatible arrays: ``t`` in seconds (increasing), ``value`` the measured
quantity (truth or estimate) and ``setpoint`` the command, both in the same unit (rad, rad/s, m).
Results are in that unit, in seconds, or in percent, as each docstring says.

Step metrics (``overshoot``, ``rise_time``, ``settling_time``) look at one step: the step happens at
the first sample where the setpoint differs from its first value, ``initial`` is the setpoint before
it and ``final`` the setpoint's last value in the window. Give ``window=(t_start, t_end)`` to cut one
step out of a longer run. All are sign aware: a step down is measured as a step up mirrored.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

# Setpoint changes smaller than this (relative to the largest setpoint magnitude) are not steps.
_STEP_TOL = 1e-9


def _cut(t, *series, window: tuple[float, float] | None = None):
    t = np.asarray(t, dtype=float)
    arrays = [np.broadcast_to(np.asarray(s, dtype=float), t.shape) for s in series]
    if t.ndim != 1 or t.size == 0:
        raise ValueError("t must be a non-empty 1-D array")
    if window is not None:
        keep = (t >= window[0]) & (t <= window[1])
        if not keep.any():
            raise ValueError(f"no samples in window {window}")
        t = t[keep]
        arrays = [a[keep] for a in arrays]
    return (t, *arrays)


class Step(NamedTuple):
    t_step_s: float
    initial: float
    final: float

    @property
    def size(self) -> float:
        return self.final - self.initial


def find_step(t, setpoint, window: tuple[float, float] | None = None) -> Step:
    """The step in ``setpoint``: when it happens (s), the value before it and the value at the end."""
    t, sp = _cut(t, setpoint, window=window)
    tol = _STEP_TOL * max(1.0, float(np.max(np.abs(sp))))
    changed = np.nonzero(np.abs(sp - sp[0]) > tol)[0]
    if changed.size == 0 or abs(sp[-1] - sp[0]) <= tol:
        raise ValueError("the setpoint has no step in this window")
    return Step(float(t[changed[0]]), float(sp[0]), float(sp[-1]))


def _after_step(t, value, setpoint, window):
    t, value, setpoint = _cut(t, value, setpoint, window=window)
    step = find_step(t, setpoint)
    after = t >= step.t_step_s
    # Mirror a step down so that every step is "up" from here on.
    sign = 1.0 if step.size > 0 else -1.0
    return t[after], sign * (value[after] - step.initial), abs(step.size), step


def steady_state_error(t, value, setpoint, segment: tuple[float, float], window_s: float = 5.0) -> float:
    """The largest |value - setpoint| over the last ``window_s`` seconds of ``segment`` = (t_start, t_end).

    Unit: that of ``value``. The segment is a hold (the setpoint constant or nearly so); the window is
    cut to the segment if the segment is shorter.
    """
    t_start, t_end = segment
    t, value, setpoint = _cut(t, value, setpoint, window=(max(t_start, t_end - window_s), t_end))
    return float(np.max(np.abs(value - setpoint)))


def overshoot(t, value, setpoint, window: tuple[float, float] | None = None) -> float:
    """How far the response goes beyond the final setpoint after the step, in percent of the step size.

    Sign aware: for a step down it is how far the response dips below the final setpoint. 0 if it
    never goes beyond.
    """
    _, rel, size, _ = _after_step(t, value, setpoint, window)
    return float(max(0.0, np.max(rel) - size) / size * 100.0)


def _first_crossing(t, rel, level: float) -> float:
    """First time ``rel`` reaches ``level``, interpolated linearly between samples; NaN if never."""
    above = np.nonzero(rel >= level)[0]
    if above.size == 0:
        return float("nan")
    i = above[0]
    if i == 0:
        return float(t[0])
    t0, t1, r0, r1 = t[i - 1], t[i], rel[i - 1], rel[i]
    return float(t0 + (level - r0) / (r1 - r0) * (t1 - t0))


def rise_time(t, value, setpoint, window: tuple[float, float] | None = None, lo: float = 0.1, hi: float = 0.9) -> float:
    """Seconds from first reaching ``lo`` of the step to first reaching ``hi`` of it (10 % -> 90 %).

    Fractions are of the commanded step, measured from the setpoint before the step. A first-order
    response gives tau * ln(9) = 2.2 tau. NaN if the response never reaches ``hi``.
    """
    t, rel, size, _ = _after_step(t, value, setpoint, window)
    return _first_crossing(t, rel, hi * size) - _first_crossing(t, rel, lo * size)


def settling_time(
    t,
    value,
    setpoint,
    window: tuple[float, float] | None = None,
    band_frac: float = 0.05,
    band_abs: float = 0.0,
) -> float:
    """Seconds from the step until |value - final| stays within the band for good.

    The band is the larger of ``band_frac`` of the step size (5 % by default) and ``band_abs`` (in the
    value's unit): the absolute band keeps a tiny step from demanding more than the sensor can tell.
    It is the time of the first sample after the last one outside the band; 0 if never outside; NaN if
    the last sample is still outside (not settled within the window).
    """
    t, rel, size, step = _after_step(t, value, setpoint, window)
    band = max(band_frac * size, band_abs)
    outside = np.nonzero(np.abs(rel - size) > band)[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == t.size - 1:
        return float("nan")
    return float(t[last + 1] - step.t_step_s)


class CrossTrack(NamedTuple):
    max_m: float
    rms_m: float


def _distances_to_polyline(xy: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    a = vertices[:-1]  # (S, 2) leg starts
    b = vertices[1:]
    ab = b - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    safe = np.where(len2 > 0.0, len2, 1.0)
    ap = xy[:, None, :] - a[None, :, :]  # (N, S, 2)
    f = np.clip(np.einsum("nsj,sj->ns", ap, ab) / safe, 0.0, 1.0)
    f = np.where(len2 > 0.0, f, 0.0)
    nearest = a[None, :, :] + f[..., None] * ab[None, :, :]
    return np.min(np.linalg.norm(xy[:, None, :] - nearest, axis=2), axis=1)


def cross_track_error(x, y, waypoints_xy: Sequence[Sequence[float]], start_xy: Sequence[float]) -> CrossTrack:
    """Largest and RMS horizontal distance (m) of the track (x, y) from the path.

    The path is the polyline start -> waypoint 1 -> ... -> last waypoint; each sample's error is its
    distance to the nearest point of any leg. Slice the track to the flight (take-off to arrival) first.
    """
    xy = np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)])
    vertices = np.vstack([np.asarray(start_xy, dtype=float)[None, :2], np.asarray(waypoints_xy, dtype=float)[:, :2]])
    if xy.shape[0] == 0:
        raise ValueError("empty track")
    d = _distances_to_polyline(xy, vertices)
    return CrossTrack(float(np.max(d)), float(np.sqrt(np.mean(d * d))))


def all_points_passed(track, points, radius_m: float, in_order: bool = True) -> bool:
    """Whether the track (N x d array, m) comes within ``radius_m`` of every point (M x d), in order.

    ``in_order``: each point must be passed at or after the sample where the previous one was.
    """
    track = np.atleast_2d(np.asarray(track, dtype=float))
    points = np.atleast_2d(np.asarray(points, dtype=float))
    start = 0
    for p in points:
        close = np.nonzero(np.linalg.norm(track[start:, : p.size] - p, axis=1) <= radius_m)[0]
        if close.size == 0:
            return False
        if in_order:
            start += int(close[0])
    return True
