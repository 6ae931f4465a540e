"""The command interface: everything the world around the flight stack may ask of it.

MAVLink services, the scenario runner and any other front end ask through a ``VehicleCommands``; what the
vehicle does and knows they read from the bus (``autopilot.core.topics``). Every request answers a ``Result``
saying yes, or no and why, so each edge refuses in its own protocol's words (COMMAND_ACK, MISSION_ACK,
STATUSTEXT, a scenario error).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

from autopilot.core.messages import NAN, FlightMode, ManualControl


class Result(NamedTuple):
    ok: bool
    reason: str = ""  # why not, in words a pilot reads (STATUSTEXT)
    temporary: bool = False  # the refusal may pass by itself (e.g. the estimator is still converging)


OK = Result(True)


class VehicleCommands(Protocol):
    """What may be asked of the vehicle, as PX4's users would ask it; the vehicle (``autopilot.vehicle``)
    implements it. Nothing here reads state: what the vehicle is doing is on the bus, and a request's effect
    is there before the call returns (``VehicleStatus``, ``MissionProgress``, ``EstimatorStatus``), so an edge
    that asks and then reads sees the answer."""

    def arm(self, force: bool = False) -> Result:
        """Arm; ``force`` skips the pre-arm checks (PX4's 21196)."""
        ...

    def disarm(self, force: bool = False) -> Result:
        """Disarm; refused in flight unless ``force``."""
        ...

    def set_mode(self, mode: FlightMode) -> Result:
        """Switch to ``mode`` if its needs are met (position, altitude, sticks, a mission, setpoints)."""
        ...

    def takeoff(self, altitude_m: float = NAN) -> Result:
        """Climb to ``altitude_m`` above home (NaN: MIS_TAKEOFF_ALT), then hold; before arming, the climb
        starts when the vehicle is armed."""
        ...

    def land(self) -> Result:
        """Land where the vehicle is; it disarms once landed."""
        ...

    def goto(self, x_m: float, y_m: float, z_m: float, yaw_rad: float = NAN) -> Result:
        """Reposition: fly to and hold a point in local NED (HOLD); NaN keeps that coordinate."""
        ...

    def orbit(self, radius_m: float = NAN, velocity_m_s: float = NAN, yaw_behaviour: float = NAN,
              x_m: float = NAN, y_m: float = NAN, z_m: float = NAN) -> Result:
        """Circle a centre (ORBIT, PX4's DO_ORBIT): signed radius (> 0 clockwise), speed, ORBIT_YAW_BEHAVIOUR,
        centre and altitude in local NED; NaN keeps a value (no centre on entering: the vehicle on the circle)."""
        ...

    def set_home(self, x_m: float, y_m: float, z_m: float) -> Result:
        """Home in local NED: RTL returns there, and arming no longer moves it."""
        ...

    def set_altitude_hold(self, on: bool) -> Result:
        """The paper's altitude-hold switch of ACRO and STABILIZED."""
        ...

    def set_mission(self, mission: Any) -> Result:
        """The mission to fly (an ``autopilot.navigation.mission.Mission``, local NED), from its first item;
        published on T_MISSION_PLAN."""
        ...

    def set_geofence(self, fence: Any) -> Result:
        """The geofence (an ``autopilot.navigation.geofence.Geofence``, local NED) the commander checks in flight
        from now on, with GF_ACTION; an empty one removes it."""
        ...

    def set_rally_points(self, points: Any) -> Result:
        """The rally points (``autopilot.navigation.geofence.RallyPoint``s, local NED) a return may go to
        instead of home (RTL_TYPE 0: the closest of them and home)."""
        ...

    def set_mission_current(self, seq: int) -> Result:
        """Make item ``seq`` the one flown next."""
        ...

    def set_cruise_speed(self, speed_m_s: float) -> Result:
        """The horizontal speed a mission or return under way flies from now on (at most MPC_XY_VEL_MAX)."""
        ...

    def set_offboard_setpoint(self, setpoint: Any, now_s: float) -> Result:
        """The latest external setpoint (TrajectorySetpoint, AttitudeSetpoint or RateSetpoint) received at
        ``now_s``: keeps the offboard link alive in any mode, flown in OFFBOARD."""
        ...

    def set_follow_target(self, fix: Any) -> Result:
        """The latest position and/or velocity of the target FOLLOW_TARGET follows (a ``FollowTargetFix``, local
        NED): smoothed and predicted by the mode's filter in any mode, flown in FOLLOW_TARGET."""
        ...

    def set_manual(self, manual: ManualControl) -> Result:
        """The latest stick input (a transmitter, MANUAL_CONTROL)."""
        ...

    def gcs_link(self, now_s: float, last_seen_s: float) -> None:
        """The ground-station link failsafe's feed, every tick: when a GCS was last heard (NaN: never)."""
        ...

    def start_gyro_calibration(self, duration_s: float, max_dev_rad_s: float) -> Result:
        """Average the gyro over a new still window of ``duration_s``, spoilt by a spread above
        ``max_dev_rad_s``; the present bias stays applied until the new one is known."""
        ...

    def cancel_gyro_calibration(self) -> Result:
        """End the calibration started last without its result: the one before it is put back (if there
        was none, the start-up calibration goes on collecting)."""
        ...

    def start_accel_calibration(self) -> Result:
        """PX4's six-side accelerometer calibration: the vehicle asks (``CalibrationEvent`` on T_CALIBRATION) to be
        held still on each side in turn; at the end CAL_ACC0_* hold the offsets and scales, applied from then on.
        Refused while armed or while another calibration runs."""
        ...

    def start_level_calibration(self) -> Result:
        """Level horizon: held level and still, the measured tilt becomes SENS_BOARD_X_OFF / Y_OFF."""
        ...

    def start_mag_calibration(self, declination_deg: float = NAN) -> Result:
        """PX4's magnetometer calibration: each side in turn, turned a full circle about the vertical; at the end
        CAL_MAG0_* hold the hard and soft iron, and ATT_MAG_DECL ``declination_deg`` (the origin's, from the
        world magnetic model; NaN: unchanged)."""
        ...

    def start_baro_calibration(self, origin_alt_m: float) -> Result:
        """PX4's barometer calibration: three seconds on the ground, the pressure offset that puts the baro's
        altitude on the GNSS altitude (local z under ``origin_alt_m``, AMSL) becomes CAL_BARO0_OFF."""
        ...

    def cancel_calibration(self) -> Result:
        """End the running accel or level calibration without a result (the parameters keep their values)."""
        ...
