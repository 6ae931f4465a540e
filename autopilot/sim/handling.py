"""The person who handles the airframe on the ground, in the simulated world (``autopilot.core.handling``).

While the airframe is held, the truth the sensor models read is the simulator's, turned: the attitude is the
resting attitude turned by the held rotation (body axes), the specific force the resting one's NED vector seen in
the turned body (gravity in the rotated body frame), and the rates those of the turn. JSBSim itself stays on its
legs (a quadrotor model has no contact points on its sides); the flight stack cannot tell, since it only reads
sensors, and it is never armed meanwhile (placing is refused while armed, and arming lets go at once).

A placement is a few degrees off (``placement_error_deg`` sigma per axis, seeded), as a hand on a table places it;
a turn takes ``turn_s`` at a constant body rate, which the gyro reads and the rest detector sees as motion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.commands import OK, Result
from autopilot.core.frames import euler_from_quaternion, qmul, quaternion_from_euler
from autopilot.core.handling import SIDE_ATTITUDES_DEG
from autopilot.core.messages import CalibrationEvent, VehicleTruth
from autopilot.core.topics import T_CALIBRATION, T_STATUS

if TYPE_CHECKING:
    from autopilot.core.bus import Bus
    from autopilot.core.slots import Quaternion

IDENTITY: Quaternion = (1.0, 0.0, 0.0, 0.0)
Vec3 = tuple[float, float, float]
_STREAM_HANDLING = 7
REACTION_S = 0.5  # the auto person reads the prompt and reaches for the airframe


def _conj(q: Quaternion) -> Quaternion:
    return (q[0], -q[1], -q[2], -q[3])


def _rotate(q: Quaternion, v: Vec3) -> Vec3:
    """v rotated by q (body -> parent)."""
    w, x, y, z = qmul(qmul(q, (0.0, *v)), _conj(q))
    return (x, y, z)


def _log(q: Quaternion) -> Vec3:
    """Rotation vector (rad) of a unit quaternion, the short way round."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (0.0, 0.0, 0.0)
    angle = 2.0 * math.atan2(s, w)
    return (x / s * angle, y / s * angle, z / s * angle)


def _exp(v: Sequence[float]) -> Quaternion:
    angle = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if angle < 1e-12:
        return IDENTITY
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), v[0] * s, v[1] * s, v[2] * s)


@mypyc_attr(serializable=True)
class Handling:
    """``AirframeHandler`` for SIL; ``apply(truth)`` is the truth as held (the truth itself when not held)."""

    def __init__(self, bus: Bus, seed: int = 0, placement_error_deg: float = 2.0) -> None:
        self.bus = bus
        self.placement_error_deg = placement_error_deg
        self._rng = np.random.default_rng([seed, _STREAM_HANDLING])
        self._held = IDENTITY  # rotation from resting, body axes
        self._from = IDENTITY
        self._to = IDENTITY
        self._turn_start_s = 0.0
        self._turn_s = 0.0
        self._rate: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._active = False  # held, or turning back to rest
        self._now_s = 0.0
        self.auto = False
        self._auto_next: tuple[float, str] | None = None  # (when, side, "release" or "spin")
        self._spin: tuple[float, float, float] | None = None  # (start s, rate rad/s, duration s) about the vertical
        self._unsubscribe = bus.subscribe(T_CALIBRATION, self._on_calibration)

    # --- AirframeHandler ---
    def place(self, roll_deg: float, pitch_deg: float, turn_s: float = 1.5) -> Result:
        if not (math.isfinite(roll_deg) and math.isfinite(pitch_deg) and math.isfinite(turn_s) and turn_s >= 0.0):
            return Result(False, "place: roll, pitch and turn time must be numbers (turn time >= 0)")
        if self._armed():
            return Result(False, "place: the vehicle is armed", temporary=True)
        err = self._rng.standard_normal(3) * math.radians(self.placement_error_deg)
        target = qmul(quaternion_from_euler(math.radians(roll_deg), math.radians(pitch_deg), 0.0),
                      _exp(tuple(float(e) for e in err)))
        self._turn(target, turn_s)
        return OK

    def place_side(self, side: str, turn_s: float = 1.5) -> Result:
        if side not in SIDE_ATTITUDES_DEG:
            return Result(False, f"place: no side {side!r} (one of {', '.join(SIDE_ATTITUDES_DEG)})")
        return self.place(*SIDE_ATTITUDES_DEG[side], turn_s)

    def release(self, turn_s: float = 1.5) -> Result:
        if not (math.isfinite(turn_s) and turn_s >= 0.0):
            return Result(False, "release: the turn time must be a number >= 0")
        if self._active:
            self._turn(IDENTITY, turn_s)
        return OK

    def spin(self, turns: float = 1.0, duration_s: float = 4.0) -> Result:
        """Turn the held airframe ``turns`` full circles about the vertical over ``duration_s`` (the magnetometer
        calibration's "rotate around the detected orientation")."""
        if not (math.isfinite(turns) and math.isfinite(duration_s) and duration_s > 0.0):
            return Result(False, "spin: turns and a positive duration must be numbers")
        if self._armed():
            return Result(False, "spin: the vehicle is armed", temporary=True)
        self._spin = (self._now_s, 2.0 * math.pi * turns / duration_s, duration_s)
        self._active = True
        return OK

    def set_auto(self, on: bool) -> Result:
        self.auto = bool(on)
        self._auto_next = None
        return OK

    @property
    def held(self) -> bool:
        return self._active

    # --- the world ---
    def _armed(self) -> bool:
        status = self.bus.latest(T_STATUS)
        return bool(status is not None and status.armed)

    def _turn(self, target: Quaternion, turn_s: float) -> None:
        start = self._current(self._now_s)
        self._from, self._to = start, target
        self._turn_start_s = self._now_s
        self._turn_s = turn_s
        rel = _log(qmul(_conj(start), target))
        self._rate = tuple(r / turn_s for r in rel) if turn_s > 0.0 else (0.0, 0.0, 0.0)
        self._active = True

    def _current(self, t: float) -> Quaternion:
        if not self._active:
            return IDENTITY
        if self._turn_s <= 0.0 or t >= self._turn_start_s + self._turn_s:
            return self._to
        k = (t - self._turn_start_s) / self._turn_s
        rel = _log(qmul(_conj(self._from), self._to))
        return qmul(self._from, _exp(tuple(k * r for r in rel)))

    def _on_calibration(self, event: CalibrationEvent) -> None:
        if not self.auto:
            return
        if event.kind == "pending" and event.sides:
            self._auto_next = (event.timestamp_s + REACTION_S, event.sides[0])
        elif event.kind == "rotate":
            self._auto_next = (event.timestamp_s + REACTION_S, "spin")
        elif event.kind == "started" and event.sensor == "level":
            self._auto_next = (event.timestamp_s + 0.0, "release")
        elif event.kind in ("done", "failed", "cancelled"):
            self._auto_next = (event.timestamp_s + REACTION_S, "release")

    def apply(self, truth: VehicleTruth) -> VehicleTruth:
        t = truth.timestamp_s
        self._now_s = t
        if self._auto_next is not None and t >= self._auto_next[0]:
            what = self._auto_next[1]
            self._auto_next = None
            if what == "release":
                self.release()
            elif what == "spin":
                self.spin()
            else:
                self.place_side(what)
        if not self._active:
            return truth
        if self._armed():
            self._active = False  # arming: the hands let go at once
            return truth
        turning = self._turn_s > 0.0 and t < self._turn_start_s + self._turn_s
        held = self._current(t)
        spin_rate, q_spin = 0.0, IDENTITY
        if self._spin is not None:
            start, spin, duration = self._spin
            if t >= start + duration:
                self._spin = None  # a whole number of turns: where it started
            else:
                spin_rate = spin
                q_spin = _exp((0.0, 0.0, spin * (t - start)))  # about the world's down axis
        if not turning and held == IDENTITY and self._spin is None:
            self._active = False  # back on its legs
            return truth
        q_rest = (truth.qw, truth.qx, truth.qy, truth.qz)
        q = qmul(q_spin, qmul(q_rest, held))
        n = math.sqrt(sum(c * c for c in q))
        q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        # The resting specific force in NED (gravity's reaction, the legs' jitter), seen in the turned body.
        f_ned = _rotate(q_rest, (truth.ax_m_s2, truth.ay_m_s2, truth.az_m_s2))
        fx, fy, fz = _rotate(_conj(q), f_ned)
        w_rest = _rotate(_conj(held), (truth.p_rad_s, truth.q_rad_s, truth.r_rad_s))
        rate = self._rate if turning else (0.0, 0.0, 0.0)
        if spin_rate:
            sx, sy, sz = _rotate(_conj(q), (0.0, 0.0, spin_rate))
            rate = (rate[0] + sx, rate[1] + sy, rate[2] + sz)
        roll, pitch, yaw = euler_from_quaternion(q)
        return truth._replace(qw=q[0], qx=q[1], qy=q[2], qz=q[3], roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
                              p_rad_s=w_rest[0] + rate[0], q_rad_s=w_rest[1] + rate[1], r_rad_s=w_rest[2] + rate[2],
                              ax_m_s2=fx, ay_m_s2=fy, az_m_s2=fz)

    def close(self) -> None:
        self._unsubscribe()
