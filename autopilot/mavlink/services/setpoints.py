"""External setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and SET_ATTITUDE_TARGET for the
offboard mode, MANUAL_CONTROL for the stick modes. These messages have no acknowledgement: one we cannot
fly is dropped with a STATUSTEXT, at most one a second (a script streams at 20-50 Hz).

As PX4 reads them (``mavlink_receiver.cpp``): a setpoint is taken in any mode and keeps the offboard link
alive, which is what lets OFFBOARD be entered at all (the commander's COM_OF_LOSS_T rule); it is flown
only in OFFBOARD. A type_mask bit set means "ignore". Position is x and y together, z alone; velocity
vx and vy together, vz alone; then yaw and yaw rate. Acceleration is never flown (the cascade has no
acceleration input): a setpoint carrying only acceleration, or force, is refused; acceleration next to a
position or velocity is ignored, a feed-forward we do not use. A setpoint must say something of height
(z or vz), the altitude loop having nothing else to hold. Frames: LOCAL_NED; BODY_NED for velocities
(forward, right, down) turned by the heading (PX4 flies no position in BODY_NED; we refuse one);
GLOBAL_INT with GLOBAL(_INT) altitudes AMSL and GLOBAL_RELATIVE_ALT(_INT) altitudes above home.

SET_ATTITUDE_TARGET: the quaternion (body to NED, as in ATTITUDE_QUATERNION) gives roll, pitch and yaw
for the angle mode, body_yaw_rate a feed-forward; with the attitude ignored, body rates for the rate mode
(roll and pitch rates needed, an ignored yaw rate is 0). Thrust is the collective fraction 0..1; with
THROTTLE_IGNORE it is NaN, which the offboard mode flies as altitude hold.

MANUAL_CONTROL, as PX4 reads it: x is pitch (forward +), y roll (right +), z throttle 0..1000, r yaw (nose
right +: QGroundControl's and PX4's sense, whatever the MAVLink text says of joystick twist), each / 1000.
An axis sent as INT16_MAX (invalid) reads as centred; for throttle that is 0.5, which holds height in the
altitude-holding modes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.commands import VehicleCommands
from autopilot.core.frames import GeoOrigin, euler_from_quaternion
from autopilot.core.messages import NAN, AttitudeSetpoint, ManualControl, RateSetpoint, TrajectorySetpoint
from autopilot.mavlink.services.statustext import WARNING
from autopilot.mavlink.state import VehicleState

M = mavlink
SAY_EVERY_S = 1.0
INT16_MAX = 32767

_XY = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
_Z = M.POSITION_TARGET_TYPEMASK_Z_IGNORE
_VXY = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
_VZ = M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
_ACCEL = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
          | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_FORCE = M.POSITION_TARGET_TYPEMASK_FORCE_SET
_YAW = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
_YAW_RATE = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

_ROLL_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
_PITCH_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
_BODY_YAW_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
_THRUST_BODY = 32  # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET: newer MAVLink than this pymavlink
_THROTTLE = M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_ATTITUDE = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE

_GLOBAL_AMSL = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
_GLOBAL_RELATIVE = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


class Refused(ValueError):
    """A setpoint we cannot fly; the message says why."""


def _given(mask: int, bits: int) -> bool:
    """The axes under ``bits`` are all given; refused if only some are (we fly them together or not)."""
    ignored = mask & bits
    if ignored and ignored != bits:
        raise Refused("give x and y (and vx and vy) together")
    return not ignored


def _finite(*values: float) -> tuple[float, ...]:
    if not all(math.isfinite(v) for v in values):
        raise Refused("a field that is not ignored is not finite")
    return values


def _axis(value: int) -> float:
    """One MANUAL_CONTROL axis, -1000..1000 -> -1..1; INT16_MAX (invalid) -> 0."""
    return 0.0 if value == INT16_MAX else min(max(value / 1000.0, -1.0), 1.0)


def manual_from_message(msg: mavlink.MAVLink_message, now_s: float) -> ManualControl:
    throttle = 0.5 if msg.z == INT16_MAX else min(max(msg.z / 1000.0, 0.0), 1.0)
    return ManualControl(now_s, roll=_axis(msg.y), pitch=_axis(msg.x), yaw=_axis(msg.r), throttle=throttle)


class SetpointService:
    handles = ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET",
               "MANUAL_CONTROL")

    def __init__(self, state: VehicleState, commands: VehicleCommands, origin: GeoOrigin,
                 say: Callable[[str, int], None]) -> None:
        self.state = state
        self.commands = commands
        self.origin = origin
        self._say = say
        self._said_s = -math.inf
        self.refused = 0  # setpoints dropped, said or not

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        name = msg.get_type()
        if name == "MANUAL_CONTROL":
            self.commands.set_manual(manual_from_message(msg, now_s))
            return
        setpoint: AttitudeSetpoint | RateSetpoint | TrajectorySetpoint
        try:
            if name == "SET_ATTITUDE_TARGET":
                setpoint = self.attitude_target(msg, now_s)
            elif name == "SET_POSITION_TARGET_GLOBAL_INT":
                setpoint = self.global_target(msg, now_s)
            else:
                setpoint = self.local_target(msg, now_s)
        except Refused as why:
            self.refused += 1
            if now_s - self._said_s >= SAY_EVERY_S:
                self._said_s = now_s
                self._say(f"{name} refused: {why}", WARNING)
            return
        self.commands.set_offboard_setpoint(setpoint, now_s)

    needs_tick = False  # acts on messages only: the endpoint skips its tick (see Endpoint.add)

    def tick(self, now_s: float) -> None:
        pass

    # --- SET_POSITION_TARGET_* ---
    def local_target(self, msg: mavlink.MAVLink_message, now_s: float) -> TrajectorySetpoint:
        frame, mask = msg.coordinate_frame, msg.type_mask
        if frame == M.MAV_FRAME_LOCAL_NED:
            x, y = _finite(msg.x, msg.y) if _given(mask, _XY) else (NAN, NAN)
            (z,) = _finite(msg.z) if not mask & _Z else (NAN,)
            return self._trajectory(msg, mask, x, y, z, now_s)
        if frame != M.MAV_FRAME_BODY_NED:
            raise Refused(f"frame {frame} not supported (LOCAL_NED, BODY_NED)")
        if (mask & (_XY | _Z)) != _XY | _Z:
            raise Refused("BODY_NED carries velocities only")
        att = self.state.attitude
        if att is None:
            raise Refused("no attitude estimate to turn BODY_NED by")
        sp = self._trajectory(msg, mask, NAN, NAN, NAN, now_s)
        # Forward and right turn with the heading only, as ArduPilot reads BODY_NED (PX4 turns by the
        # whole attitude: the same within the tilt), so leaning into the motion adds no climb or sink.
        c, s = math.cos(att.yaw_rad), math.sin(att.yaw_rad)
        fwd = 0.0 if math.isnan(sp.vx_m_s) else sp.vx_m_s
        right = 0.0 if math.isnan(sp.vy_m_s) else sp.vy_m_s
        return sp._replace(vx_m_s=c * fwd - s * right, vy_m_s=s * fwd + c * right)

    def global_target(self, msg: mavlink.MAVLink_message, now_s: float) -> TrajectorySetpoint:
        frame, mask = msg.coordinate_frame, msg.type_mask
        if frame not in _GLOBAL_AMSL + _GLOBAL_RELATIVE:
            raise Refused(f"frame {frame} not supported (GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT)")
        x = y = z = NAN
        if _given(mask, _XY):
            x, y, _ = self.origin.to_local_int(msg.lat_int, msg.lon_int, 0)
        if not mask & _Z:
            (alt,) = _finite(msg.alt)
            if frame in _GLOBAL_AMSL:
                z = self.origin.alt_m - alt
            else:
                home = self.state.home
                if home is None:
                    raise Refused("no home yet (arm first) for a relative altitude")
                z = home[2] - alt
        return self._trajectory(msg, mask, x, y, z, now_s)

    def _trajectory(self, msg: mavlink.MAVLink_message, mask: int, x: float, y: float, z: float,
                    now_s: float) -> TrajectorySetpoint:
        """The velocity and heading fields, checked, around a position already in local NED."""
        if mask & _FORCE and (mask & _ACCEL) != _ACCEL:
            raise Refused("force setpoints not supported")
        vx, vy = _finite(msg.vx, msg.vy) if _given(mask, _VXY) else (NAN, NAN)
        (vz,) = _finite(msg.vz) if not mask & _VZ else (NAN,)
        if all(math.isnan(v) for v in (x, y, z, vx, vy, vz)):
            raise Refused("acceleration setpoints not supported" if (mask & _ACCEL) != _ACCEL
                          else "no position or velocity given")
        if math.isnan(z) and math.isnan(vz):
            raise Refused("give z or vz: the altitude needs a setpoint")
        (yaw,) = _finite(msg.yaw) if not mask & _YAW else (NAN,)
        (yaw_rate,) = _finite(msg.yaw_rate) if not mask & _YAW_RATE else (NAN,)
        return TrajectorySetpoint(now_s, x, y, z, vx, vy, vz, yaw, yaw_rate)

    # --- SET_ATTITUDE_TARGET ---
    def attitude_target(self, msg: mavlink.MAVLink_message, now_s: float) -> AttitudeSetpoint | RateSetpoint:
        mask = msg.type_mask
        if mask & _THRUST_BODY:
            raise Refused("thrust_body not supported: give the collective thrust")
        if mask & _THROTTLE:
            thrust = NAN  # altitude hold
        else:
            (thrust,) = _finite(msg.thrust)
            if not 0.0 <= thrust <= 1.0:
                raise Refused(f"thrust {thrust:g} outside 0..1")
        yaw_rate = 0.0 if mask & _BODY_YAW_RATE else _finite(msg.body_yaw_rate)[0]
        if not mask & _ATTITUDE:
            w, x, y, z = _finite(*msg.q)
            norm = math.sqrt(w * w + x * x + y * y + z * z)
            if not 0.5 < norm < 1.5:
                raise Refused(f"quaternion norm {norm:.3g} is not 1")
            roll, pitch, yaw = euler_from_quaternion((w / norm, x / norm, y / norm, z / norm))
            return AttitudeSetpoint(now_s, roll, pitch, yaw, yaw_rate, thrust)
        if mask & (_ROLL_RATE | _PITCH_RATE):
            raise Refused("neither an attitude nor roll and pitch rates given")
        p, q = _finite(msg.body_roll_rate, msg.body_pitch_rate)
        return RateSetpoint(now_s, p, q, yaw_rate, thrust)
