"""Every topic's message type.

Messages are immutable NamedTuples: the loop builds several per tick, and a NamedTuple costs about half
a frozen dataclass (DESIGN.md, "Measured costs"). Each starts with ``timestamp_s``, the time of the
injected clock in seconds.

Frames: world NED (x north, y east, z down, metres from the local origin), body FRD (x forward,
y right, z down). Quaternions are Hamilton (w, x, y, z) and rotate body vectors into NED.
SI units throughout; a name carries the unit where it is not obvious.
A NaN in a setpoint field means "do not control this axis" (PX4's TrajectorySetpoint convention).
"""

from __future__ import annotations

import enum
from typing import Final, NamedTuple


class FlightMode(enum.Enum):
    ACRO = "ACRO"  # the paper's rate stabilisation
    STABILIZED = "STABILIZED"  # the paper's angle stabilisation
    ALTITUDE = "ALTITUDE"  # angle stabilisation + altitude hold
    POSITION = "POSITION"  # sticks move a held position (PX4 POSCTL)
    HOLD = "HOLD"  # the paper's position hold: hold a point (PX4 AUTO.LOITER)
    OFFBOARD = "OFFBOARD"  # external setpoints (guided)
    TAKEOFF = "TAKEOFF"
    LAND = "LAND"
    RTL = "RTL"
    MISSION = "MISSION"  # the paper's trajectory mode
    FOLLOW_TARGET = "FOLLOW_TARGET"  # follow a moving target (PX4 AUTO.FOLLOW_TARGET, MAVSDK's FollowMe)
    ORBIT = "ORBIT"  # circle a point (PX4 Orbit: POSCTL sub-mode ORBIT, MAV_CMD_DO_ORBIT)


# Final (NAN and make): compiled, a C static where they are used, not a dict lookup of a module global each time.
NAN: Final = float("nan")

# ``make(Message, (field, ...))`` is ``Message(field, ...)`` without the Python-level ``__new__`` that NamedTuple
# generates: 0.25 -> 0.1 us in pure Python, and compiled, no Python frame at all (mypyc calls the class). Every field
# in order (no defaults filled in); for the messages the loop builds every tick.
make: Final = tuple.__new__


# --- sensors -------------------------------------------------------------------------------------


class ImuSample(NamedTuple):
    """Gyro (rad/s) and accelerometer specific force (m/s^2) in body FRD.

    At rest and level the accelerometer reads (0, 0, -9.81): it measures the reaction to gravity.
    """

    timestamp_s: float
    gyro_x: float
    gyro_y: float
    gyro_z: float
    accel_x: float
    accel_y: float
    accel_z: float
    temperature_c: float = NAN


class MagSample(NamedTuple):
    """Magnetic field in body FRD, gauss."""

    timestamp_s: float
    x_ga: float
    y_ga: float
    z_ga: float


class BaroSample(NamedTuple):
    """Static pressure and the altitude it implies (ISA, above mean sea level)."""

    timestamp_s: float
    pressure_pa: float
    alt_m: float
    temperature_c: float = NAN


class PositionFix(NamedTuple):
    """A position (and maybe velocity) measurement in local NED, from motion capture or GPS.

    ``timestamp_s`` is when the measurement was valid, which for a delayed sensor is earlier than
    when it arrives. Velocity fields are NaN when the sensor gives none.
    """

    timestamp_s: float
    x_m: float
    y_m: float
    z_m: float
    vx_m_s: float = NAN
    vy_m_s: float = NAN
    vz_m_s: float = NAN
    h_acc_m: float = 0.02  # one-sigma horizontal accuracy
    v_acc_m: float = 0.02  # one-sigma vertical accuracy
    num_sats: int = 0  # 0 for motion capture


# --- simulator ground truth ------------------------------------------------------------------------


class VehicleTruth(NamedTuple):
    """What the simulator knows exactly: the reference the experiments measure against."""

    timestamp_s: float
    x_m: float
    y_m: float
    z_m: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    qw: float
    qx: float
    qy: float
    qz: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    p_rad_s: float  # body rates, FRD
    q_rad_s: float
    r_rad_s: float
    ax_m_s2: float  # specific force, body FRD (what an ideal accelerometer reads)
    ay_m_s2: float
    az_m_s2: float
    on_ground: bool


# --- estimates ---------------------------------------------------------------------------------


class AttitudeEstimate(NamedTuple):
    """Orientation body->NED and bias-corrected body rates."""

    timestamp_s: float
    qw: float
    qx: float
    qy: float
    qz: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rollspeed_rad_s: float
    pitchspeed_rad_s: float
    yawspeed_rad_s: float


class LocalPosition(NamedTuple):
    """Position, velocity and acceleration estimate in local NED."""

    timestamp_s: float
    x_m: float
    y_m: float
    z_m: float
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    ax_m_s2: float = 0.0
    ay_m_s2: float = 0.0
    az_m_s2: float = 0.0
    xy_valid: bool = False
    z_valid: bool = False


# --- setpoints, from the outermost loop inwards ----------------------------------------------------


class TrajectorySetpoint(NamedTuple):
    """Position (NED, m), velocity (m/s) and heading (rad) for the position controller; NaN = free.

    ``az_m_s2`` is the vertical acceleration the setpoint itself makes (NED, up negative), a feed-forward
    for the altitude loop: without it a climb that stops lags and then overshoots by a third of a metre."""

    timestamp_s: float
    x_m: float = NAN
    y_m: float = NAN
    z_m: float = NAN
    vx_m_s: float = NAN
    vy_m_s: float = NAN
    vz_m_s: float = NAN
    yaw_rad: float = NAN
    yawspeed_rad_s: float = NAN
    az_m_s2: float = NAN


class AttitudeSetpoint(NamedTuple):
    """Roll and pitch (rad), heading (rad, NaN = follow yaw rate) and collective thrust.

    ``thrust`` is the fraction of the four rotors' combined maximum thrust, 0..1.
    """

    timestamp_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_rad_s: float
    thrust: float


class RateSetpoint(NamedTuple):
    """Body rates (rad/s, FRD) and collective thrust (0..1)."""

    timestamp_s: float
    roll_rad_s: float
    pitch_rad_s: float
    yaw_rad_s: float
    thrust: float


class TorqueSetpoint(NamedTuple):
    """Normalised body torques (-1..1, FRD) and collective thrust (0..1): the mixer's input.

    One unit of roll or pitch torque moves each motor's thrust fraction by one unit (the paper's
    "motor = thrust +- pid_roll +- pid_pitch +- pid_yaw").
    """

    timestamp_s: float
    roll: float
    pitch: float
    yaw: float
    thrust: float


class MotorOutputs(NamedTuple):
    """Motor commands 0..1 (fraction of maximum rotor speed), the paper's order:
    front-left, front-right, rear-right, rear-left (clockwise from front-left, X frame)."""

    timestamp_s: float
    m_fl: float
    m_fr: float
    m_rr: float
    m_rl: float


class ManualControl(NamedTuple):
    """Sticks, as MANUAL_CONTROL and a transmitter give them: roll -1..1 (right positive), pitch -1..1
    (forward, i.e. nose down, positive), yaw -1..1 (nose right positive), throttle 0..1 (0.5 centre)."""

    timestamp_s: float
    roll: float
    pitch: float
    yaw: float
    throttle: float


class FollowTargetFix(NamedTuple):
    """Where a target to follow is (MAVLink FOLLOW_TARGET, converted to local NED): position and velocity
    as the sender knows them, NaN where it does not (est_capabilities said the field is not valid). A fix
    may carry a position only, a velocity only, or both; ``z_m`` may be NaN with a valid horizontal
    position (a 2D tracker)."""

    timestamp_s: float  # when it was received (the vehicle's clock)
    x_m: float = NAN
    y_m: float = NAN
    z_m: float = NAN
    vx_m_s: float = NAN
    vy_m_s: float = NAN
    vz_m_s: float = NAN


class OrbitStatus(NamedTuple):
    """The orbit flown (PX4's orbit_status, MAVLink ORBIT_EXECUTION_STATUS): the signed radius (m, > 0 clockwise
    seen from above), the centre and altitude (local NED, m), the heading behaviour (ORBIT_YAW_BEHAVIOUR)."""

    timestamp_s: float
    radius_m: float
    x_m: float
    y_m: float
    z_m: float
    yaw_behaviour: int


# --- commander ---------------------------------------------------------------------------------------


class VehicleStatus(NamedTuple):
    """What the commander decided: the mode actually flown, arming, landing, home.

    Published whenever any field but the timestamp changes (at once after a request) and at least at the
    position-loop rate, so the latest on the bus is always the commander's present state."""

    timestamp_s: float
    mode: str  # a FlightMode name, e.g. "POSITION": the mode flown now
    armed: bool
    landed: bool
    altitude_hold: bool  # the paper's altitude hold switched on in acro/stabilized
    prearm_ok: bool  # True while armed (the question is moot then)
    prearm_reason: str  # why arming would be refused now, "" when it would not
    # The mode last chosen by a request or an automatic hand-over; a failsafe leaves it behind, so it differs
    # from ``mode`` while one is in force (MAVLink CURRENT_MODE.intended_custom_mode). "" if unknown.
    intended_mode: str = ""
    home_x_m: float = NAN  # home in local NED; NaN until arming (or a request) sets it
    home_y_m: float = NAN
    home_z_m: float = NAN
    requires_position: bool = False  # the mode flown needs a horizontal position (its position loop runs)
    requires_altitude: bool = False  # the mode flown needs an altitude estimate (its altitude loop runs)
    rates_only: bool = False  # offboard flying body-rate setpoints: no attitude loop runs
    home_yaw_rad: float = NAN  # the heading when home was set (PX4's home yaw: HOME_POSITION's q); NaN: none


class EstimatorStatus(NamedTuple):
    """What the estimators say of themselves: the gyro calibration and the attitude filter.

    Published whenever a field but the timestamp changes (at once after a calibration request)."""

    timestamp_s: float
    gyro_calibrated: bool  # the gyro calibration has a result (False while one runs, at start-up or asked)
    gyro_cal_restarts: int  # still windows spoilt by motion so far (a count that only grows)
    gyro_bias_x_rad_s: float  # the bias subtracted from the gyro now, body FRD (zero before the first result)
    gyro_bias_y_rad_s: float
    gyro_bias_z_rad_s: float
    attitude_initialised: bool  # the attitude filter has converged from its start
    reason: str  # why the attitude is not usable yet, "" when it is (the pre-arm check's words)
    ground_calibration: str = ""  # the ground calibration running ("accel", "level"), "" when none

    @property
    def attitude_ok(self) -> bool:
        return self.gyro_calibrated and self.attitude_initialised


class CalibrationEvent(NamedTuple):
    """One step of a ground calibration the vehicle runs on request (accelerometer six sides, level horizon), as
    it happens: the MAVLink edge says each in PX4's "[cal]" words, a simulated handler turns the airframe on it.

    ``kind``: started, pending (``sides`` still to do), still (rest detected), motion, detected (``side``),
    already (``side`` was done), measuring (``side``), measured (``side``, ``detail`` its mean), side_done, progress
    (``progress`` 0..100), done, failed (``detail`` why), cancelled. Sides are PX4's names: back (tail down),
    front (nose down), left, right, up (upside down), down (right side up)."""

    timestamp_s: float
    sensor: str  # "accel" or "level"
    kind: str
    side: str = ""
    sides: tuple[str, ...] = ()
    progress: int = -1
    detail: str = ""


class MissionProgress(NamedTuple):
    """Where the mission mode is in its mission (PX4's mission_result), whether or not it is being flown.

    Published whenever a field but the timestamp changes (at once after a mission request)."""

    timestamp_s: float
    current_seq: int  # the item flown or to be flown next; -1 before any
    # A field named as tuple's count() method (mypy: incompatible with the base class); callers read the field.
    count: int  # type: ignore[assignment]  # items in the mission
    finished: bool  # the last item is done


class MissionItemReached(NamedTuple):
    """One mission item reached (MAVLink MISSION_ITEM_REACHED): one message per item, as it happens."""

    timestamp_s: float
    seq: int


class BatteryState(NamedTuple):
    """What a battery source reports. SI units; ``remaining`` is 0..1."""

    timestamp_s: float
    voltage_v: float  # at the terminals, under the present load
    current_a: float  # drawn, positive discharging
    consumed_mah: float
    remaining: float
    cells: int
    capacity_mah: float


class Announcement(NamedTuple):
    """A line for the operator (STATUSTEXT, the console, the flight log): the commander's mode changes,
    refusals and failsafes, and what the edges (MAVLink, the loop) have to say."""

    timestamp_s: float
    text: str
    severity: int  # MAVLink's MAV_SEVERITY numbering: SEVERITY_* below


# MAV_SEVERITY's numbers (syslog's), so the MAVLink edge passes them through unchanged.
SEVERITY_EMERGENCY, SEVERITY_ALERT, SEVERITY_CRITICAL, SEVERITY_ERROR = 0, 1, 2, 3
SEVERITY_WARNING, SEVERITY_NOTICE, SEVERITY_INFO, SEVERITY_DEBUG = 4, 5, 6, 7

# As PX4 logs them: failsafes and failed pre-flight checks are critical (QGroundControl speaks them aloud).
_SEVERITY_BY_PREFIX = (("Failsafe", SEVERITY_CRITICAL), ("Preflight Fail", SEVERITY_CRITICAL),
                       ("Geofence exceeded", SEVERITY_CRITICAL),
                       ("Inflight", SEVERITY_CRITICAL),
                       ("Battery emergency", SEVERITY_EMERGENCY), ("Battery critical", SEVERITY_CRITICAL),
                       ("Battery low", SEVERITY_WARNING))


def severity_of(text: str) -> int:
    """The severity of a commander announcement, from its words (the commander says only the text)."""
    for prefix, severity in _SEVERITY_BY_PREFIX:
        if text.startswith(prefix):
            return severity
    return SEVERITY_INFO


# --- the loop ----------------------------------------------------------------------------------------


class LoopTiming(NamedTuple):
    """One tick of the fixed-rate loop as the CPU saw it (whoever owns the loop publishes it).

    ``compute_s`` is the wall time the tick took to compute; ``interval_s`` the wall time since the previous
    tick started (NaN for the first): the period when paced, the compute time when running flat out.
    ``overruns`` counts the ticks so far whose compute time exceeded the period."""

    timestamp_s: float
    compute_s: float
    interval_s: float
    overruns: int
