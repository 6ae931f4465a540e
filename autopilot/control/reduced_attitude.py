"""Flying on three rotors after one is lost (OFF): the thrust axis held, the yaw spin let go.

Mueller and D'Andrea ("Stability and control of a quadrocopter despite the complete loss of one, two, or three
propellers", ICRA 2014) control the *reduced attitude*: the direction of the thrust axis relative to gravity, seen in
the body frame, with the remaining rotors, and let the vehicle spin about it. This is a hand-designed law of that
kind, small enough to reason about:

* the error: the desired thrust direction ``n`` (world, from the position loop's tilt) in body axes; the body's
  thrust axis is -z, and the rotation that takes it onto ``n`` is (n_y, -n_x) about body x and y;
* the rates wanted: ``att_gain`` times that error, plus the rates that keep ``n`` where it is in a body spinning at
  r (``n`` turns at -r about body z, so holding it takes (p, q) = -r (n_x, n_y): Mueller's spinning equilibrium);
* the torque: ``rate_gain`` times the rate error as an angular acceleration, plus the gyroscopic coupling fed
  forward, ((Izz - Ixx) q r, -(Izz - Ixx) p r), in the mixer's torque units (``accel_per_torque``: the angular
  acceleration one unit of normalised torque makes, 4 l T_max / I_xx);
* the allocation: with motor f off, the torque about the axis through f and its opposite o comes from the other
  diagonal pair's difference (both ways), and the torque about the other diagonal from o alone: o can push one way
  only (towards f's side down), since f gives nothing to push against it. So o gets what the torque asks in its
  direction, and 0 otherwise or while the vehicle spins too slowly to turn what o starts (``opposite_share``), and
  the pair gets the collective: as much as the thrust demand needs, within [0, 1] after the difference.

One-sided authority is physics, not a tuning: at r = 0 a rotation towards the failed motor's side cannot be
stopped by any rotor; only the gyroscopic coupling, growing with r (the two rotors left of one spin direction turn
the body at ~2 rad/s^2 on this airframe), turns it into the other axis, where the pair stops it. What that costs from
a hover (tools/fault_campaign_results.md): the tilt the failed motor leaves before it is found.

Pure: numbers in, the four motors' thrust fractions (the mixer's units, 0..1, the paper's order) out.
"""

from __future__ import annotations

import math

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.control.pid import clamp
from autopilot.core.frames import ned_to_body

# The paper's order (FL, FR, RR, RL): each motor's roll and pitch mixing signs (control/mixer.py).
SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))

# The paper's airframe (jsbsim_models/aircraft/quadrotor): rotors 0.127 m off each axis, 6.0 N each at full speed,
# Ixx = 0.0459 kg m^2: one unit of normalised roll torque (each motor's thrust fraction moved by one) is
# 4 * 0.127 * 6.0 / 0.0459 = 66.6 rad/s^2; (Izz - Ixx) / Ixx = (0.0977 - 0.0459) / 0.0459 = 1.13.
ACCEL_PER_TORQUE = 66.6
INERTIA_RATIO = 1.13


def thrust_direction_body(qw: float, qx: float, qy: float, qz: float, roll_sp: float, pitch_sp: float,
                          yaw: float) -> tuple[float, float]:
    """The thrust direction the angle loop would fly (body -z of the attitude roll_sp, pitch_sp at heading yaw), in
    the body axes of the attitude q (body to NED): its x and y components (its z is about -1 near level)."""
    cr, sr, cp, sp = math.cos(roll_sp), math.sin(roll_sp), math.cos(pitch_sp), math.sin(pitch_sp)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # -(third column of R(yaw) R(pitch) R(roll)): the body's up (thrust) axis in NED.
    n = -(cy * sp * cr + sy * sr)
    e = -(sy * sp * cr - cy * sr)
    d = -(cp * cr)
    bx, by, _ = ned_to_body((qw, qx, qy, qz), n, e, d)
    return bx, by


@mypyc_attr(serializable=True)
class ReducedAttitudeController:
    def __init__(self, att_gain: float = 8.0, rate_gain: float = 25.0, accel_per_torque: float = ACCEL_PER_TORQUE,
                 inertia_ratio: float = INERTIA_RATIO, spin_min: float = 4.0) -> None:
        if not (att_gain > 0.0 and rate_gain > 0.0 and accel_per_torque > 0.0 and inertia_ratio >= 0.0
                and spin_min > 0.0):
            raise ValueError("gains, accel_per_torque and spin_min must be positive, inertia_ratio not negative")
        self.spin_min = float(spin_min)
        self.att_gain, self.rate_gain = float(att_gain), float(rate_gain)
        self.accel_per_torque, self.inertia_ratio = float(accel_per_torque), float(inertia_ratio)
        self.failed = -1
        self.torque = (0.0, 0.0)  # the last normalised (roll, pitch) torque asked (for logs and tests)

    def engage(self, failed: int) -> None:
        """Motor ``failed`` (the paper's order 0..3) is off from now on."""
        if not 0 <= failed <= 3:
            raise ValueError(f"motor must be 0..3, got {failed!r}")
        self.failed = failed

    def reset(self) -> None:
        self.failed = -1
        self.torque = (0.0, 0.0)

    def opposite_share(self, r: float) -> float:
        """The most the failed motor's opposite may give at yaw rate r: a rotation it starts (towards the failed
        motor's side down) no rotor can brake, only the spin's gyroscopic coupling turns it, within ~1 / (a r): 0.3 s
        at 3 rad/s, 0.1 s at 9. So nothing below ``spin_min`` rad/s, all of its range from twice that."""
        return clamp((abs(r) - self.spin_min) / self.spin_min, 0.0, 1.0)

    def torques(self, nx: float, ny: float, p: float, q: float, r: float) -> tuple[float, float]:
        """The normalised (roll, pitch) torque for the desired thrust direction (nx, ny, .) in body axes (unit) and
        the body rates (rad/s). The linear law: also what ``linear_model`` closes the loop with."""
        k = self.att_gain
        p_sp = k * ny - r * nx
        q_sp = -k * nx - r * ny
        a = self.inertia_ratio
        ax = self.rate_gain * (p_sp - p) + a * q * r
        ay = self.rate_gain * (q_sp - q) - a * p * r
        b = self.accel_per_torque
        return ax / b, ay / b

    def update(self, nx: float, ny: float, p: float, q: float, r: float,
               thrust: float) -> tuple[float, float, float, float]:
        """Thrust fractions (FL, FR, RR, RL) for the desired thrust direction in body axes and the collective
        ``thrust`` (mean per motor, 0..1, as the mixer's). The failed motor gets 0; a NaN input holds it level."""
        f = self.failed
        if f < 0:
            raise RuntimeError("engage() first: no motor is off")
        if not math.isfinite(nx + ny + p + q + r + thrust):
            nx = ny = 0.0
            p = q = r = 0.0 if not math.isfinite(p + q + r) else p
            thrust = thrust if math.isfinite(thrust) else 0.5
        roll, pitch = self.torques(nx, ny, p, q, r)
        self.torque = (roll, pitch)
        o = (f + 2) % 4
        a1, a2 = (f + 1) % 4, (f + 3) % 4
        so, sa = SIGNS[o], SIGNS[a1]
        # (roll, pitch) = (t_o s_o + (t_a1 - t_a2) s_a1) / 4 with t_f = 0, and s_o, s_a1 orthogonal, |s|^2 = 2.
        # Until the spin couples the axes the opposite motor stays off: what it starts it cannot stop (see above).
        t_o = clamp(2.0 * (roll * so[0] + pitch * so[1]), 0.0, self.opposite_share(r))
        diff = clamp(2.0 * (roll * sa[0] + pitch * sa[1]), -1.0, 1.0)
        # The pair carries the rest of the collective (4 * thrust in all), its difference kept whole.
        mean = clamp(0.5 * (4.0 * clamp(thrust, 0.0, 1.0) - t_o), 0.5 * abs(diff), 1.0 - 0.5 * abs(diff))
        out = [0.0, 0.0, 0.0, 0.0]
        out[o] = t_o
        out[a1] = mean + 0.5 * diff
        out[a2] = mean - 0.5 * diff
        return out[0], out[1], out[2], out[3]

    def linear_model(self, r: float) -> list[list[float]]:
        """The closed loop linearised about the spinning equilibrium at yaw rate r, level (n = (0, 0, -1)), with the
        torque delivered as asked: d/dt (p, q, nx, ny) = A (p, q, nx, ny), as a 4x4 list of rows. The body frame
        rates: p' = B tau_x - a q r, q' = B tau_y + a p r (Euler's equations, Ixx = Iyy); the direction, a world-fixed
        vector seen from the body, n' = -omega x n, with n_z = -1: nx' = q + r ny, ny' = -p - r nx."""
        k, kw = self.att_gain, self.rate_gain
        # p' = kw (k ny - r nx - p) + a q r - a q r = kw (k ny - r nx - p); likewise q'.
        return [
            [-kw, 0.0, -kw * r, kw * k],
            [0.0, -kw, -kw * k, -kw * r],
            [0.0, 1.0, 0.0, r],
            [-1.0, 0.0, -r, 0.0],
        ]
