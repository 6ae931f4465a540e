"""The plug-in slots: the six places in the cascade where another algorithm can be flown, one Protocol each.

A slot is filled by a **factory**: a callable taking the parameter table (``autopilot.core.params.Params``) and
returning an object that satisfies the slot's Protocol. A class whose constructor takes the table, or a
``from_params`` classmethod, is a factory. The vehicle builds each slot's object once, at start, and then:

- calls its per-tick methods with plain floats and the messages of ``autopilot.core.messages`` (units in the
  field names, frames as DESIGN.md: body FRD, world NED, quaternions (w, x, y, z) body -> NED);
- calls ``params_updated(params)`` after every parameter change (any name: read what you need again; it
  must be cheap and must not reset the state, a gain change in flight is not a restart);
- calls ``reset()`` where the vehicle starts over (disarm, arming, landed mode changes for controllers; a ground
  calibration for the estimators).

A plug-in is a pure class: it gets numbers and returns numbers. No I/O, no clock (time comes as ``dt`` or the
messages' timestamps), no bus, no globals; its parameters come from the one table (add yours to
``autopilot/core/params.py`` upstream, or read existing ones). Refusals are not exceptions: a sample it cannot
use (NaN, zero norm) is counted and the call returns False (estimators) or the last output (controllers).

Registration: a Python entry point in the group ``pyquad.<slot>`` (``SLOTS`` below), the name the user picks
(``autopilot sil --plugin attitude_controller=NAME``), the value the factory (``package.module:Class``). The
built-ins register the same way in pyquad's own pyproject.toml; ``DEFAULTS`` are the names flown when nobody
picks one. The loader is ``autopilot.runtime.plugins``.

Checking: at start the object is checked against its Protocol (``isinstance`` on these runtime-checkable
Protocols: every method and attribute named below present); what is missing is refused in one line before
anything flies. The Protocols say what the vehicle calls; the types are checked by the flight itself.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

from autopilot.core.messages import (
    AttitudeEstimate,
    AttitudeSetpoint,
    BaroSample,
    LocalPosition,
    MotorOutputs,
    PositionFix,
    RateSetpoint,
    TorqueSetpoint,
    TrajectorySetpoint,
)

Quaternion = tuple[float, float, float, float]


@runtime_checkable
class AttitudeEstimator(Protocol):
    """Slot ``attitude_estimator`` (built-ins: ``madgwick``, ``mahony``, ``vqf``): body attitude from the IMU.

    Given each IMU sample: the gyro (rad/s, body FRD) with the ground calibration's and the in-flight observer's
    bias already removed, and the accelerometer (m/s^2, body FRD, specific force: (0, 0, -9.81) level at rest)
    calibrated and, with ATT_ACC_COMP 1, with the position estimate's acceleration removed (so every estimator
    gets the compensation; it is done before the call). The magnetometer (gauss, body FRD, calibrated) comes to
    ``update_marg`` only while ``use_mag`` is true and a sample arrived; else ``update_imu``. While the
    accelerometer is declared failed only ``propagate`` (the gyro) is called.

    Start-up: ``initialised`` is False until the estimate is usable (the vehicle is still then: averaging the
    first ATT_INIT_TIME s as Madgwick does is a good way); nothing is flown before it turns True.

    Frames: ``quaternion`` is body -> NED with true north (ATT_MAG_DECL applied); ``magnetic_quaternion`` the same
    in the estimator's own frame (magnetic north: the in-flight gyro-bias observer compares the raw magnetometer
    with it). Without a magnetometer both are the same and the heading is where the start-up left it.
    """

    use_mag: bool

    @property
    def initialised(self) -> bool: ...

    @property
    def quaternion(self) -> Quaternion: ...

    @property
    def magnetic_quaternion(self) -> Quaternion: ...

    def update_imu(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float) -> bool:
        """One sample, gyro + accelerometer, over ``dt`` s; False (state unchanged) if refused."""

    def update_marg(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float,
                    mx: float, my: float, mz: float, dt: float) -> bool:
        """As ``update_imu`` plus the magnetometer for the heading."""

    def propagate(self, gx: float, gy: float, gz: float, dt: float) -> bool:
        """The gyro alone (the accelerometer declared failed)."""

    def realign(self, q: Quaternion) -> None:
        """Take ``q`` (body -> NED, magnetic frame) as the attitude now: the gyro-bias observer found the
        estimate far off the accelerometer's (a realignment, announced once a flight)."""

    def reset(self, q: Quaternion | None = None) -> None:
        """Forget the attitude: None starts up again from the next still samples; ``q`` restarts from it."""

    def estimate(self, timestamp_s: float, p: float, q: float, r: float) -> AttitudeEstimate:
        """The T_ATTITUDE message; ``p, q, r``: the corrected body rates (rad/s) the vehicle fed in."""

    def params_updated(self, params: Any) -> None:
        """After any parameter change: read the gains again."""


@runtime_checkable
class PositionEstimator(Protocol):
    """Slot ``position_estimator`` (built-in: ``kalman``): local NED position and velocity.

    ``predict`` every IMU sample with the calibrated specific force (m/s^2, body FRD) and the attitude
    (body -> NED); ``fuse_position`` with each mocap or GPS fix (local NED, m, its ``timestamp_s`` the time it
    is valid at), ``fuse_baro`` with each barometer sample (``alt_m`` above the ISA datum); ``output(now_s)``
    once a tick gives the T_LOCAL_POSITION message, with ``xy_valid`` / ``z_valid`` telling what the
    commander may fly on. ``failures`` maps a source ("fix", "baro") the filter refuses to fuse any more to why;
    ``fail`` declares one from a check outside; ``revive`` (on disarm) tries them again. ``reset`` starts over
    from the next fix; ``forget_accel_bias_xy`` after an attitude realignment (the learned bias was the old
    attitude's error).
    """

    failures: Mapping[str, str]

    def predict(self, t: float, fx: float, fy: float, fz: float, q: Quaternion, dt: float) -> None: ...

    def fuse_position(self, fix: PositionFix, now: float) -> bool: ...

    def fuse_baro(self, sample: BaroSample, now: float) -> bool: ...

    def output(self, now: float) -> LocalPosition: ...

    def fail(self, source: str, why: str) -> None: ...

    def revive(self) -> None: ...

    def reset(self) -> None: ...

    def forget_accel_bias_xy(self) -> None: ...

    def params_updated(self, params: Any) -> None: ...


@runtime_checkable
class RateController(Protocol):
    """Slot ``rate_controller`` (built-in: ``pid``): body-rate setpoint -> normalised torques.

    Given each tick the T_RATE_SP message (rad/s, body FRD, thrust 0..1), the body rates the attitude estimator
    gave (rad/s), ``dt`` (s, from the IMU sample times) and the mixer's saturation report of the last tick
    (``autopilot.control.mixer.MixerSaturation``: which torque directions are clipped, to stop integrating into
    them). Returns the T_TORQUE_SP message in the mixer's units (one unit moves each motor's thrust fraction by
    one), carrying the setpoint's timestamp and thrust.
    """

    def update(self, sp: RateSetpoint, p: float, q: float, r: float, dt: float,
               saturation: Any = None) -> TorqueSetpoint: ...

    def reset(self) -> None: ...

    def params_updated(self, params: Any) -> None: ...


@runtime_checkable
class AttitudeController(Protocol):
    """Slot ``attitude_controller`` (built-ins: ``euler``, the paper's; ``quat``, PX4's): attitude -> body rates.

    Given each tick the T_ATTITUDE_SP message (roll, pitch, yaw in rad, Euler ZYX; yaw NaN: no heading hold, fly
    ``yaw_rate_rad_s``; thrust 0..1) and the T_ATTITUDE estimate. Returns the T_RATE_SP message (rad/s, body
    FRD), stamped with the estimate's time, the thrust passed through, each axis within MC_*RATE_MAX. A non-finite
    input is refused: the last rates again.
    """

    def update(self, sp: AttitudeSetpoint, att: AttitudeEstimate) -> RateSetpoint: ...

    def reset(self) -> None: ...

    def params_updated(self, params: Any) -> None: ...


@runtime_checkable
class PositionController(Protocol):
    """Slot ``position_controller`` (built-in: ``pid``): horizontal position/velocity -> tilt.

    Called at POS_LOOP_HZ with the T_TRAJECTORY_SP message (NED m, m/s, m/s^2; NaN: not controlled), the
    T_LOCAL_POSITION estimate, the estimated yaw (rad), its ``dt`` (s) and the altitude loop's vertical thrust
    demand (NaN: none; it bounds the tilt so that the altitude comes first). Returns (roll, pitch) in rad, the
    tilt the attitude loop is to fly. The vertical axis stays the altitude controller's (not a slot yet).
    """

    def update(self, sp: TrajectorySetpoint, pos: LocalPosition, yaw: float, dt: float,
               thrust_z: float = ...) -> tuple[float, float]: ...

    def reset(self) -> None: ...

    def params_updated(self, params: Any) -> None: ...


@runtime_checkable
class Mixer(Protocol):
    """Slot ``mixer`` (built-in: ``quad_x``): torques + thrust -> four motor commands.

    Given the T_TORQUE_SP message, returns (T_MOTORS message, saturation report): the motor commands 0..1 in the
    paper's order (front-left, then clockwise), and an ``autopilot.control.mixer.MixerSaturation`` the rate and
    altitude controllers read next tick (hand back the same object while nothing saturates: it is compared by
    identity to skip work).
    """

    def mix(self, t: TorqueSetpoint) -> tuple[MotorOutputs, Any]: ...

    def reset(self) -> None: ...

    def params_updated(self, params: Any) -> None: ...


# slot name -> its Protocol; the entry-point group is "pyquad." + the slot name.
SLOTS: dict[str, type] = {
    "attitude_estimator": AttitudeEstimator,
    "position_estimator": PositionEstimator,
    "rate_controller": RateController,
    "attitude_controller": AttitudeController,
    "position_controller": PositionController,
    "mixer": Mixer,
}
GROUP_PREFIX = "pyquad."

# What flies when nobody picks: the paper's vehicle (the trajectory hash is taken with these).
DEFAULTS: dict[str, str] = {
    "attitude_estimator": "madgwick",
    "position_estimator": "kalman",
    "rate_controller": "pid",
    "attitude_controller": "euler",
    "position_controller": "pid",
    "mixer": "quad_x",
}

Factory = Callable[[Any], Any]


class PluginError(ValueError):
    """A plug-in that cannot fly: unknown slot or name, an import that fails, an object missing what its slot's
    Protocol names. The text is one line, for the operator."""


def missing_members(slot: str, obj: object) -> list[str]:
    """The members of ``slot``'s Protocol that ``obj`` lacks (empty: it satisfies the Protocol)."""
    proto = SLOTS[slot]
    names = sorted(getattr(proto, "__protocol_attrs__", None) or _protocol_attrs(proto))
    return [n for n in names if not hasattr(obj, n)]


def _protocol_attrs(proto: type) -> set[str]:
    """Python < 3.12 keeps no ``__protocol_attrs__``: the names the Protocol's body declares."""
    names = set(getattr(proto, "__annotations__", {}))
    for k in vars(proto):
        if not k.startswith("_"):
            names.add(k)
    return names


def check(slot: str, obj: object, name: str = "") -> object:
    """``obj`` if it satisfies ``slot``'s Protocol, else PluginError naming what it lacks."""
    if slot not in SLOTS:
        raise PluginError(f"plug-in slot {slot!r} does not exist; slots: {', '.join(SLOTS)}")
    lacks = missing_members(slot, obj)
    if lacks:
        what = f"{slot}={name}" if name else slot
        raise PluginError(f"plug-in {what}: {type(obj).__name__} is not a {SLOTS[slot].__name__} "
                          f"(missing {', '.join(lacks)})")
    return obj
