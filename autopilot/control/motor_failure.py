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

# The paper's order (FL, FR, RR, RL): each motor's roll and pitch mixing signs (control/mixer.py).
_SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))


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
        self.failed = max(range(4), key=lambda i: _SIGNS[i][0] * roll_i + _SIGNS[i][1] * pitch_i)
        return self.failed
