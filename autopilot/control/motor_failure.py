"""Motor failure detection from what the flight stack itself can measure: the trim the rate loop must hold.

PX4's failure detector finds a failed motor from ESC telemetry (FD_ACT_EN: too little current for the throttle
asked). Our ESCs report nothing, so the clue is the rate loop's own: a healthy quad needs only a small constant
roll/pitch torque (a CG a few millimetres off, a bent arm), which the rate PIDs' integrals hold. A motor that is
off, stuck, slow or has lost part of its propeller leaves a torque the other three must cancel for as long as it
lasts: the integrals grow to it and stay there. So: the roll/pitch integral, as a torque vector (the mixer's
normalised units), longer than ``trim_max`` for ``trigger_s`` while in the air is a motor failure.

Measured (lockstep SIL, the paper's square, seeds 0-3, mocap and GPS, and MAVSDK's velocity example with its
180 deg heading steps): healthy flights hold at most 0.084 above 0.5 m; a motor stuck or at 80 % speed
reaches 0.15-0.28 within 1-3 s; at 75 % thrust 0.09-0.14 (it flies on, as it may). Near the ground (below
``min_height_m``) a leg touching first twists the vehicle and the integral winds against the ground: not judged.

Which motor: the integral points at the torque the failed motor no longer gives, so the motor whose
(roll, pitch) mixing signs are best aligned with it is the suspect (a motor stuck high is the opposite one of
the same spin; the descent after a detection does not depend on which, see ``Mixer.yaw_enabled``).
"""

from __future__ import annotations

import math

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.control.reduced_attitude import ACCEL_PER_TORQUE, SIGNS


@mypyc_attr(serializable=True)
class MotorFailureDetector:
    def __init__(self, trim_max: float = 0.12, trigger_s: float = 0.3, min_height_m: float = 0.5) -> None:
        self.configure(trim_max, trigger_s, min_height_m)
        self.reset()

    def configure(self, trim_max: float, trigger_s: float, min_height_m: float = 0.5) -> None:
        if not (trim_max > 0.0 and trigger_s > 0.0 and min_height_m >= 0.0):
            raise ValueError("trim_max and trigger_s must be positive, min_height_m not negative")
        self.trim_max, self.trigger_s, self.min_height_m = float(trim_max), float(trigger_s), float(min_height_m)

    def reset(self) -> None:
        """A new flight (on disarming): nothing has failed."""
        self.failed = -1  # the suspect motor, the paper's order 0..3 (-1: none)
        self.trim = 0.0  # the last roll/pitch integral judged (for logs)
        self._since_s = math.nan

    def update(self, now_s: float, roll_i: float, pitch_i: float, in_air: bool, height_m: float) -> int:
        """The rate PIDs' roll and pitch integrals this tick; returns the motor (0..3) newly judged failed, else -1.

        Once judged, the failure stays (a motor that failed once is not trusted again in this flight)."""
        if self.failed >= 0:
            return -1
        trim = math.hypot(roll_i, pitch_i)
        self.trim = trim
        judged = in_air and height_m >= self.min_height_m  # False for a NaN height: no altitude, no judgement
        if not (judged and trim > self.trim_max):
            self._since_s = math.nan
            return -1
        if math.isnan(self._since_s):
            self._since_s = now_s
        if now_s - self._since_s < self.trigger_s:
            return -1
        self.failed = max(range(4), key=lambda i: SIGNS[i][0] * roll_i + SIGNS[i][1] * pitch_i)
        return self.failed


@mypyc_attr(serializable=True)
class MotorOffDetector:
    """A motor that gives nothing (OFF: an ESC out, a propeller gone) found within tens of milliseconds, from the
    angular acceleration the motors' commands do not explain.

    The trim detector above is too slow for it (and never fires: the rate integrals saturate under its threshold
    while the vehicle falls at 6 m/s^2 from the hover and hits the ground in under a second). Every motor's loss is a
    known torque pattern: its thrust fraction t times its (roll, pitch) mixing signs, taken away. So each tick: the
    roll and pitch acceleration the commands sent should make (each motor's thrust from its command, through a
    first-order lag standing for the rotor's spin-up, times ``accel_per_torque``), against the one the gyro
    measures; the difference, low-passed, projected on each motor's signs, is that motor's missing thrust fraction.

    A motor is off when, for ``trigger_s`` in the air, its missing fraction is above ``min_missing`` and above
    ``fraction`` of what it was asked, no more than ``max_left`` is left to it (asked less missing), and the vehicle
    is short of thrust. The roll and pitch residual cannot tell a motor giving nothing from its diagonal opposite
    (the same spin) stuck giving too much: both leave the same torque. What is left tells them apart where the rate
    loop asks the opposite much more (stuck at 0.6, asked 0.2: the opposite looks 0.4 short but is asked ~0.9); where
    it has pulled every command down under a motor stuck high, the accelerometer does: a motor off leaves the body-z
    specific force weaker than the commands make (``thrust_accel`` m/s^2 per unit of thrust fraction summed over the
    four: g / (4 MPC_THR_HOVER)), a motor stuck high stronger. Without those two, the fault campaign's motor STUCK
    rows were judged "off" 0.13-1.7 s after the failure and the wrong motor cut (touchdowns at 6-8 m/s).

    Measured (lockstep SIL, motion capture): healthy flights of the paper's square (seeds 0-1) miss at most 0.24 on
    any motor; a motor off in a hover is judged 28-32 ms after it stops (the rotor spins down over ~25 ms, the IMU
    and the filter add a tick or two); a motor at 80 % speed (SLOW) misses 0.36, at 75 % thrust (WRONG) 0.15, stuck
    0.13 in a hover: left to the trim detector, which gives up yaw without cutting a motor (a stuck one cannot be
    cut). Each millisecond counts: what the failed motor's opposite turned the vehicle by before the detection
    cannot be turned back (control/reduced_attitude.py). PX4's FD_ACT_EN compares ESC current against the throttle
    asked; our ESCs report nothing, and the gyro sees the loss about as fast as the current would.

    The residual is judged as it stands and as a step from its own slow mean (``baseline_s``), each motor's missing
    fraction the smaller of the two: an airframe's steady torque (a CG off the centre, a bent arm) is an unexplained
    acceleration too, held for the whole flight. Judged as it stood, a CG 4 cm off read 0.54 missing on a healthy
    vehicle, was judged "motor off" and flipped (the square, seed 0, measured); judged as a step alone, a motor stuck
    on the mission leg was judged "off" when the rate loop's command to it jumped (the campaign, seed 0). A motor off
    is both, judged within ``trigger_s`` of its 15-25 ms spin-down while the mean has followed a tenth of the step.
    """

    def __init__(self, accel_per_torque: float = ACCEL_PER_TORQUE, fraction: float = 0.5, min_missing: float = 0.4,
                 trigger_s: float = 0.004, lag_s: float = 0.015, filter_s: float = 0.004,
                 min_height_m: float = 0.3, max_left: float = 0.25, thrust_accel: float = 4.0,
                 baseline_s: float = 0.3) -> None:
        if not (accel_per_torque > 0.0 and 0.0 < fraction <= 1.0 and min_missing > 0.0 and trigger_s >= 0.0
                and lag_s >= 0.0 and filter_s >= 0.0 and baseline_s > 0.0):
            raise ValueError("MotorOffDetector: accel_per_torque, fraction, min_missing, baseline_s positive; "
                             "times not negative")
        self.accel_per_torque, self.fraction, self.min_missing = accel_per_torque, fraction, min_missing
        self.trigger_s, self.lag_s, self.filter_s, self.min_height_m = trigger_s, lag_s, filter_s, min_height_m
        self.max_left, self.thrust_accel, self.baseline_s = max_left, thrust_accel, baseline_s
        self.reset()

    def reset(self) -> None:
        self.failed = -1
        self.missing = (0.0, 0.0, 0.0, 0.0)  # each motor's missing thrust fraction, the last judged (for logs)
        self._thrust = [0.0, 0.0, 0.0, 0.0]  # the thrust fractions the commands make, lagged
        self._res = (0.0, 0.0)  # the unexplained (roll, pitch) acceleration, low-passed, rad/s^2
        self._res_base = (0.0, 0.0)  # ...its slow mean (the airframe's own steady torque)
        self._vert = 0.0  # the unexplained specific force along body z, low-passed, m/s^2 (+: thrust missing)
        self._vert_base = math.nan  # ...its slow mean while nothing is suspected (a mass, a hover thrust off)
        self._last_s = math.nan
        self._p = self._q = 0.0
        self._since_s = math.nan
        self._suspect = -1

    def update(self, now_s: float, p: float, q: float, thrusts: tuple[float, float, float, float], in_air: bool,
               height_m: float, accel_z: float = math.nan) -> int:
        """The body rates this tick (rad/s), the thrust fractions of the commands sent last tick (the paper's
        order) and the accelerometer's body-z specific force (m/s^2; NaN: none, the check it makes is skipped);
        returns the motor (0..3) newly judged off, else -1. Once judged, it stays for the flight."""
        if self.failed >= 0:
            return -1
        last, self._last_s = self._last_s, now_s
        dt = now_s - last
        lag = self._thrust
        if not (dt > 0.0 and math.isfinite(p + q)):  # the first tick (or a repeat, or no rates): a new baseline
            self._p, self._q = p, q
            for i in range(4):
                lag[i] = thrusts[i]
            return -1
        k = dt / (self.lag_s + dt)
        fl, fr, rr, rl = lag
        t_fl, t_fr, t_rr, t_rl = thrusts
        fl += (t_fl - fl) * k
        fr += (t_fr - fr) * k
        rr += (t_rr - rr) * k
        rl += (t_rl - rl) * k
        lag[0], lag[1], lag[2], lag[3] = fl, fr, rr, rl
        b = self.accel_per_torque
        ex = b * 0.25 * (fl - fr - rr + rl)  # the acceleration the lagged thrusts make (mixer signs, control/mixer.py)
        ey = b * 0.25 * (fl + fr - rr - rl)
        ax, ay = (p - self._p) / dt, (q - self._q) / dt
        self._p, self._q = p, q
        kf = dt / (self.filter_s + dt)
        rx, ry = self._res
        rx += (ax - ex - rx) * kf
        ry += (ay - ey - ry) * kf
        self._res = (rx, ry)
        bx, by = self._res_base
        kb = dt / (self.baseline_s + dt)
        bx += (rx - bx) * kb
        by += (ry - by) * kb
        self._res_base = (bx, by)
        sx, sy = rx - bx, ry - by  # the residual's step
        # Vertically: the specific force is -(the thrusts) * thrust_accel, so this is ~0 healthy, > 0 short of thrust.
        vert = self._vert
        if math.isfinite(accel_z):
            vert += (accel_z + self.thrust_accel * (fl + fr + rr + rl) - vert) * kf
            self._vert = vert
        # Motor i's thrust fraction m missing: the residual is -m s_i b / 4 per axis, so m = -2 (res . s_i) / b.
        k2 = -2.0 / b
        # Missing both as it stands and as a step from its mean (SIGNS, written out): a motor off is both, an
        # airframe's steady torque only the first, a stuck motor's command jumping away from it mostly the second.
        # (min and max written out, as they choose: the first of equals, NaN as the built-ins; the tick's hot path)
        a, c = k2 * (rx + ry), k2 * (sx + sy)
        m0 = c if c < a else a
        a, c = k2 * (ry - rx), k2 * (sy - sx)
        m1 = c if c < a else a
        a, c = -k2 * (rx + ry), -k2 * (sx + sy)
        m2 = c if c < a else a
        a, c = k2 * (rx - ry), k2 * (sx - sy)
        m3 = c if c < a else a
        self.missing = (m0, m1, m2, m3)
        i, m = 0, m0
        if m1 > m:
            i, m = 1, m1
        if m2 > m:
            i, m = 2, m2
        if m3 > m:
            i, m = 3, m3
        judged = in_air and height_m >= self.min_height_m  # a leg on the ground makes torques of its own
        base = self._vert_base
        if m < 0.5 * self.min_missing and math.isfinite(vert):  # nothing suspected: the slow mean follows (~0.5 s)
            base = vert if math.isnan(base) else base + (vert - base) * dt / (0.5 + dt)
            self._vert_base = base
        # Short of thrust as a motor off would leave it (half of it at least): not one stuck giving too much.
        short = math.isnan(base) or not math.isfinite(accel_z) or vert - base > 0.5 * self.thrust_accel * m
        if not (judged and short and m > self.min_missing and m > self.fraction * lag[i]
                and lag[i] - m < self.max_left):
            self._since_s = math.nan
            return -1
        if i != self._suspect or math.isnan(self._since_s):
            self._suspect, self._since_s = i, now_s
        if now_s - self._since_s < self.trigger_s - 1e-9:
            return -1
        self.failed = i
        return i
