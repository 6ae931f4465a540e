"""Automatic modes: take-off, land, return to launch, and the mission (the paper's trajectory mode)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import GRAVITY_M_S2
from autopilot.core.messages import NAN, AttitudeSetpoint, FlightMode, TrajectorySetpoint, make
from autopilot.modes.base import Mode, ModeInputs, ModeOutput, hold_point
from autopilot.navigation.geofence import NO_FENCE, Geofence, RallyPoint, avoiding_path, closest_safe_point
from autopilot.navigation.mission import Action, MissionRunner
from autopilot.navigation.mission import Mission as MissionModel
from autopilot.navigation.trajectory import Trajectory

if TYPE_CHECKING:
    from autopilot.core.params import Params


def trajectory_config(p: Params) -> tuple[float, float, float, float]:
    """(step, acceptance radius, cruise speed, deceleration) of the paper's trajectory, from the parameters."""
    return p["TRJ_STEP_M"], p["NAV_ACC_RAD"], min(p["MPC_XY_CRUISE"], p["MPC_XY_VEL_MAX"]), p["MPC_ACC_HOR"]


def trajectory_from_params(p: Params) -> Trajectory:
    return Trajectory(*trajectory_config(p))


@mypyc_attr(serializable=True)
class VerticalRamp:
    """A z setpoint that moves toward a target at a set speed, speeding up and slowing down at set
    accelerations: it arrives at rest, and says the acceleration it makes (the altitude loop's feed-forward)."""

    ARRIVED_M = 1e-3

    def __init__(self) -> None:
        self.z_m = NAN
        self.vz_m_s = 0.0

    def reset(self, z_m: float, vz_m_s: float = 0.0) -> None:
        self.z_m, self.vz_m_s = z_m, vz_m_s

    def update(self, target_z_m: float, speed_m_s: float, accel_up_m_s2: float, accel_down_m_s2: float,
               dt_s: float) -> tuple[float, float, float]:
        """The next (z, vz, az) toward target_z_m (NED: up is negative)."""
        dz = target_z_m - self.z_m
        accel = accel_up_m_s2 if dz < 0.0 else accel_down_m_s2
        # The fastest speed from which ``accel`` still stops at the target.
        wanted = math.copysign(min(speed_m_s, math.sqrt(2.0 * accel * abs(dz))), dz)
        dv = min(max(wanted - self.vz_m_s, -accel * dt_s), accel * dt_s)
        vz = self.vz_m_s + dv
        if abs(dz) <= max(abs(vz) * dt_s, self.ARRIVED_M):
            self.z_m, self.vz_m_s = target_z_m, 0.0
            return self.z_m, 0.0, 0.0
        self.vz_m_s = vz
        self.z_m += vz * dt_s
        return self.z_m, vz, dv / dt_s


class Takeoff(Mode):
    """Climb straight up to MIS_TAKEOFF_ALT above home (or a commanded altitude), then hold."""

    name = FlightMode.TAKEOFF
    requires_position = True
    requires_altitude = True

    REACHED_M = 0.15

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.next_mode = FlightMode.HOLD
        self.ramp = VerticalRamp()
        self.target = (NAN, NAN, NAN, NAN)
        self.altitude_m = NAN  # above home; NaN: MIS_TAKEOFF_ALT

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        x, y, z, yaw = hold_point(inputs)
        alt = self.altitude_m if math.isfinite(self.altitude_m) else self.p["MIS_TAKEOFF_ALT"]
        self.target = (x, y, min(z, inputs.home[2] - alt), yaw)
        self.ramp.reset(z)

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        x, y, z_target, yaw = self.target
        p = self.p
        z, vz, az = self.ramp.update(z_target, p["MPC_TKO_SPEED"], p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"], dt_s)
        if vz == 0.0 and abs(inputs.position.z_m - z_target) < self.REACHED_M:
            self.done = True
            self.handover = self.target
        # make(): every tick of a take-off (a NamedTuple's own __new__ is a Python frame).
        return make(ModeOutput, (make(TrajectorySetpoint, (inputs.now_s, x, y, z, 0.0, 0.0, vz, yaw, NAN, az)),
                                 None, None))


class Land(Mode):
    """Descend at MPC_LAND_SPEED where the vehicle is; the commander disarms once landed.

    The altitude setpoint moves down at the landing speed but never more than ``LEAD_M`` below the
    vehicle: on the ground that lead, and the integrator behind it, bring the thrust down, which is
    what the land detector waits for. It flies without a horizontal position if it must (the
    position-loss failsafe lands this way), keeping the vehicle level instead.

    Without an altitude estimate too (the last resort of the failsafes, PX4's Descend) it descends blind: level,
    at a thrust a little under hover (``BLIND_ACCEL_M_S2`` downwards, PX4's value), until, having picked up speed,
    it no longer accelerates downwards (the ground holds it) for LNDMC_TRIG_TIME; then the thrust goes to idle, so
    the land detector sees a landing and the commander disarms. The acceleration, not the vertical speed, tells
    the ground: the speed is the accelerometer's integral, and a touchdown's short jolt between two samples is
    lost to it. Without an accelerometer (declared failed: the estimate's accelerations are NaN) nothing senses
    the ground, so the descent is timed: from the last altitude known above home, plus ``BLIND_MARGIN_M``, at
    BLIND_ACCEL_M_S2 (7 s from 2.5 m, touching down at 1.2-2 m/s), then LNDMC_TRIG_TIME more, then idle.
    """

    name = FlightMode.LAND
    allows_arming = False

    LEAD_M = 1.0
    BLIND_ACCEL_M_S2 = 0.3
    BLIND_MOVING_M_S = 0.5  # the descent has really begun once the vehicle sinks this fast
    BLIND_STOPPED_M_S2 = 0.1  # ...and has ended when it accelerates down less than this (a third of the planned)
    BLIND_FILTER_S = 0.3  # time constant of the low-pass on the vertical acceleration
    BLIND_MARGIN_M = 5.0  # a timed descent (no accelerometer) plans for this much more height than last known

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.target = (NAN, NAN, NAN)
        self.z_m = NAN
        self._sinking = False
        self._still_since_s = NAN
        self._az_m_s2 = 0.0
        self._timed_end_s = NAN

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        x, y, z, yaw = hold_point(inputs)
        if not inputs.position.xy_valid:
            x = y = NAN
        self.target = (x, y, yaw)
        self.z_m = z
        self._sinking = False
        self._still_since_s = NAN
        self._az_m_s2 = self.BLIND_ACCEL_M_S2
        self._timed_end_s = NAN

    def set_target(self, x_m: float, y_m: float, z_m: float = NAN, yaw_rad: float = NAN) -> None:
        """Land at (x, y) instead of where the mode began; z is the landing's own business."""
        _, _, yaw = self.target
        self.target = (x_m, y_m, yaw_rad if math.isfinite(yaw_rad) else yaw)

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        x, y, yaw = self.target
        pos = inputs.position
        if not pos.z_valid:
            return ModeOutput(attitude=self._blind(inputs, yaw, dt_s))
        v = self.p["MPC_LAND_SPEED"]
        self.z_m = min(self.z_m + v * dt_s, pos.z_m + self.LEAD_M)
        # Without a position, x and y stay NaN and the zero velocity keeps the vehicle from drifting off.
        # (make(): every tick of a landing)
        return make(ModeOutput, (make(TrajectorySetpoint, (inputs.now_s, x, y, self.z_m, 0.0, 0.0, v, yaw, NAN, NAN)),
                                 None, None))

    def _blind(self, inputs: ModeInputs, yaw: float, dt_s: float) -> AttitudeSetpoint:
        pos, now = inputs.position, inputs.now_s
        if not math.isfinite(pos.az_m_s2):
            return self._timed(inputs, yaw)
        self._az_m_s2 += (pos.az_m_s2 - self._az_m_s2) * min(1.0, dt_s / self.BLIND_FILTER_S)
        if pos.vz_m_s > self.BLIND_MOVING_M_S:
            self._sinking = True
        if self._sinking and self._az_m_s2 < self.BLIND_STOPPED_M_S2:
            if math.isnan(self._still_since_s):
                self._still_since_s = now
        else:
            self._still_since_s = NAN
        down = self._sinking and now - self._still_since_s >= self.p["LNDMC_TRIG_TIME"]
        thrust = 0.0 if down else self.p["MPC_THR_HOVER"] * (1.0 - self.BLIND_ACCEL_M_S2 / GRAVITY_M_S2)
        heading = yaw if math.isfinite(yaw) else inputs.attitude.yaw_rad
        return AttitudeSetpoint(now, 0.0, 0.0, heading, 0.0, thrust)

    def _timed(self, inputs: ModeInputs, yaw: float) -> AttitudeSetpoint:
        """The descent without an accelerometer: as long as a fall from the last known height would take."""
        pos, now = inputs.position, inputs.now_s
        if math.isnan(self._timed_end_s):
            home_z = inputs.home[2] if inputs.home is not None and math.isfinite(inputs.home[2]) else 0.0
            height = max(0.0, home_z - pos.z_m) if math.isfinite(pos.z_m) else 10.0
            fall_s = math.sqrt(2.0 * (height + self.BLIND_MARGIN_M) / self.BLIND_ACCEL_M_S2)
            self._timed_end_s = now + fall_s + self.p["LNDMC_TRIG_TIME"]
        down = now >= self._timed_end_s
        thrust = 0.0 if down else self.p["MPC_THR_HOVER"] * (1.0 - self.BLIND_ACCEL_M_S2 / GRAVITY_M_S2)
        heading = yaw if math.isfinite(yaw) else inputs.attitude.yaw_rad
        return AttitudeSetpoint(now, 0.0, 0.0, heading, 0.0, thrust)


class ReturnToLaunch(Mode):
    """Climb to RTL_RETURN_ALT, fly home along the paper's trajectory, wait RTL_LAND_DELAY, land.

    The destination is chosen as the return begins, horizontally from where the vehicle is, by RTL_TYPE as PX4's:
    0 the closest of home and the rally points; 1 and 5 the closest rally point (home without any); 3 the closest
    of home, the rally points and a mission landing, which this vehicle does not plan (so as 0); 6 the closest
    safe point the battery can still reach, where the reach is not estimated here (so as 0); 2 and 4 (a
    mission landing or the reverse mission path, without rally points) fly home. The climb is to RTL_RETURN_ALT
    above home wherever it lands. The way there keeps inside the geofence (``avoiding_path``): around an exclusion
    in the way, along inside an inclusion's corners.
    """

    name = FlightMode.RTL
    requires_position = True
    requires_altitude = True
    allows_arming = False

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.next_mode = FlightMode.LAND
        self.trajectory = trajectory_from_params(params)
        self.ramp = VerticalRamp()
        self.phase = "climb"
        self.xy = (NAN, NAN)
        self.return_z_m = NAN
        self.yaw_rad = NAN
        self.arrived_s = NAN
        self.rally_points: tuple[RallyPoint, ...] = ()
        self.destination = (NAN, NAN)  # north, east where this return lands
        self.geofence: Geofence = NO_FENCE  # the return goes round it (PX4's RTL geofence avoidance)
        self.path: list[tuple[float, float]] = []  # the corners flown, ending at the destination

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        x, y, z, self.yaw_rad = hold_point(inputs)
        self.xy = (x, y)
        home = inputs.home
        rtl_type = int(self.p["RTL_TYPE"])
        rally = self.rally_points if rtl_type not in (2, 4) else ()
        self.destination = closest_safe_point(x, y, home, rally, include_home=rtl_type not in (1, 5))
        self.return_z_m = min(z, inputs.home[2] - self.p["RTL_RETURN_ALT"])
        self.ramp.reset(z)
        self.phase = "climb"

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        pos = inputs.position
        if self.phase == "climb":
            p = self.p
            z, vz, az = self.ramp.update(self.return_z_m, p["MPC_Z_VEL_MAX_UP"], p["MPC_ACC_UP_MAX"],
                                         p["MPC_ACC_DOWN_MAX"], dt_s)
            if vz == 0.0 and abs(pos.z_m - self.return_z_m) < 0.3:
                self.phase = "return"
                self.trajectory = trajectory_from_params(self.p)
                # At the return altitude, round the fence's exclusions and inside its inclusions, as PX4's return
                # avoids the fence; a straight leg when it is clear (or the vehicle outside: it is coming back).
                self.path = avoiding_path(self.geofence, (pos.x_m, pos.y_m), self.destination)
                self.trajectory.start([(x, y, self.return_z_m) for x, y in self.path], (pos.x_m, pos.y_m, pos.z_m))
            return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, *self.xy, z, 0.0, 0.0, vz, self.yaw_rad,
                                                            az_m_s2=az))
        sp = self.trajectory.update((pos.x_m, pos.y_m, pos.z_m), inputs.now_s)
        if self.trajectory.finished:
            if math.isnan(self.arrived_s) or self.phase != "delay":
                self.phase, self.arrived_s = "delay", inputs.now_s
            if inputs.now_s - self.arrived_s >= self.p["RTL_LAND_DELAY"]:
                self.done = True
                self.handover = (*self.destination, NAN, self.yaw_rad)
        return ModeOutput(trajectory=sp._replace(yaw_rad=self.yaw_rad))


class Mission(Mode):
    """Fly the uploaded mission through the paper's trajectory algorithm (``navigation.mission``).

    Entering resumes the current item from where the vehicle is (from the start once finished).
    A LAND item lands in this mode; a RETURN_TO_LAUNCH item hands over to the RTL mode. After the last
    item it holds the last point.
    """

    name = FlightMode.MISSION
    requires_position = True
    requires_altitude = True

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.runner = MissionRunner(trajectory_from_params(params), params["MPC_TKO_SPEED"])
        self.reached: list[int] = []  # item seqs reached since the mission was set, in order (the vehicle
        # publishes each new one); a new mission starts a new list
        self._yaw_rad = NAN
        self._landing: Land | None = None  # a LAND item in progress

    def set_mission(self, mission: MissionModel) -> None:
        self.runner.load(mission)
        self.reached = []  # the old mission's progress is not this one's

    def has_mission(self) -> bool:
        return len(self.runner.mission) > 0

    @property
    def current_seq(self) -> int:
        return self.runner.current_seq

    def set_current(self, seq: int) -> None:
        self.runner.set_current(seq)

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        self.next_mode = None
        p = self.p
        self.runner.trajectory.set_config(*trajectory_config(p))
        self.runner.configure(p["MPC_TKO_SPEED"])
        if self.runner.finished:
            self.runner.reset()
        elif self.has_mission():
            self.runner.set_current(max(self.runner.current_seq, 0))
        self._yaw_rad = inputs.attitude.yaw_rad

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        pos = inputs.position
        status = self.runner.update(inputs.now_s, (pos.x_m, pos.y_m, pos.z_m), inputs.landed)
        self.reached.extend(status.reached)
        if status.disarm:
            self.disarm_requested = True
        sp = status.setpoint
        heading_given = math.isfinite(sp.yaw_rad)
        if heading_given:
            self._yaw_rad = sp.yaw_rad
        if status.action is Action.RTL:
            self.next_mode, self.done = FlightMode.RTL, True
            return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, pos.x_m, pos.y_m, pos.z_m,
                                                            yaw_rad=self._yaw_rad))
        if status.action is Action.LAND:
            if self._landing is None:
                self._landing = Land(self.p)
                self._landing.enter(inputs)
                self._landing.target = (sp.x_m, sp.y_m, self._yaw_rad)
            return self._landing.run(inputs, dt_s)
        self._landing = None
        # The path's own heading flies as it is (no copy made every tick); one it leaves open, the one held.
        if not heading_given:  # (a copy with the held heading: make(), not _replace, a Python frame every tick)
            sp = make(TrajectorySetpoint, (sp.timestamp_s, sp.x_m, sp.y_m, sp.z_m, sp.vx_m_s, sp.vy_m_s, sp.vz_m_s,
                                           self._yaw_rad, sp.yawspeed_rad_s, sp.az_m_s2))
        return make(ModeOutput, (sp, None, None))
