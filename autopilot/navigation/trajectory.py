"""The paper's trajectory algorithm: densify the line to the next waypoint and fly it point by point.

The paper (section "Trajectory", Fig. 3): from the current position to the next target a straight line
is drawn and split into points at a set interval (``TRJ_STEP_M``); the vehicle flies through them in
position hold; a point counts as passed when the vehicle is within the acceptance radius
(``NAV_ACC_RAD``) of it; after the last point it holds that position.

Here the first segment starts at the vehicle's position when ``start`` is called and every later one at
the previous waypoint, so the path is the polyline of the legs. Points lie every ``step_m`` metres from
the segment's start and the last one is the waypoint itself; they are computed one at a time, never
stored, so a 10 km leg costs no memory.

Our additions to the paper, each because the plain algorithm misbehaves without it:
- A point is also passed when the vehicle's projection on the segment has gone beyond it. With the
  radius test alone a gust that pushes the vehicle past a point makes it turn back and circle for it.
  Waypoints themselves (the segment's last point) need the radius: "reached" must mean reached.
- A velocity feed-forward along the segment at the cruise speed, so the vehicle does not stop and go
  at each point. It tapers as v = min(speed, sqrt(v_end^2 + 2 * decel * d)), d the distance left
  along the segment, so the vehicle arrives at ``v_end`` instead of overshooting: 0 at the last
  waypoint and at waypoints with a hold time, speed * cos(turn angle) at a corner (0 for 90 degrees
  or sharper), and never more than a stop within the next leg allows.
- When the target is a point the vehicle must stop at (the last waypoint, a waypoint it holds at)
  the velocity is NaN: plain position hold, as the paper's vehicle does at every point.
- Per-waypoint acceptance radius, hold time, heading and speed; cruise speed changes mid-flight.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from typing import Final, NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.messages import NAN, TrajectorySetpoint, make

# Floating slack when comparing distances to multiples of the step: 3 * 0.1 is 0.30000000000000004.
_EPS: Final = 1e-9


class Waypoint(NamedTuple):
    """A target in local NED (metres, z down) and how to treat it. NaN fields take the defaults."""

    x_m: float
    y_m: float
    z_m: float
    accept_radius_m: float = NAN  # NaN: the trajectory's radius
    hold_time_s: float = 0.0  # time to hold here once reached before going on; inf: forever
    yaw_rad: float = NAN  # heading while flying to and holding here; NaN: the caller decides
    speed_m_s: float = NAN  # speed on the segment that ends here; NaN: the cruise speed


def point_count(length_m: float, step_m: float) -> int:
    """Number of points a segment of ``length_m`` is split into: one per step, the last at the end."""
    return max(1, math.ceil(length_m / step_m - _EPS))


def segment_points(start: Sequence[float], end: Sequence[float], step_m: float) -> Iterator[tuple[float, float, float]]:
    """The densified points of one segment, lazily: every ``step_m`` metres from ``start``, then ``end``.

    ``start`` itself is not a point (the vehicle is there); ``end`` always is.
    """
    ax, ay, az = start
    bx, by, bz = end
    dx, dy, dz = bx - ax, by - ay, bz - az
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    n = point_count(length, step_m)
    for k in range(1, n):
        f = k * step_m / length
        yield (ax + dx * f, ay + dy * f, az + dz * f)
    yield (float(bx), float(by), float(bz))


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


def _as_waypoint(i: int, wp: Waypoint | Sequence[float]) -> Waypoint:
    wp = wp if isinstance(wp, Waypoint) else Waypoint(*wp)
    for name in ("x_m", "y_m", "z_m"):
        if not math.isfinite(getattr(wp, name)):
            raise ValueError(f"waypoint {i}: {name} must be finite, got {getattr(wp, name)!r}")
    if not (math.isnan(wp.accept_radius_m) or (math.isfinite(wp.accept_radius_m) and wp.accept_radius_m > 0.0)):
        raise ValueError(f"waypoint {i}: accept_radius_m must be positive (or NaN), got {wp.accept_radius_m!r}")
    if not wp.hold_time_s >= 0.0:
        raise ValueError(f"waypoint {i}: hold_time_s must be >= 0 (inf allowed), got {wp.hold_time_s!r}")
    if math.isinf(wp.yaw_rad):
        raise ValueError(f"waypoint {i}: yaw_rad must be finite or NaN, got {wp.yaw_rad!r}")
    if not (math.isnan(wp.speed_m_s) or (math.isfinite(wp.speed_m_s) and wp.speed_m_s > 0.0)):
        raise ValueError(f"waypoint {i}: speed_m_s must be positive (or NaN), got {wp.speed_m_s!r}")
    return wp


@mypyc_attr(serializable=True)
class Trajectory:
    """Densify-and-pass trajectory follower; ``update`` gives the position controller its setpoint.

    ``step_m``: point interval (TRJ_STEP_M); ``accept_radius_m``: pass radius (NAV_ACC_RAD);
    ``cruise_speed_m_s``: feed-forward speed (MPC_XY_CRUISE); ``decel_m_s2``: the deceleration the
    speed taper assumes before a stop.

    Read after each ``update``: ``waypoint_index`` (the waypoint targeted), ``reached`` (indices of the
    waypoints reached in that update, each reported once), ``holding``, ``finished``, ``target``.
    """

    _n: int  # points in the segment, set in reset(): declared for mypy (configure() uses them first in the file)
    _k: int

    def __init__(self, step_m: float, accept_radius_m: float, cruise_speed_m_s: float, decel_m_s2: float = 1.0) -> None:
        self.step_m = _check_positive("step_m", step_m)
        self.accept_radius_m = _check_positive("accept_radius_m", accept_radius_m)
        self.cruise_speed_m_s = _check_positive("cruise_speed_m_s", cruise_speed_m_s)
        self.decel_m_s2 = _check_positive("decel_m_s2", decel_m_s2)
        self.reset()

    def set_config(
        self,
        step_m: float | None = None,
        accept_radius_m: float | None = None,
        cruise_speed_m_s: float | None = None,
        decel_m_s2: float | None = None,
    ) -> None:
        """Change any of the settings, mid-flight too; ``None`` leaves one as it is."""
        # Validate everything before changing anything, so a refused call changes nothing.
        new_step = self.step_m if step_m is None else _check_positive("step_m", step_m)
        new_radius = self.accept_radius_m
        if accept_radius_m is not None:
            new_radius = _check_positive("accept_radius_m", accept_radius_m)
        new_speed = self.cruise_speed_m_s
        if cruise_speed_m_s is not None:
            new_speed = _check_positive("cruise_speed_m_s", cruise_speed_m_s)
        new_decel = self.decel_m_s2 if decel_m_s2 is None else _check_positive("decel_m_s2", decel_m_s2)
        if new_step != self.step_m and self._wps:
            # Keep the points already passed passed: the next target is the first new point beyond them.
            passed_m = (self._k - 1) * self.step_m
            self._n = point_count(self._len, new_step)
            self._k = min(self._n, math.floor(passed_m / new_step + _EPS) + 1)
        self.step_m, self.accept_radius_m = new_step, new_radius
        self.cruise_speed_m_s, self.decel_m_s2 = new_speed, new_decel

    def set_cruise_speed(self, cruise_speed_m_s: float) -> None:
        self.set_config(cruise_speed_m_s=cruise_speed_m_s)

    def reset(self) -> None:
        """Forget the waypoints; ``update`` refuses until the next ``start``."""
        self._wps: tuple[Waypoint, ...] = ()
        self.waypoint_index = 0
        self.reached: tuple[int, ...] = ()
        self.holding = False
        self.finished = False
        self._hold_until_s = NAN
        self._a = (0.0, 0.0, 0.0)  # segment start
        self._b = (0.0, 0.0, 0.0)  # segment end: the waypoint
        self._u = (0.0, 0.0, 0.0)  # unit direction; zero for a zero-length segment
        self._len = 0.0
        self._n = 1  # points in this segment
        self._k = 1  # the targeted point, 1.._n; _n is the waypoint
        self._cos_next = 0.0  # cosine of the turn at this segment's waypoint
        self._len_next = 0.0

    @property
    def waypoints(self) -> tuple[Waypoint, ...]:
        return self._wps

    @property
    def point_index(self) -> int:
        """The targeted point within the current segment, 1-based; equal to ``point_count`` at the waypoint."""
        return self._k

    @property
    def point_count(self) -> int:
        return self._n

    @property
    def target(self) -> tuple[float, float, float]:
        """The point the vehicle is being sent to now (NED, m)."""
        return self._point(self._k)

    def start(self, waypoints: Iterable[Waypoint | Sequence[float]], position: Sequence[float]) -> None:
        """Fly ``waypoints`` (``Waypoint`` or NED (x, y, z) tuples) from ``position`` (NED, m)."""
        wps = tuple(_as_waypoint(i, wp) for i, wp in enumerate(waypoints))
        if not wps:
            raise ValueError("a trajectory needs at least one waypoint")
        px, py, pz = (float(v) for v in position)
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            raise ValueError(f"start position must be finite, got {tuple(position)!r}")
        self.reset()
        self._wps = wps
        self._begin_segment(0, (px, py, pz))

    def update(self, position: Sequence[float], now_s: float) -> TrajectorySetpoint:
        """Advance past whatever the vehicle at ``position`` (NED, m) has passed; the setpoint for now."""
        if not self._wps:
            raise RuntimeError("Trajectory.update before start()")
        px, py, pz = position
        reached: list[int] = []
        # A NaN position or time earns no progress: comparisons with NaN are false, so be explicit.
        if math.isfinite(px) and math.isfinite(py) and math.isfinite(pz) and math.isfinite(now_s):
            while not self.finished and self._advance(px, py, pz, now_s, reached):
                pass
        self.reached = tuple(reached)
        return self._setpoint(px, py, pz, now_s)

    # --- internals ---------------------------------------------------------------------------------

    def _begin_segment(self, i: int, start: tuple[float, float, float]) -> None:
        wp = self._wps[i]
        self.waypoint_index = i
        self._a = start
        self._b = (wp.x_m, wp.y_m, wp.z_m)
        self._u, self._len = _direction(start, self._b)
        self._n = point_count(self._len, self.step_m)
        self._k = 1
        if i + 1 < len(self._wps):
            nxt = self._wps[i + 1]
            u_next, self._len_next = _direction(self._b, (nxt.x_m, nxt.y_m, nxt.z_m))
            self._cos_next = self._u[0] * u_next[0] + self._u[1] * u_next[1] + self._u[2] * u_next[2]
        else:
            self._cos_next, self._len_next = 0.0, 0.0

    def _point(self, k: int) -> tuple[float, float, float]:
        if k >= self._n:
            return self._b
        s = k * self.step_m
        ax, ay, az = self._a
        ux, uy, uz = self._u
        return (ax + ux * s, ay + uy * s, az + uz * s)

    def _along(self, px: float, py: float, pz: float) -> float:
        ax, ay, az = self._a
        ux, uy, uz = self._u
        return (px - ax) * ux + (py - ay) * uy + (pz - az) * uz

    def _advance(self, px: float, py: float, pz: float, now_s: float, reached: list[int]) -> bool:
        """One step of progress if the vehicle has earned it; False when there is none to make."""
        wp = self._wps[self.waypoint_index]
        if self.holding:
            if now_s < self._hold_until_s:
                return False
            self.holding = False
            self._next_waypoint()
            return True
        tx, ty, tz = self._point(self._k)
        # math.pow, not ** 2: the same C pow() (x * x can differ in the last bit), and compiled a native call
        # where float ** int is a generic one.
        dist = math.sqrt(math.pow(px - tx, 2.0) + math.pow(py - ty, 2.0) + math.pow(pz - tz, 2.0))
        if self._k < self._n:
            along = self._along(px, py, pz)
            if along >= self._k * self.step_m - _EPS:
                # Jump straight to the first point ahead of the vehicle, but never past the waypoint.
                self._k = min(self._n, max(self._k + 1, math.floor(along / self.step_m + _EPS) + 1))
                return True
            if dist <= self.accept_radius_m:
                self._k += 1
                return True
            return False
        radius = wp.accept_radius_m if wp.accept_radius_m == wp.accept_radius_m else self.accept_radius_m
        if dist > radius:
            return False
        reached.append(self.waypoint_index)
        if wp.hold_time_s > 0.0:
            self.holding = True
            self._hold_until_s = now_s + wp.hold_time_s
        else:
            self._next_waypoint()
        return True

    def _next_waypoint(self) -> None:
        i = self.waypoint_index
        if i + 1 >= len(self._wps):
            self.finished = True
            return
        self._begin_segment(i + 1, self._b)

    def _segment_speed(self, i: int) -> float:
        s = self._wps[i].speed_m_s
        return s if s == s else self.cruise_speed_m_s

    def _end_speed(self) -> float:
        """The speed the vehicle may still have at this segment's waypoint."""
        i = self.waypoint_index
        if i + 1 >= len(self._wps) or self._wps[i].hold_time_s > 0.0 or self._cos_next <= 0.0:
            return 0.0
        corner = min(self._segment_speed(i), self._segment_speed(i + 1)) * self._cos_next
        # Conservative: as if the next leg ended in a stop, which is the worst it can do.
        return min(corner, math.sqrt(2.0 * self.decel_m_s2 * self._len_next))

    def _setpoint(self, px: float, py: float, pz: float, now_s: float) -> TrajectorySetpoint:
        wp = self._wps[self.waypoint_index]
        tx, ty, tz = self._b if self.finished else self._point(self._k)
        stops_here = self.waypoint_index + 1 >= len(self._wps) or wp.hold_time_s > 0.0
        if self.finished or self.holding or (self._k >= self._n and stops_here):
            # make(): every tick of a mission builds one (a NamedTuple's own __new__ is a Python frame).
            return make(TrajectorySetpoint, (now_s, tx, ty, tz, NAN, NAN, NAN, wp.yaw_rad, NAN, NAN))
        along = self._along(px, py, pz)
        if not math.isfinite(along):
            along = (self._k - 1) * self.step_m
        if self._k >= self._n and along > self._len:
            # Past the waypoint's plane, yet not within its radius (a corner flown wide): a feed-forward on along
            # the leg would hold the vehicle where it balances the position loop's pull back (v / MPC_XY_P
            # beyond the waypoint: 4 m at 2.3 m/s), never reaching it, and the mission would stop there.
            return make(TrajectorySetpoint, (now_s, tx, ty, tz, 0.0, 0.0, 0.0, wp.yaw_rad, NAN, NAN))
        remaining = self._len - min(self._len, max(0.0, along))
        v_end = self._end_speed()
        taper = math.sqrt(v_end * v_end + 2.0 * self.decel_m_s2 * remaining)
        speed = min(self._segment_speed(self.waypoint_index), taper)
        ux, uy, uz = self._u
        return make(TrajectorySetpoint, (now_s, tx, ty, tz, ux * speed, uy * speed, uz * speed, wp.yaw_rad, NAN, NAN))


def _direction(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[tuple[float, float, float], float]:
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length < _EPS:
        return (0.0, 0.0, 0.0), 0.0
    return (dx / length, dy / length, dz / length), length
