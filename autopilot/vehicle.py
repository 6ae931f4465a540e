"""The wiring: sensors in, estimators, commander, control cascade, motors out. The only module that
knows every part; everything it calls is a pure class that gets numbers and returns numbers.

``Vehicle`` is handed a sensor source and a motor sink, so it never knows whether it flies JSBSim
(SIL), a simulator over MAVLink (HIL) or the Pi's drivers. Its ``step(now_s)`` is one tick of the
fixed-rate loop; whoever owns the loop (the SIL runner, the hardware scheduler) calls it.

What surrounds the vehicle (the MAVLink server, scenarios, the flight log) sees it through two seams only:
everything it knows is published on ``bus`` (topics in ``autopilot.core.topics``), and everything it may be
asked goes through ``commands`` (``autopilot.core.commands.VehicleCommands``). A request's effect is on the
bus before the request returns: the commander calls back after each one, and the vehicle publishes what
changed (status, estimator status, mission progress, announcements).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.commander import IMU_LOST_S, Commander, Health
from autopilot.control.altitude import AltitudeController
from autopilot.control.attitude import AttitudeController
from autopilot.control.mixer import NO_SATURATION, Mixer, MixerSaturation, command_from_thrust, thrust_from_command
from autopilot.control.motor_failure import MotorFailureDetector, MotorOffDetector
from autopilot.control.position import PositionController
from autopilot.control.rate import RateController
from autopilot.control.reduced_attitude import ReducedAttitudeController, thrust_direction_body
from autopilot.core import slots
from autopilot.core.bus import Bus
from autopilot.core.commands import OK, Result
from autopilot.core.frames import GRAVITY_M_S2, euler_from_quaternion, isa_altitude_m, qmul
from autopilot.core.messages import (
    NAN,
    Announcement,
    AttitudeEstimate,
    AttitudeSetpoint,
    BaroSample,
    BatteryState,
    CalibrationEvent,
    EstimatorStatus,
    FlightMode,
    FollowTargetFix,
    ImuSample,
    LocalPosition,
    MagSample,
    ManualControl,
    MissionItemReached,
    MissionProgress,
    MotorOutputs,
    PositionFix,
    RateSetpoint,
    TorqueSetpoint,
    TrajectorySetpoint,
    VehicleStatus,
    make,
    severity_of,
)
from autopilot.core.motor_order import px4_motor
from autopilot.core.slots import Factory, PluginError
from autopilot.core.slots import check as check_slot
from autopilot.core.topics import (
    T_ANNOUNCEMENT,
    T_ATTITUDE,
    T_ATTITUDE_SP,
    T_BARO,
    T_BATTERY,
    T_CALIBRATION,
    T_ESTIMATOR_STATUS,
    T_IMU,
    T_LOCAL_POSITION,
    T_MAG,
    T_MANUAL,
    T_MISSION_ITEM_REACHED,
    T_MISSION_PLAN,
    T_MISSION_PROGRESS,
    T_MOTORS,
    T_ORBIT,
    T_POSITION_FIX,
    T_RATE_SP,
    T_STATUS,
    T_TORQUE_SP,
    T_TRAJECTORY_SP,
    MotorSink,
    Readings,
    SensorSource,
)
from autopilot.estimation.accel_cal import Event, LevelCalibration, SixSideCalibration
from autopilot.estimation.baro_cal import BaroCalibration
from autopilot.estimation.gnss_heading import GnssHeading
from autopilot.estimation.gyro_bias import ENGAGED_P, GyroBiasObserver, TiltMonitor
from autopilot.estimation.gyro_cal import GyroCalibration, GyroCalResult
from autopilot.estimation.linear_accel import FixAcceleration, remove_acceleration
from autopilot.estimation.madgwick import Madgwick
from autopilot.estimation.mag_cal import MagCalibration, heading_check
from autopilot.estimation.position import PositionEstimator
from autopilot.estimation.sensor_checks import ImuRateMonitor, SensorChecks
from autopilot.navigation.geofence import Geofence, RallyPoint
from autopilot.navigation.mission import Mission

if TYPE_CHECKING:
    from autopilot.core.params import Params
    from autopilot.modes.base import ModeOutput

DEG: Final = math.pi / 180.0
STEADY_ACCEL_M_S2 = 0.5  # estimated |ax|+|ay|+|az| under which the raw accelerometer is gravity to within 3 deg

ZERO_MOTORS = MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0)

# What fills each plug-in slot when nobody chose (the classes the DEFAULTS names register in pyproject.toml).
BUILTINS: dict[str, Factory] = {
    "attitude_estimator": Madgwick.from_params,
    "position_estimator": PositionEstimator.from_params,
    "rate_controller": RateController.from_params,
    "attitude_controller": AttitudeController.from_params,
    "position_controller": PositionController.from_params,
    "mixer": Mixer.from_params,
}


@mypyc_attr(serializable=True)
class _Overlay:
    """A parameter table with a few values replaced, for one reader (``Vehicle._position_params``)."""

    def __init__(self, params: Params, values: dict[str, float]) -> None:
        self._params = params
        self._values = values

    def __getitem__(self, name: str) -> float:
        return self._values[name] if name in self._values else self._params[name]

    def __getattr__(self, name: str) -> Any:  # the table's own attribute, whatever it is
        return getattr(self._params, name)


def _conj(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    return (q[0], -q[1], -q[2], -q[3])


def _finite(*values: float) -> bool:
    # map, not a generator: it runs every tick (the tilt monitor's velocity, the position loop's demand), and a
    # generator's frame is resumed for each value.
    return all(map(math.isfinite, values))


def _alignment_params(prefix: str, fit: tuple[float, ...], present: tuple[float, ...] | None) -> dict[str, float]:
    """The off-diagonal terms of fit x present (a fit made on samples the present correction had corrected), as
    ``prefix`` + XY, XZ, YX, YZ, ZX, ZY."""
    old = present or (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    new = [sum(fit[3 * r + i] * old[3 * i + c] for i in range(3)) for r in range(3) for c in range(3)]
    return {prefix + n: new[i] for n, i in (("XY", 1), ("XZ", 2), ("YX", 3), ("YZ", 5), ("ZX", 6), ("ZY", 7))}


@mypyc_attr(serializable=True)
class Vehicle:
    def __init__(self, params: Params, source: SensorSource, sink: MotorSink, bus: Bus | None = None,
                 plugins: Mapping[str, Factory] | None = None) -> None:
        """``plugins``: slot -> factory (``autopilot.core.slots``; the runtime resolves names into these) for the
        slots that fly something other than the built-in; each object is checked against its slot's Protocol
        here (PluginError, one line)."""
        self.p = params
        self.source = source
        self.sink = sink
        self.bus = bus or Bus()
        self.commander = Commander(params)

        self.loop_hz = int(params["LOOP_HZ"])
        self.gyro_cal = GyroCalibration(params["CAL_GYRO_TIME"], params["CAL_GYRO_MAXDEV"])
        # The plug-in slots: built once here, then called through the same attributes whatever fills them (no
        # indirection per tick).
        factories = {**BUILTINS, **(plugins or {})}

        def build(slot: str) -> Any:  # the slot's object: typed by the attribute it is kept in (below)
            try:
                obj = factories[slot](params)
            except PluginError:
                raise
            except Exception as e:  # a plug-in's constructor that fails: one line, which and why
                raise PluginError(f"plug-in {slot}: construction failed: {type(e).__name__}: {e}") from e
            return check_slot(slot, obj, getattr(factories[slot], "__qualname__", ""))

        self.attitude_filter: slots.AttitudeEstimator = build("attitude_estimator")
        self.gyro_bias = GyroBiasObserver(params["ATT_W_GYRO_BIAS"], params["ATT_BIAS_MAX"])
        self.tilt_monitor = TiltMonitor(params["ATT_BIAS_MAX"])  # the attitude against the fixes' motion
        self.position_estimator: slots.PositionEstimator = build("position_estimator")
        self.fix_accel = FixAcceleration()  # under GNSS, the acceleration removed before Madgwick (see its doc)
        self.gnss_heading = GnssHeading()  # the heading error the GNSS velocity sees in flight (EST_GNSS_YAW_RST)
        self._heading_resets = 0
        self.motor_failure = MotorFailureDetector(params["FD_MOT_TRIM"], params["FD_MOT_TTRI"])
        # A motor giving nothing, from the unexplained angular acceleration (and specific force: g / (4 hover thrust)).
        self.motor_off = MotorOffDetector(thrust_accel=GRAVITY_M_S2 / (4.0 * params["MPC_THR_HOVER"]))
        self.three_rotors = ReducedAttitudeController()  # flies after a motor judged off (engaged: .failed >= 0)
        self._three_rotors_down = False  # ...until the ground is reached: idle from then on
        self.rate_control: slots.RateController = build("rate_controller")
        self.attitude_control: slots.AttitudeController = build("attitude_controller")
        self.position_control: slots.PositionController = build("position_controller")
        self._yaw_given_up = False  # after a motor failure (the mixer and the angle loop let the heading go)
        self.altitude_control = AltitudeController(*self._altitude_gains())
        self.mixer: slots.Mixer = build("mixer")
        self._trim_check = False  # FD_ACT_EN 2 (set with _motor_check)
        self._motor_check = self._motor_check_possible(params)
        # The accelerometer's calibration (CAL_ACC0_*) and the board's offsets (SENS_BOARD_X/Y_OFF), applied to
        # every IMU sample before anything reads it; a ground calibration asked for, while it runs.
        self._accel_offsets = (0.0, 0.0, 0.0)
        self._accel_scales = (1.0, 1.0, 1.0)
        self._accel_align: tuple[float, ...] | None = None  # CAL_ACC0_M* as K row-major; None: identity
        self._gyro_align: tuple[float, ...] | None = None  # CAL_GYRO0_M*, the same way
        self._gyro_scales: tuple[float, float, float] | None = None  # CAL_GYRO0_*SCALE; None: all 1
        self._board: tuple[float, ...] | None = None  # sensor -> body rotation, row-major; None: none
        self._baro_offset_pa = 0.0
        self._mag_offsets = (0.0, 0.0, 0.0)
        self._mag_soft: tuple[float, ...] | None = None  # W row-major; None: identity (the sample untouched)
        self._load_sensor_calibration()
        self._acc_comp = bool(params["ATT_ACC_COMP"])  # read every tick: kept here, refreshed by _on_param
        self.ground_cal: SixSideCalibration | LevelCalibration | BaroCalibration | None = None
        self._declination_deg = NAN
        self._ground_cal_sensor = ""
        params.subscribe(self._on_param)

        self.tick = 0
        self.pos_divider = max(1, round(self.loop_hz / params["POS_LOOP_HZ"]))
        self.manual: ManualControl | None = None
        self.attitude: AttitudeEstimate | None = None
        self.local_position: LocalPosition | None = None
        self.trajectory_sp: TrajectorySetpoint | None = None
        self.attitude_sp: AttitudeSetpoint | None = None
        self.rate_sp: RateSetpoint | None = None
        self.torque_sp: TorqueSetpoint | None = None
        self.motors = ZERO_MOTORS
        self._saturation = NO_SATURATION
        self._tilt_sp = (0.0, 0.0)
        self._thrust = 0.0
        self._last_imu_s = NAN
        self._last_imu_arrival_s = NAN
        self._last_tick_s = NAN
        self.commander.health_source = self.health
        self.sensor_checks = SensorChecks()
        self.imu_rate = ImuRateMonitor(params["IMU_RATE_HZ"])  # new IMU samples against the nominal rate
        # Its failsafe acted this flight: from then on the cascade runs on each new sample only, with the time
        # measured between them (see step).
        self._imu_rate_fault = False
        self._pos_tick = 0  # the tick the position loop last ran (in an IMU rate fault: not on a fixed grid)
        self._announced_failures: set[str] = set()
        self._realigned = 0  # attitude realignments this flight
        self._estimates_seen: set[str] = set()  # "xy", "z": valid at some time in this flight
        self._estimates_lost: set[str] = set()  # ...and announced lost since
        self._fix_is_gps = False
        self._mode = self.commander.mode
        self._armed = False
        # The seams: the commander's announcements and the effects of requests go onto the bus at once.
        self.commander.announce = self._announce
        # The battery monitor (the simulated pack in SIL and HIL) publishes; the battery failsafe listens.
        self.bus.subscribe(T_BATTERY, self._on_battery)  # a bound method, not a lambda: a copied vehicle
        # (the gym environment's snapshot) must feed its own commander, and a method is copied with it
        self.commander.on_change = self._publish_state
        self.commands = Commands(self)
        self._status: VehicleStatus | None = None
        self._estimator: EstimatorStatus | None = None
        self._progress: MissionProgress | None = None
        # What each was last built from:
        self._status_key: tuple[object, ...] | None = None
        self._estimator_key: tuple[object, ...] | None = None
        self._progress_key: tuple[int, int, bool] | None = None
        self._orbit_key: tuple[object, ...] | None = None
        self._reached: tuple[list[int] | None, int] = (None, 0)  # the mission mode's list, and how many published
        # So the bus has the start state before the first tick: status, estimators, the (empty) mission.
        self._mission_mode = self.commander.modes[FlightMode.MISSION]  # (its progress is read every tick)
        self.bus.publish(T_MISSION_PLAN, self._mission_mode.runner.mission)  # type: ignore[attr-defined]
        self._publish_state(0.0, periodic=True)

    # --- inputs from the edges ---
    def _on_battery(self, battery: BatteryState) -> None:
        self.commander.set_battery(battery.remaining)

    def set_manual(self, manual: ManualControl) -> None:
        self.manual = manual
        self.commander.set_manual(manual)
        self.bus.publish(T_MANUAL, manual)

    # --- parameters -> controllers: the one place units are converted ---
    def _motor_check_possible(self, p: Params) -> bool:
        """FD_ACT_EN, where it can act: the detectors read the built-in rate loop's trim and the built-in mixer's
        thrust model, and the built-in mixer gives up yaw; a plug-in rate controller or mixer flies without them."""
        self._trim_check = p["FD_ACT_EN"] >= 2  # a motor weak or stuck, on the trim, too
        return p["FD_ACT_EN"] >= 1 and isinstance(self.rate_control, RateController) and isinstance(self.mixer, Mixer)

    def _position_params(self) -> Params | _Overlay:
        """The table as the position controller reads it: after a motor failure, MPC_TILTMAX_AIR no more than
        FD_MOT_TILT (three rotors: what the tilt takes from the thrust is missed more)."""
        p = self.p
        if (self.motor_failure.failed < 0 and self.three_rotors.failed < 0) or p["FD_MOT_TILT"] >= p["MPC_TILTMAX_AIR"]:
            return p
        return _Overlay(p, {"MPC_TILTMAX_AIR": p["FD_MOT_TILT"]})

    def _altitude_gains(self) -> tuple[float, float, float, float, float, float, float]:
        p = self.p
        return (p["POS_Z_P"], p["POS_Z_I"], p["POS_Z_D"], p["POS_Z_I_LIM"],
                p["MPC_THR_HOVER"], p["MPC_THR_MIN"], p["MPC_THR_MAX"])

    def _load_sensor_calibration(self) -> None:
        p = self.p
        self._accel_offsets = (p["CAL_ACC0_XOFF"], p["CAL_ACC0_YOFF"], p["CAL_ACC0_ZOFF"])
        self._accel_scales = (p["CAL_ACC0_XSCALE"], p["CAL_ACC0_YSCALE"], p["CAL_ACC0_ZSCALE"])
        k = (1.0, p["CAL_ACC0_MXY"], p["CAL_ACC0_MXZ"], p["CAL_ACC0_MYX"], 1.0, p["CAL_ACC0_MYZ"],
             p["CAL_ACC0_MZX"], p["CAL_ACC0_MZY"], 1.0)
        self._accel_align = None if k == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0) else k
        k = (1.0, p["CAL_GYRO0_MXY"], p["CAL_GYRO0_MXZ"], p["CAL_GYRO0_MYX"], 1.0, p["CAL_GYRO0_MYZ"],
             p["CAL_GYRO0_MZX"], p["CAL_GYRO0_MZY"], 1.0)
        self._gyro_align = None if k == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0) else k
        scales = (p["CAL_GYRO0_XSCALE"], p["CAL_GYRO0_YSCALE"], p["CAL_GYRO0_ZSCALE"])
        self._gyro_scales = None if scales == (1.0, 1.0, 1.0) else scales  # None: untouched, bit for bit
        self._baro_offset_pa = p["CAL_BARO0_OFF"]
        self._mag_offsets = (p["CAL_MAG0_XOFF"], p["CAL_MAG0_YOFF"], p["CAL_MAG0_ZOFF"])
        xx, yy, zz = p["CAL_MAG0_XSCALE"], p["CAL_MAG0_YSCALE"], p["CAL_MAG0_ZSCALE"]
        xy, xz, yz = p["CAL_MAG0_XODIAG"], p["CAL_MAG0_YODIAG"], p["CAL_MAG0_ZODIAG"]
        soft = (xx, xy, xz, xy, yy, yz, xz, yz, zz)
        self._mag_soft = None if soft == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0) else soft
        roll, pitch = p["SENS_BOARD_X_OFF"] * DEG, p["SENS_BOARD_Y_OFF"] * DEG
        if roll == 0.0 and pitch == 0.0:
            self._board = None  # no rotation: the samples go through untouched (bit for bit)
        else:
            # v_body = Ry(pitch) Rx(roll) v_sensor: the board sits rolled and pitched by these on the airframe.
            cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
            self._board = (cp, sp * sr, sp * cr, 0.0, cr, -sr, -sp, cp * sr, cp * cr)

    def _on_param(self, name: str, value: float) -> None:
        if name.startswith(("CAL_ACC0_", "CAL_GYRO0_", "CAL_MAG0_", "CAL_BARO0_", "SENS_BOARD_")):
            self._load_sensor_calibration()
        p = self.p
        self._acc_comp = bool(p["ATT_ACC_COMP"])
        self.rate_control.params_updated(p)
        self.attitude_control.params_updated(p)
        self.position_control.params_updated(self._position_params())
        self.altitude_control.set_gains(*self._altitude_gains())
        self.mixer.params_updated(p)
        self.motor_failure.configure(p["FD_MOT_TRIM"], p["FD_MOT_TTRI"])
        self.motor_off.thrust_accel = GRAVITY_M_S2 / (4.0 * p["MPC_THR_HOVER"])
        self._motor_check = self._motor_check_possible(p)
        self.attitude_filter.params_updated(p)
        self.gyro_bias.configure(p["ATT_W_GYRO_BIAS"], p["ATT_BIAS_MAX"])
        self.tilt_monitor.configure(p["ATT_BIAS_MAX"])
        self.imu_rate.configure(p["IMU_RATE_HZ"])
        self.position_estimator.params_updated(p)
        self.commander.land_detector.set_config(self.p["LNDMC_Z_VEL_MAX"], self.p["LNDMC_TRIG_TIME"],
                                                self.p["LNDMC_ROT_MAX"] * DEG)

    # --- the tick ---
    def step(self, now_s: float) -> MotorOutputs:
        self._last_tick_s = now_s
        readings = self.source.read(now_s)
        dt = self._estimate(now_s, readings)
        att, pos = self.attitude, self.local_position
        assert pos is not None  # _estimate sets it every tick
        if self.commander.armed and now_s - self._last_imu_arrival_s > IMU_LOST_S:
            self.commander.imu_lost(now_s - self._last_imu_arrival_s)
        if self.imu_rate.low and self.commander.armed and not self._imu_rate_fault:
            self._imu_rate_fault = True
            self._pos_tick = self.tick
            self.commander.imu_rate_fault(self.imu_rate.rate_hz, self.imu_rate.nominal_hz)
        if att is not None:
            # The modes step every tick: in an IMU rate fault by the tick, not by the gap since the last sample
            # (which, every tenth tick, would run their ramps and setpoints on nearly twice the time).
            mode_dt = dt if not self._imu_rate_fault else 1.0 / self.loop_hz
            demand = self.commander.update(now_s, att, pos, self.manual, self._thrust, mode_dt)
        else:
            demand = None
        c = self.commander
        if c.armed != self._armed or c.mode is not self._mode:  # (else it has nothing to do: every tick of a flight)
            self._on_mode_or_arming_change()
        if demand is None:
            self.motors = MotorOutputs(now_s, 0.0, 0.0, 0.0, 0.0)
            self._thrust = 0.0
        elif self._imu_rate_fault and readings.imu is None:
            # The IMU too slow: the cascade runs on each new sample (PX4's rate loop runs on each gyro publication),
            # the motors hold between them: one update per measurement, what the D term and the integrators are
            # written for (run every tick, the D term sees nothing for nine ticks and the whole change in the tenth;
            # measured no worse here once the gaps are integrated whole: tools/fault_campaign_results.md).
            self.motors = self.motors._replace(timestamp_s=now_s)
        else:
            assert att is not None  # a demand needs the attitude (the commander ran on it)
            self.motors = self._control(now_s, demand, att, pos, dt)
        self.sink.write(self.motors)
        self.tick += 1
        self.bus.publish(T_MOTORS, self.motors)
        self._publish_state(now_s, periodic=self.tick % self.pos_divider == 0)
        return self.motors

    # --- what the vehicle tells the bus besides the cascade's messages ---
    def _announce(self, text: str) -> None:
        """A commander announcement, on the bus as it is said (timestamped with the latest tick)."""
        self.bus.publish(T_ANNOUNCEMENT, Announcement(self._time_s(), text, severity_of(text)))

    def _time_s(self) -> float:
        t = self._last_tick_s
        return t if math.isfinite(t) else 0.0

    def _publish_state(self, now_s: float | None = None, periodic: bool = False) -> None:
        """Status, estimator status and mission progress where they changed (``periodic``: the status
        anyway, at the position-loop rate as before), and each mission item reached since the last call.
        Run at every tick's end and after every request, so the bus always tells the present state."""
        t = self._time_s() if now_s is None else now_s
        bus = self.bus
        c = self.commander
        # Cheap keys first: building the messages every tick cost a sixth of the flight stack's tick. Armed, the
        # status changes only with these (the pre-arm answer is moot); disarmed, the pre-arm answer may change
        # by itself (the estimator converging), so it is built every tick.
        mode = c.mode
        key: tuple[object, ...] = (mode, c.intended, c.armed, c.landed, c.home, getattr(mode, "altitude_hold", False),
               type(getattr(mode, "setpoint", None)))
        if periodic or not c.armed or key != self._status_key:
            self._status_key = key
            status = c.status(t)
            last = self._status
            if periodic or last is None or status[1:] != last[1:]:
                self._status = status
                bus.publish(T_STATUS, status)
        cal, f = self.gyro_cal, self.attitude_filter
        key = (cal.done, cal.restarts, cal.bias, cal.refusal, f.initialised, self.ground_cal is not None)
        if key != self._estimator_key:
            self._estimator_key = key
            bx, by, bz = cal.bias
            self._estimator = estimator = EstimatorStatus(t, cal.done, cal.restarts, bx, by, bz, f.initialised,
                                                          self._attitude_reason(),
                                                          self._ground_cal_sensor if self.ground_cal else "")
            bus.publish(T_ESTIMATOR_STATUS, estimator)
        mission = self._mission_mode
        runner = mission.runner  # type: ignore[attr-defined]
        progress_key: tuple[int, int, bool] = runner.progress
        if progress_key != self._progress_key:
            self._progress_key = progress_key
            self._progress = progress = MissionProgress(t, *progress_key)
            bus.publish(T_MISSION_PROGRESS, progress)
        reached: list[int] = mission.reached  # type: ignore[attr-defined]
        seen_list, published = self._reached
        if reached is not seen_list or len(reached) != published:  # (most ticks: neither, nothing built)
            if reached is not seen_list:  # a new mission: a new list
                published = 0
            for seq in reached[published:]:
                bus.publish(T_MISSION_ITEM_REACHED, MissionItemReached(t, seq))
            self._reached = (reached, len(reached))
        if mode.name is FlightMode.ORBIT:  # what ORBIT_EXECUTION_STATUS reports, when it changes
            orbit = mode.status(t)  # type: ignore[attr-defined]
            if orbit[1:] != self._orbit_key:
                self._orbit_key = orbit[1:]
                bus.publish(T_ORBIT, orbit)
        else:
            self._orbit_key = None

    def _estimate(self, now_s: float, r: Readings) -> float:
        """Run the estimators on what arrived; return the control dt (s) from IMU sample times."""
        imu = r.imu
        loop_hz = self.loop_hz
        dt = 1.0 / loop_hz
        bus = self.bus
        c = self.commander
        # Neither changes within the estimators' part of a tick (arming and landing are the commander's, later).
        armed = c.armed
        in_air = armed and not c.landed
        if imu is not None:
            # The sample's fields read once (a NamedTuple's field is a generic attribute load, each used twice or more).
            t_imu = imu.timestamp_s
            raw_gx, raw_gy, raw_gz = imu.gyro_x, imu.gyro_y, imu.gyro_z
            raw_ax, raw_ay, raw_az = imu.accel_x, imu.accel_y, imu.accel_z
            last = self._last_imu_s
            if math.isfinite(last):
                # Clamped: a lost sample must not make a huge integration step, nor a repeated one a zero. In an
                # IMU rate fault the samples are that far apart: up to the IMU-lost timeout, the gap is integrated
                # whole (clamped at 5 ticks, a 40 ms gap integrated half the rotation and half the acceleration,
                # and the tilt monitor took the error for a gyro bias). (min(max(...)) as conditionals, the same
                # values: two calls fewer a tick.)
                longest = IMU_LOST_S if self._imu_rate_fault else 5.0 / loop_hz
                shortest = 0.2 / loop_hz
                gap = t_imu - last
                gap = shortest if shortest > gap else gap
                dt = longest if longest < gap else gap
            self._last_imu_s = t_imu
            self._last_imu_arrival_s = now_s
            self.imu_rate.sample(now_s)
            bus.publish(T_IMU, imu)
            cal = self.gyro_cal
            if not cal.done and not armed:
                cal.update(t_imu, raw_gx, raw_gy, raw_gz)
            if cal.done or armed:
                bx, by, bz = cal.bias
                gx, gy, gz = raw_gx - bx, raw_gy - by, raw_gz - bz
                if self._gyro_scales is not None:  # the sensitivity the magnetometer calibration's turns measured
                    kx, ky, kz = self._gyro_scales
                    gx, gy, gz = gx * kx, gy * ky, gz * kz
                k = self._gyro_align
                if k is not None:  # its cross-axis terms (CAL_GYRO0_M*, the magnetometer calibration's turns)
                    gx, gy, gz = (gx + k[1] * gy + k[2] * gz, k[3] * gx + gy + k[5] * gz, k[6] * gx + k[7] * gy + gz)
            else:
                # Until the bias is known the gyro is worse than nothing (an MPU-6050's turn-on bias is up to
                # 20 deg/s): the vehicle is still, or the calibration starts over, so the filter holds on the
                # accelerometer (and the mag) alone and the attitude is right when arming becomes possible.
                gx = gy = gz = 0.0
            # The accelerometer's calibration first (PX4's corrected = (raw - offset) * scale), then the board's
            # offsets on both sensors: everything below sees the airframe's axes.
            (ox, oy, oz), (sx, sy, sz) = self._accel_offsets, self._accel_scales
            ax, ay, az = (raw_ax - ox) * sx, (raw_ay - oy) * sy, (raw_az - oz) * sz
            k = self._accel_align
            if k is not None:  # into the gyro's axes (CAL_ACC0_M*, the magnetometer calibration's turns)
                ax, ay, az = (ax + k[1] * ay + k[2] * az, k[3] * ax + ay + k[5] * az, k[6] * ax + k[7] * ay + az)
            if self.ground_cal is not None and not isinstance(self.ground_cal, BaroCalibration):
                self._ground_calibration_step(imu, ax, ay, az, (gx, gy, gz), r.mag)
            board = self._board
            if board is not None:
                r00, r01, r02, r10, r11, r12, r20, r21, r22 = board
                ax, ay, az = (r00 * ax + r01 * ay + r02 * az, r10 * ax + r11 * ay + r12 * az,
                              r20 * ax + r21 * ay + r22 * az)
                gx, gy, gz = (r00 * gx + r01 * gy + r02 * gz, r10 * gx + r11 * gy + r12 * gz,
                              r20 * gx + r21 * gy + r22 * gz)
            mag = r.mag
            checks = self.sensor_checks
            checks.imu(t_imu, (raw_gx, raw_gy, raw_gz), (raw_ax, raw_ay, raw_az), in_air)
            if mag is not None:
                bus.publish(T_MAG, mag)
                checks.mag(mag.timestamp_s, (mag.x_ga, mag.y_ga, mag.z_ga), armed, in_air)
                # Heading from the gyro alone once the compass is declared failed.
                mag = None if "mag" in checks.failed else self._calibrated_mag(mag)
            accel_ok = "accel" not in checks.failed
            f = self.attitude_filter
            obs = self.gyro_bias
            mon = self.tilt_monitor
            if mon.engaged:
                # What the position fixes taught (see TiltMonitor), before the observer: it learns what is left.
                mx, my, mz = mon.bias
                gx, gy, gz = gx - mx, gy - my, gz - mz
            # (read once before the filter's update and once after: a property of a plug-in, each a call)
            initialised = f.initialised
            if initialised and cal.done and self.ground_cal is None:
                # The bias learned in flight, on top of the ground calibration's (see estimation/gyro_bias); not
                # while hands turn the airframe for a ground calibration, which starts the filters over after.
                if not obs.started:
                    obs.reset(f.magnetic_quaternion)
                lp = self.local_position
                # Only where the raw accelerometer averages to gravity: still on the ground, or flying a position
                # (not a pilot's lean in ACRO or ALTITUDE, which it would read as level). LAND holds its position
                # when it has one: frozen there, the warming gyro's z drift ran the heading 12 deg off in a 40 s
                # descent from an RTL (datasheet sensors, calibrated).
                holding = ((c.mode.requires_position or c.mode.name is FlightMode.LAND)
                           and lp is not None and lp.xy_valid)
                # Engaged, the monitor judges the tilt against the fixes and teaches the bias; the raw accelerometer
                # (tilted by every acceleration) would teach the observer the error back. The compass goes on.
                learn = accel_ok and (not armed or holding) and not mon.engaged
                # Judged only while it does not accelerate: the raw accelerometer then reads gravity tilted by a/g
                # (2 m/s^2 into a goto is 11 deg), which would be taken for an attitude error and realigned to.
                # (lp is not None: holding says so; tested again so that mypy knows)
                steady = not armed or (holding and lp is not None
                                         and abs(lp.ax_m_s2) + abs(lp.ay_m_s2) + abs(lp.az_m_s2) < STEADY_ACCEL_M_S2)
                if not learn:
                    # The tilt from the filter; the heading stays the observer's, on the compass.
                    obs.sync(f.magnetic_quaternion, keep_heading=True)
                obs.update(gx, gy, gz, ax, ay, az, dt,
                           (mag.x_ga, mag.y_ga, mag.z_ga) if mag is not None and f.use_mag else None, learn)
                bx, by, bz = obs.correction
                gx, gy, gz = gx - bx, gy - by, gz - bz
                off = obs.inconsistent(f.magnetic_quaternion, dt) if learn and steady else 0.0
                if off:
                    # The whole attitude: a gyro bias runs the heading off as much as the tilt (60 deg, measured),
                    # and tilt alone left the vehicle flying off on the wrong heading.
                    attitude = obs.attitude
                    assert attitude is not None  # inconsistent() compared it: the observer has one
                    f.realign(attitude)
                    self.position_estimator.forget_accel_bias_xy()
                    self._realigned += 1
                    if self._realigned == 1:  # once a flight: the operator needs the news, not every repeat
                        self._announce(f"Inflight: attitude {off:.0f} deg off the accelerometer's, realigned")
            fx, fy, fz = ax, ay, az  # the calibrated specific force, airframe axes: what the position filter reads
            lp = self.local_position
            if initialised:  # (a realignment above keeps the filter initialised)
                self._monitor_tilt(fx, fy, fz, dt, lp if accel_ok else None)
            if lp is not None and lp.xy_valid and lp.z_valid and self._acc_comp:
                an, ae = lp.ax_m_s2, lp.ay_m_s2
                if self._fix_is_gps:
                    # GNSS: the filter's horizontal acceleration is built on this attitude and would cancel the
                    # accelerometer's view of the tilt (FixAcceleration's doc); the fixes' own one does not. None
                    # (too few fresh fixes with velocity, dead reckoning after a loss): the filter's, as before.
                    fa = self.fix_accel.acceleration(now_s)
                    if fa is not None:
                        an, ae = fa
                ax, ay, az = remove_acceleration(ax, ay, az, f.quaternion, (an, ae, lp.az_m_s2))
            if not accel_ok and initialised:
                f.propagate(gx, gy, gz, dt)  # the accelerometer is not to be believed: the gyro alone
            elif mag is not None and f.use_mag:
                f.update_marg(gx, gy, gz, ax, ay, az, mag.x_ga, mag.y_ga, mag.z_ga, dt)
            else:
                f.update_imu(gx, gy, gz, ax, ay, az, dt)
            if f.initialised:
                self.attitude = att = f.estimate(t_imu, gx, gy, gz)
                bus.publish(T_ATTITUDE, att)
                if accel_ok:
                    q = (att.qw, att.qx, att.qy, att.qz)
                    self.position_estimator.predict(t_imu, fx, fy, fz, q, dt)
                    if self._fix_is_gps and in_air:
                        bn, be, _ = getattr(self.position_estimator, "accel_bias", (0.0, 0.0, 0.0))
                        self.gnss_heading.imu_body(t_imu, fx, fy, fz, q, dt, bn, be)
        elif r.mag is not None:
            bus.publish(T_MAG, r.mag)  # not used without an IMU sample, but it arrived: watchers count it
        est = self.position_estimator
        checks = self.sensor_checks
        if r.position is not None:
            fix = r.position
            bus.publish(T_POSITION_FIX, fix)
            self._fix_is_gps = fix.num_sats > 0
            if self._fix_is_gps:
                self.fix_accel.add(fix.timestamp_s, fix.vx_m_s, fix.vy_m_s, now_s)
                c.gnss_fix(fix.x_m, fix.y_m, fix.z_m, now_s)
            checks.fix(now_s, (fix.x_m, fix.y_m, fix.z_m, fix.vx_m_s, fix.vy_m_s, fix.vz_m_s), in_air)
            if "fix" in checks.failed:
                est.fail("fix", checks.failed["fix"])
            if "accel" not in checks.failed:  # without a prediction there is nothing to fuse a fix into
                est.fuse_position(fix, now_s)
                if self._fix_is_gps and in_air:
                    self._check_heading(fix)
        if isinstance(self.ground_cal, BaroCalibration):
            self._ground_calibration_step(None, 0.0, 0.0, 0.0, None, None, r.baro, r.position, now_s)
        if r.baro is not None:
            bus.publish(T_BARO, r.baro)
            baro = r.baro
            off = self._baro_offset_pa
            if off != 0.0:  # the calibration (PX4's CAL_BARO0_OFF: corrected = raw - offset)
                p = baro.pressure_pa - off
                baro = baro._replace(pressure_pa=p, alt_m=isa_altitude_m(p))
            checks.baro(now_s, baro.alt_m, in_air)
            if "baro" in checks.failed:
                est.fail("baro", checks.failed["baro"])
            if "accel" not in checks.failed:
                est.fuse_baro(baro, now_s)
        self.local_position = lp = est.output(now_s)
        if "accel" in checks.failed:
            # Without the accelerometer the filter cannot predict: neither position nor altitude is known, and the
            # motion is not measured at all (NaN; the position stays the last estimate, for a timed descent).
            self.local_position = lp = lp._replace(vx_m_s=NAN, vy_m_s=NAN, vz_m_s=NAN, ax_m_s2=NAN, ay_m_s2=NAN,
                                                   az_m_s2=NAN, xy_valid=False, z_valid=False)
        bus.publish(T_LOCAL_POSITION, lp)
        if checks.failed or est.failures:  # (the announcements' first tests here: a call saved every tick)
            self._announce_sensor_failures()
        if armed and not (lp.xy_valid and lp.z_valid and len(self._estimates_seen) == 2):
            self._announce_estimate_loss(lp)
        return dt

    def _monitor_tilt(self, fx: float, fy: float, fz: float, dt: float, lp: LocalPosition | None) -> None:
        """The attitude flown on against the motion the position estimate shows (estimation/gyro_bias.TiltMonitor):
        judged in the air while the position and altitude are valid (``lp``: the previous tick's, valid at this IMU
        sample's start). Engaged, it turns the attitude filter by what it finds; said once a flight when it engages,
        and a failsafe (LAND) when it cannot correct it."""
        c = self.commander
        mon, f = self.tilt_monitor, self.attitude_filter
        # On motion capture (PX4's vision) fixes only: with GPS (metre-level, 0.2 s late, its heading resets of
        # 20-57 deg) the estimate's velocity follows its own prediction between fixes, and datasheet-grade healthy
        # flights showed 7-11 deg of apparent error on the square's corners (engaged, it then taught a false bias).
        # Nor in an IMU rate fault: the vehicle lands at once, and the errors of a wobble between sparse samples
        # are no gyro bias to learn.
        judged = (lp is not None and lp.xy_valid and lp.z_valid and c.armed and not c.landed and not self._fix_is_gps
                  and self.ground_cal is None and not self._imu_rate_fault and _finite(lp.vx_m_s, lp.vy_m_s, lp.vz_m_s))
        if not judged and mon.idle:
            return  # (what update() would do: nothing, no window being open; every tick of a GPS flight)
        was = mon.engaged
        rot = mon.update(f.quaternion, fx, fy, fz, dt,
                         (lp.vx_m_s, lp.vy_m_s, lp.vz_m_s) if judged and lp is not None else None)
        if rot is None:
            return
        rx, ry = rot
        half = 0.5 * math.sqrt(rx * rx + ry * ry)
        s = math.sin(half) / (2.0 * half) if half > 0.0 else 0.5
        turn = (math.cos(half), rx * s, ry * s, 0.0)  # the quaternion of the rotation vector (rx, ry, 0)
        # The turn is about NED axes; the filter keeps its attitude in its own (magnetic) frame, which differs from
        # NED by the declination about the down axis: D = q q_mag^-1 carries the turn into that frame.
        q, qm = f.quaternion, f.magnetic_quaternion
        d = qmul(q, _conj(qm))
        f.realign(qmul(qmul(_conj(d), turn), qmul(d, qm)))
        obs = self.gyro_bias
        heading = obs.attitude
        if heading is not None and getattr(f, "use_mag", False) and hasattr(f, "set_yaw"):
            # About the vertical a tilt says nothing: the heading is the compass's, which the observer follows (at
            # FAULT_GAIN once engaged) while the gyro's z bias is learned; the filter's heading is pulled onto it.
            qm = f.magnetic_quaternion
            e = math.remainder(euler_from_quaternion(heading)[2] - euler_from_quaternion(qm)[2], 2.0 * math.pi)
            k = 1.0 if not was else ENGAGED_P
            f.realign(qmul((math.cos(0.5 * k * e), 0.0, 0.0, math.sin(0.5 * k * e)), qm))
            mon.turned_heading(k * e)
        if not was:
            obs.fault = True
            # The position filter's horizontal accelerometer bias held part of the old attitude's error.
            self.position_estimator.forget_accel_bias_xy()
            bx, by, _ = mon.bias
            self._announce(f"Inflight: attitude {mon.detected_deg:.0f} deg off the position fixes' motion, gyro bias "
                           f"{math.hypot(bx, by):.2f} rad/s learned")
        if mon.failed and c.armed:
            c.attitude_unreliable(mon.failed)

    def _check_heading(self, fix: PositionFix) -> None:
        """PX4's yaw reset from the GNSS velocity: a heading the velocity finds EST_GNSS_YAW_RST off is turned
        onto it (see estimation/gnss_heading). The accelerometer bias the position filter learned held the old
        heading's error, so it is relearned; the position filter and the rest carry on. The compass stays in use
        (PX4's EKF2 stops fusing it after a GSF yaw reset): without it the gyro's warm-up drift ran the heading 61 deg
        off between two turns that could show it, against 41 deg with it (datasheet sensors, PX4's geofence return)."""
        h = self.gnss_heading
        h.fix(fix.timestamp_s - self.p["EST_POS_DELAY"], fix.vx_m_s, fix.vy_m_s)
        limit = self.p["EST_GNSS_YAW_RST"]
        e = h.error()
        # A heading of its own to set is the built-in filters' (not in the slot's Protocol): others are left alone.
        f = self.attitude_filter
        set_yaw, yaw = getattr(f, "set_yaw", None), getattr(f, "yaw", None)
        if e is None or limit <= 0.0 or abs(e) < math.radians(limit) or set_yaw is None or yaw is None:
            return
        set_yaw(yaw - e)
        self.tilt_monitor.turned_heading(-e)
        h.reset()
        self.position_estimator.forget_accel_bias_xy()
        self._heading_resets += 1
        self._announce(f"Inflight: heading {math.degrees(e):.0f} deg off the GPS velocity's, reset")

    def _calibrated_mag(self, mag: MagSample) -> MagSample:
        """The magnetometer's calibration (PX4's W (raw - offset)) and the board's offsets (an on-board chip)."""
        ox, oy, oz = self._mag_offsets
        x, y, z = mag.x_ga - ox, mag.y_ga - oy, mag.z_ga - oz
        w = self._mag_soft
        if w is not None:
            x, y, z = w[0] * x + w[1] * y + w[2] * z, w[3] * x + w[4] * y + w[5] * z, w[6] * x + w[7] * y + w[8] * z
        board = self._board
        if board is not None:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = board
            x, y, z = r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z
        if (x, y, z) == (mag.x_ga, mag.y_ga, mag.z_ga):
            return mag
        return make(MagSample, (mag.timestamp_s, x, y, z))  # (make, not _replace: a Python frame a sample)

    # --- ground calibrations (accelerometer six sides, level horizon), asked through the commands ---
    def start_ground_calibration(self, sensor: str, declination_deg: float = NAN, origin_alt_m: float = NAN) -> Result:
        if self.commander.armed:
            return Result(False, "Calibration denied: vehicle is armed", temporary=True)
        if self.ground_cal is not None or not self.gyro_cal.done:
            return Result(False, "calibration already running", temporary=True)
        kinds: dict[str, type[SixSideCalibration] | type[LevelCalibration]] = {
            "accel": SixSideCalibration, "level": LevelCalibration, "mag": MagCalibration}
        self.ground_cal = BaroCalibration(origin_alt_m) if sensor == "baro" else kinds[sensor]()
        self._declination_deg = declination_deg
        self._ground_cal_sensor = sensor
        self._publish_cal_events(self.ground_cal.start())
        self._publish_state()
        return OK

    def cancel_ground_calibration(self) -> Result:
        if self.ground_cal is not None:
            self._end_ground_calibration([("cancelled", "", (), -1, "")])
        return OK

    def _ground_calibration_step(self, imu: ImuSample | None, ax: float, ay: float, az: float,
                                 gyro: tuple[float, float, float] | None, mag: MagSample | None,
                                 baro: BaroSample | None = None, fix: PositionFix | None = None,
                                 now_s: float = NAN) -> None:
        cal = self.ground_cal
        assert cal is not None  # a step is run only while one is
        if self.commander.armed:
            self._end_ground_calibration([("failed", "", (), -1, "vehicle armed")])
            return
        if isinstance(cal, BaroCalibration):
            events = cal.update(now_s, None if baro is None else baro.pressure_pa, fix)
        elif imu is None:  # (only the baro's steps come without an IMU sample)
            raise ValueError("a ground calibration step without an IMU sample")
        elif isinstance(cal, MagCalibration):
            # The raw magnetometer (the fit replaces its calibration), the calibrated accelerometer for the sides.
            events = cal.update(imu.timestamp_s, ax, ay, az, gyro,
                                None if mag is None else (mag.x_ga, mag.y_ga, mag.z_ga))
        elif isinstance(cal, SixSideCalibration):
            # The raw sample: the fit replaces the present calibration, it does not correct it.
            events = cal.update(imu.timestamp_s, imu.accel_x, imu.accel_y, imu.accel_z)
        else:
            events = cal.update(imu.timestamp_s, ax, ay, az)
        if not cal.finished:
            self._publish_cal_events(events)
            return
        if cal.result is not None:
            try:
                if isinstance(cal, BaroCalibration):
                    self.p.set("CAL_BARO0_OFF", cal.result)
                elif isinstance(cal, MagCalibration):
                    offsets, w = cal.result
                    if not heading_check(offsets, w):
                        raise ValueError(f"mag calibration: an implausible fit (offsets {offsets}, soft iron {w})")
                    values = {**{f"CAL_MAG0_{a}OFF": o for a, o in zip("XYZ", offsets, strict=True)},
                              **{f"CAL_MAG0_{a}SCALE": k for a, k in zip("XYZ", w[:3], strict=True)},
                              **{f"CAL_MAG0_{a}ODIAG": k for a, k in zip("XYZ", w[3:], strict=True)}}
                    if math.isfinite(self._declination_deg):
                        values["ATT_MAG_DECL"] = self._declination_deg  # the origin's, from the world model
                    # The gyro's sensitivity, measured against the compass on the turns; an axis no side measured
                    # keeps its present scale. The turns were integrated through the present scales, so the new
                    # one multiplies them.
                    for a, k in zip("XYZ", cal.gyro_scales, strict=True):
                        if k is not None:
                            values[f"CAL_GYRO0_{a}SCALE"] = self.p[f"CAL_GYRO0_{a}SCALE"] * k
                    if cal.accel_alignment is not None:
                        values.update(self._accel_alignment_values(cal.accel_alignment))
                    if cal.gyro_alignment is not None:  # measured on samples already corrected by the present K
                        values.update(_alignment_params("CAL_GYRO0_M", cal.gyro_alignment, self._gyro_align))
                    self.p.set_many(values)
                elif isinstance(cal, SixSideCalibration):
                    offsets, scales = cal.result
                    self.p.set_many({**{f"CAL_ACC0_{a}OFF": o for a, o in zip("XYZ", offsets, strict=True)},
                                     **{f"CAL_ACC0_{a}SCALE": k for a, k in zip("XYZ", scales, strict=True)}})
                else:
                    roll, pitch = cal.result
                    self.p.set_many({"SENS_BOARD_X_OFF": math.degrees(roll), "SENS_BOARD_Y_OFF": math.degrees(pitch)})
            except ValueError as e:  # a result out of the parameters' ranges: nothing is stored
                events = [ev for ev in events if ev[0] != "done"] + [("failed", "", (), -1, str(e))]
        self._end_ground_calibration(events)

    def _accel_alignment_values(self, fit: tuple[float, ...]) -> dict[str, float]:
        """The new CAL_ACC0_M* and SENS_BOARD_X/Y_OFF from the magnetometer calibration's alignment fit.

        The fit was made on samples already corrected by the present K, so the new K is the fit times it. The level
        horizon measured the board's tilt with the accelerometer as it was: part of that tilt was the accelerometer's
        own (its cross-axis terms read gravity tilted, up to a degree, on a chip square on the airframe), and
        applied to the gyro and the compass it misaligned them by as much. So the level direction the accelerometer
        read is carried into the gyro's axes, and what is left of its tilt is the board's, for every sensor."""
        p = self.p
        roll, pitch = p["SENS_BOARD_X_OFF"] * DEG, p["SENS_BOARD_Y_OFF"] * DEG
        # The specific force the level calibration measured (its roll and pitch, as LevelCalibration reads them).
        f = (math.sin(pitch), -math.cos(pitch) * math.sin(roll), -math.cos(pitch) * math.cos(roll))
        fx, fy, fz = (sum(fit[3 * r + i] * f[i] for i in range(3)) for r in range(3))
        values = _alignment_params("CAL_ACC0_M", fit, self._accel_align)
        values["SENS_BOARD_X_OFF"] = math.degrees(math.atan2(-fy, -fz))
        values["SENS_BOARD_Y_OFF"] = math.degrees(math.atan2(fx, math.hypot(fy, fz)))
        return values

    def _end_ground_calibration(self, events: list[Event]) -> None:
        cal, self.ground_cal = self.ground_cal, None
        self._publish_cal_events(events)
        if isinstance(cal, BaroCalibration):
            # It never moved, so the attitude carries on; but the height does not: the new offset moves every baro
            # altitude by its change (17 Pa, 1.4 m on seed 0), and with the baro as the height reference the local z
            # of a vehicle on the ground read +1.4 m from then on, the altitude hold's target with it. So the
            # position filter starts afresh, its z = 0 formed again from the calibrated baro, as at start-up.
            self.position_estimator.reset()
            self._publish_state()
            return
        # The vehicle was turned over: the attitude forms again from the accelerometer, as at start-up, and the
        # position filter starts afresh from the next fix.
        self.attitude_filter.reset()
        self.gyro_bias.reset()
        self.tilt_monitor.reset()
        self.position_estimator.reset()
        self.attitude = None
        self._publish_state()

    def _publish_cal_events(self, events: list[Event]) -> None:
        t = self._time_s()
        for kind, side, sides, progress, detail in events:
            self.bus.publish(T_CALIBRATION, CalibrationEvent(t, self._ground_cal_sensor, kind, side, sides, progress,
                                                             detail))

    def _announce_estimate_loss(self, lp: LocalPosition) -> None:
        """An estimate that lapses in flight is news even where no failsafe acts on it (a landing without GPS goes
        on landing, level): once a flight each, as PX4's "... estimate invalid". Called armed, while an estimate is
        invalid or not yet seen valid (else there is nothing to add or say: the flight's every tick)."""
        lost = self._estimates_lost
        for flag, valid, what in (("xy", lp.xy_valid, "horizontal position"), ("z", lp.z_valid, "height")):
            if valid:
                self._estimates_seen.add(flag)
            elif flag in self._estimates_seen and flag not in lost:
                lost.add(flag)
                self._announce(f"Inflight: {what} estimate invalid")

    # What each failure leaves the vehicle with, for the operator (after PX4's "Inflight: ..." wording).
    _CONSEQUENCE = {"gyro": ", no rate sensor left", "accel": ", altitude and position lost",
                    "mag": ", heading from the gyro", "baro": ", not fused", "fix": ", not fused"}

    def _announce_sensor_failures(self) -> None:
        """Every sensor declared failed, once, as a STATUSTEXT-bound announcement. Called while any is."""
        failed = dict(self.sensor_checks.failed)
        for source, why in self.position_estimator.failures.items():
            failed.setdefault(source, why)
        for source, why in failed.items():
            if source in self._announced_failures:
                continue
            self._announced_failures.add(source)
            name = {"gyro": "gyro", "accel": "accelerometer", "mag": "compass", "baro": "barometer",
                    "fix": "GPS" if self._fix_is_gps else "vision position"}[source]
            when = "Inflight" if self.commander.armed else "Preflight Fail"
            self._announce(f"{when}: {name} {why}{self._CONSEQUENCE[source]}")

    def health(self) -> Health:
        """What the estimators say of themselves; the commander asks when it checks before arming."""
        now_s = self._last_tick_s
        imu_ok = math.isfinite(self._last_imu_arrival_s) and now_s - self._last_imu_arrival_s < 0.1
        attitude_ok = self.gyro_cal.done and self.attitude_filter.initialised and self.ground_cal is None
        failed = self.sensor_checks.failed
        bad = next((f"{name} {failed[key]}" for key, name in (("gyro", "gyro"), ("accel", "accelerometer"))
                    if key in failed), "")
        if imu_ok and bad:
            return Health(attitude_ok, False, bad)  # a chip declared failed does not fly again until it passes
        rate = self.imu_rate
        if imu_ok and rate.low:
            return Health(attitude_ok, False, f"rate {rate.rate_hz:.0f} Hz, expected {rate.nominal_hz:.0f} Hz")
        return Health(attitude_ok, imu_ok, "no samples" if not imu_ok else self._attitude_reason())

    def _attitude_reason(self) -> str:
        """Why the attitude is not usable yet, "" when it is."""
        cal = self.gyro_cal
        if self.ground_cal is not None:
            return f"{self._ground_cal_sensor} calibrating"
        if cal.done and self.attitude_filter.initialised:
            return ""
        if not cal.done and cal.refusal:
            return cal.refusal
        return "gyro calibrating" if not cal.done else "filter initialising"

    def _on_mode_or_arming_change(self) -> None:
        """Reset the controllers on arming, disarming and while on the ground; on a mode change in the
        air only the horizontal position controller: the altitude and rate integrators hold the trim
        (hover thrust, a CG offset) that the next mode needs as much (resetting them sagged 0.1 m)."""
        c = self.commander
        if self._armed and not c.armed:
            # A new flight checks its sensors afresh: what failed in this one is tried again (and re-declared if
            # it still fails once in the air).
            self.sensor_checks.reset()
            self.position_estimator.revive()
            self.gnss_heading.reset()
            self._announced_failures.clear()
            self._realigned = 0
            self.tilt_monitor.reset()  # a new flight judges its gyro afresh
            self._imu_rate_fault = False  # and runs its cascade every tick again (the rate monitor goes on judging)
            self.gyro_bias.fault = False
            self._estimates_seen.clear()
            self._estimates_lost.clear()
            self.motor_off.reset()
            if self.motor_failure.failed >= 0 or self.three_rotors.failed >= 0:  # a new flight trusts its motors again
                self.motor_failure.reset()
                self.three_rotors.reset()
                self._three_rotors_down = False
                self._yaw_given_up = False
                assert isinstance(self.mixer, Mixer)  # a motor failure is detected only with the built-ins
                self.mixer.yaw_enabled = True
                self.position_control.params_updated(self._position_params())
        if c.armed != self._armed or (c.landed and c.mode is not self._mode):
            self.reset_controllers()
        elif c.mode is not self._mode:
            self.position_control.reset()
            self._tilt_sp = (0.0, 0.0)
        self._mode, self._armed = c.mode, c.armed

    def reset_controllers(self) -> None:
        self.rate_control.reset()
        self.attitude_control.reset()
        self.position_control.reset()
        self.altitude_control.reset()
        self.mixer.reset()
        self._saturation = NO_SATURATION
        self._tilt_sp = (0.0, 0.0)

    def _control(self, now_s: float, demand: ModeOutput, att: AttitudeEstimate, pos: LocalPosition,
                 dt: float) -> MotorOutputs:
        traj, att_sp, rate_sp = demand
        bus = self.bus
        if traj is not None:
            self.trajectory_sp = traj
            bus.publish(T_TRAJECTORY_SP, traj)
            thrust = self._altitude(traj, att, pos, dt)
            if att_sp is None and rate_sp is None:
                pos_dt = self._position_step(dt)
                if pos_dt > 0.0:
                    if _finite(traj.x_m, traj.y_m) or _finite(traj.vx_m_s, traj.vy_m_s):
                        # The altitude loop's vertical demand (NaN: none) bounds the tilt (altitude first).
                        thrust_z = self.altitude_control.vertical_demand if math.isfinite(thrust) else NAN
                        self._tilt_sp = self.position_control.update(traj, pos, att.yaw_rad, pos_dt, thrust_z)
                    else:
                        self._tilt_sp = (0.0, 0.0)  # no horizontal demand: level (e.g. landing blind)
                yaw_rate = traj.yawspeed_rad_s if math.isfinite(traj.yawspeed_rad_s) else 0.0
                att_sp = make(AttitudeSetpoint, (now_s, self._tilt_sp[0], self._tilt_sp[1], traj.yaw_rad, yaw_rate,
                                                 thrust))
            elif att_sp is not None and math.isnan(att_sp.thrust):
                # (make, not _replace: a Python frame every tick of ALTITUDE)
                att_sp = make(AttitudeSetpoint, (att_sp.timestamp_s, att_sp.roll_rad, att_sp.pitch_rad, att_sp.yaw_rad,
                                                 att_sp.yaw_rate_rad_s, thrust))
            elif rate_sp is not None and math.isnan(rate_sp.thrust):
                rate_sp = make(RateSetpoint, (rate_sp.timestamp_s, rate_sp.roll_rad_s, rate_sp.pitch_rad_s,
                                              rate_sp.yaw_rad_s, thrust))
        if rate_sp is None:
            assert att_sp is not None  # a demand at the attitude if not at the rates (ModeOutput)
            if self._yaw_given_up:
                # Yaw given up after a motor failure: the heading is let go, and the turn flown is fed to the angle
                # loop, whose exact map then holds roll and pitch while the vehicle turns under them.
                att_sp = att_sp._replace(yaw_rad=NAN, yaw_rate_rad_s=att.yawspeed_rad_s)
            self.attitude_sp = att_sp
            bus.publish(T_ATTITUDE_SP, att_sp)
            rate_sp = self.attitude_control.update(att_sp, att)
        self.rate_sp = rate_sp
        bus.publish(T_RATE_SP, rate_sp)
        self.torque_sp = torque = self.rate_control.update(
            rate_sp, att.rollspeed_rad_s, att.pitchspeed_rad_s, att.yawspeed_rad_s, dt, self._saturation
        )
        bus.publish(T_TORQUE_SP, torque)
        self._thrust = torque.thrust
        if self._motor_check and not self._yaw_given_up:
            self._check_motors(now_s, att, pos)
        if self.three_rotors.failed >= 0:
            return self._fly_three_rotors(now_s, att, pos, torque.thrust)
        motors, saturation = self.mixer.mix(torque)
        if saturation is not self._saturation:  # (the mixer hands back the same object while nothing saturates)
            self._saturation = saturation
            self.altitude_control.set_saturation(saturation.thrust_pos, saturation.thrust_neg)
        return motors

    def _position_step(self, dt: float) -> float:
        """The position loop's turn: the time it integrates over, 0 when it is not its turn. Every POS_LOOP_HZ on
        the tick grid; in an IMU rate fault, at the first new sample a position period after its last run (the
        grid's ticks may all fall between samples), over the time since."""
        if not self._imu_rate_fault:
            return dt * self.pos_divider if self.tick % self.pos_divider == 0 else 0.0
        ticks = self.tick - self._pos_tick
        if ticks < self.pos_divider:
            return 0.0
        self._pos_tick = self.tick
        return ticks / self.loop_hz

    def _check_motors(self, now_s: float, att: AttitudeEstimate, pos: LocalPosition) -> None:
        """The motor failure detectors (FD_ACT_EN 1: a motor off; 2: also weak or stuck). A motor off (no thrust,
        MotorOffDetector on the angular acceleration the commands sent do not explain): the three rotors left fly
        the thrust axis with yaw let go (control/reduced_attitude.py) and the commander descends. With FD_ACT_EN 2,
        on the rate loop's trim, a motor weak or stuck: yaw is given up at once (the mixer and the angle loop), the
        tilt limited to FD_MOT_TILT, and the commander told (COM_ACT_FAIL_ACT)."""
        c, rc = self.commander, self.rate_control
        assert isinstance(rc, RateController) and isinstance(self.mixer, Mixer)  # _motor_check: the built-ins
        home = c.home
        height = home[2] - pos.z_m if home is not None and pos.z_valid else NAN
        in_air = c.armed and not c.landed
        m, fac = self.motors, self.mixer.thr_mdl_fac  # the commands sent last tick, as thrust fractions
        imu: ImuSample | None = self.bus.latest(T_IMU)
        thrusts = (thrust_from_command(m.m_fl, fac), thrust_from_command(m.m_fr, fac),
                   thrust_from_command(m.m_rr, fac), thrust_from_command(m.m_rl, fac))
        # Judged on the gyro and the accelerometer: not once either is declared failed (a stuck gyro's "unexplained"
        # acceleration named a motor off in the campaign's gyro STUCK rows; they crash either way, no rate sensor).
        declared = self.sensor_checks.failed
        trusted = "gyro" not in declared and "accel" not in declared
        off = self.motor_off.update(now_s, att.rollspeed_rad_s, att.pitchspeed_rad_s, thrusts, in_air and trusted,
                                    height, imu.accel_z if imu is not None else NAN)
        if off >= 0:
            self.three_rotors.engage(off)
            self._yaw_given_up = True
            self.position_control.params_updated(self._position_params())  # the failure's tilt limit
            c.motor_off(px4_motor(off))
            return
        if not self._trim_check:
            return
        failed = self.motor_failure.update(now_s, rc.roll.i_term, rc.pitch.i_term, in_air, height)
        if failed < 0:
            return
        self._yaw_given_up = True
        self.mixer.yaw_enabled = False
        rc.yaw.reset()
        self.position_control.params_updated(self._position_params())  # the failure's tilt limit
        # The paper's order goes round the frame, so the diagonal opposite is two places on.
        c.motor_failure(px4_motor(failed), px4_motor((failed + 2) % 4))

    def _fly_three_rotors(self, now_s: float, att: AttitudeEstimate, pos: LocalPosition, thrust: float) -> MotorOutputs:
        """A motor off: the reduced-attitude controller instead of the rate loop and the mixer, the collective the
        altitude loop's (what the pair left cannot give is its saturation). The thrust axis is held vertical, not
        steered to the position loop's tilt: about one diagonal the vehicle can turn one way only until it spins fast
        (control/reduced_attitude.py), and a tilt asked that way overshoots for good (measured on the mission leg:
        braking to a 14 deg roll rolled it to 77 deg). Level, it comes down where the velocity it had carries it.

        On the ground the motors go to idle at once: the touchdown's jolt (more than 2 g, where the descent on two
        rotors feels 0.8 g) or the height within 0.05 m of home (at 0.15 m, the legs 7 cm up, it fell the rest: 0.2-0.3
        m/s faster at the touchdown). The altitude loop still asks 0.6 or more there, which
        the pair alone could give only at full thrust: with one leg down it stood the vehicle up to 74 deg before
        it fell back (measured, offboard leg, seed 1); idle, the land detector sees the thrust low and disarms."""
        imu: ImuSample | None = self.bus.latest(T_IMU)
        if not self._three_rotors_down:
            home = self.commander.home
            low = pos.z_valid and home is not None and home[2] - pos.z_m < 0.05
            jolt = imu is not None and (imu.accel_x ** 2 + imu.accel_y ** 2 + imu.accel_z ** 2
                                        > (2.0 * GRAVITY_M_S2) ** 2)
            self._three_rotors_down = low or jolt
        if self._three_rotors_down:
            self._thrust = 0.0
            self._saturation = NO_SATURATION
            return MotorOutputs(now_s, 0.0, 0.0, 0.0, 0.0)
        nx, ny = thrust_direction_body(att.qw, att.qx, att.qy, att.qz, 0.0, 0.0, att.yaw_rad)
        t = self.three_rotors.update(nx, ny, att.rollspeed_rad_s, att.pitchspeed_rad_s, att.yawspeed_rad_s, thrust)
        given = 0.25 * (t[0] + t[1] + t[2] + t[3])
        self._saturation = MixerSaturation(thrust_pos=given < thrust - 1e-6, thrust_neg=given > thrust + 1e-6)
        self.altitude_control.set_saturation(self._saturation.thrust_pos, self._saturation.thrust_neg)
        assert isinstance(self.mixer, Mixer)  # a motor is judged off only with the built-ins (_motor_check)
        fac = self.mixer.thr_mdl_fac
        return MotorOutputs(now_s, command_from_thrust(t[0], fac), command_from_thrust(t[1], fac),
                            command_from_thrust(t[2], fac), command_from_thrust(t[3], fac))

    def _altitude(self, traj: TrajectorySetpoint, att: AttitudeEstimate, pos: LocalPosition, dt: float) -> float:
        if not (math.isfinite(traj.z_m) or math.isfinite(traj.vz_m_s)):
            return NAN
        return self.altitude_control.update(
            traj.z_m, pos.z_m, pos.vz_m_s, dt, traj.vz_m_s, att.roll_rad, att.pitch_rad, traj.az_m_s2
        )


@mypyc_attr(serializable=True)
class Commands:
    """The vehicle's side of ``VehicleCommands``: each request goes to its owner (the commander, a mode, the
    gyro calibration), and what it changed is on the bus when it returns (the commander's requests call
    back through ``Commander.on_change``; the others publish here)."""

    def __init__(self, vehicle: Vehicle) -> None:
        self._vehicle = vehicle
        self._commander = vehicle.commander
        # the result a requested gyro calibration replaces, for a cancel
        self._previous_gyro_cal: GyroCalResult | None = None

    # --- the commander's ---
    def arm(self, force: bool = False) -> Result:
        return self._commander.arm(force=force)

    def disarm(self, force: bool = False) -> Result:
        return self._commander.disarm(force=force)

    def set_mode(self, mode: FlightMode) -> Result:
        return self._commander.set_mode(mode)

    def takeoff(self, altitude_m: float = NAN) -> Result:
        return self._commander.takeoff(altitude_m)

    def land(self) -> Result:
        return self._commander.set_mode(FlightMode.LAND)

    def goto(self, x_m: float, y_m: float, z_m: float, yaw_rad: float = NAN) -> Result:
        return self._commander.goto(x_m, y_m, z_m, yaw_rad)

    def orbit(self, radius_m: float = NAN, velocity_m_s: float = NAN, yaw_behaviour: float = NAN,
              x_m: float = NAN, y_m: float = NAN, z_m: float = NAN) -> Result:
        return self._commander.orbit(radius_m, velocity_m_s, yaw_behaviour, x_m, y_m, z_m)

    def set_home(self, x_m: float, y_m: float, z_m: float) -> Result:
        return self._commander.set_home(x_m, y_m, z_m)

    def set_altitude_hold(self, on: bool) -> Result:
        return self._commander.set_altitude_hold(on)

    def set_cruise_speed(self, speed_m_s: float) -> Result:
        return self._commander.set_cruise_speed(speed_m_s)

    def gcs_link(self, now_s: float, last_seen_s: float) -> None:
        self._commander.gcs_link(now_s, last_seen_s)

    # --- the modes' ---
    def set_mission(self, mission: Mission) -> Result:
        if not isinstance(mission, Mission):
            return Result(False, f"not a mission: {type(mission).__name__}")
        mode = self._commander.modes[FlightMode.MISSION]
        mode.set_mission(mission)  # type: ignore[attr-defined]
        self._vehicle.bus.publish(T_MISSION_PLAN, mission)
        self._vehicle._publish_state()
        return OK

    def set_geofence(self, fence: Geofence) -> Result:
        if not isinstance(fence, Geofence):
            return Result(False, f"not a geofence: {type(fence).__name__}")
        return self._commander.set_geofence(fence)

    def set_rally_points(self, points: Iterable[RallyPoint]) -> Result:
        points = tuple(points)
        if not all(isinstance(p, RallyPoint) and _finite(p.x_m, p.y_m) for p in points):
            return Result(False, "rally points must be RallyPoints with a finite north and east")
        return self._commander.set_rally_points(points)

    def set_mission_current(self, seq: int) -> Result:
        mode = self._commander.modes[FlightMode.MISSION]
        count = len(mode.runner.mission)  # type: ignore[attr-defined]
        if not 0 <= seq < count:
            return Result(False, f"no mission item {seq}: the mission has {count} items")
        mode.set_current(seq)  # type: ignore[attr-defined]
        self._vehicle._publish_state()
        return OK

    def set_offboard_setpoint(self, setpoint: object, now_s: float) -> Result:  # (checked: the edge's input)
        if not isinstance(setpoint, (TrajectorySetpoint, AttitudeSetpoint, RateSetpoint)):
            return Result(False, f"not a setpoint: {type(setpoint).__name__}")
        self._commander.modes[FlightMode.OFFBOARD].set_setpoint(setpoint, now_s)  # type: ignore[attr-defined]
        self._vehicle._publish_state()  # pre-arm and the rates-only flag may follow the setpoint
        return OK

    def set_follow_target(self, fix: FollowTargetFix) -> Result:
        if not isinstance(fix, FollowTargetFix):
            return Result(False, f"not a follow-target fix: {type(fix).__name__}")
        values = fix[1:]
        if not all(math.isfinite(v) or math.isnan(v) for v in values) or not math.isfinite(fix.timestamp_s):
            return Result(False, "follow-target fix: fields must be finite (NaN: not known)")
        if math.isnan(fix.x_m) != math.isnan(fix.y_m) or math.isnan(fix.vx_m_s) != math.isnan(fix.vy_m_s):
            return Result(False, "follow-target fix: give x and y (and vx and vy) together")
        if all(math.isnan(v) for v in values):
            return Result(False, "follow-target fix: neither a position nor a velocity")
        self._commander.modes[FlightMode.FOLLOW_TARGET].set_fix(fix)  # type: ignore[attr-defined]
        return OK

    def set_manual(self, manual: ManualControl) -> Result:
        self._vehicle.set_manual(manual)
        self._vehicle._publish_state()  # pre-arm follows the sticks (throttle low, sticks present)
        return OK

    # --- the gyro calibration's ---
    def start_gyro_calibration(self, duration_s: float, max_dev_rad_s: float) -> Result:
        if not (math.isfinite(duration_s) and duration_s >= 0.0 and math.isfinite(max_dev_rad_s)
                and max_dev_rad_s > 0.0):
            return Result(False, f"gyro calibration: {duration_s:g} s, {max_dev_rad_s:g} rad/s is no still window")
        cal = self._vehicle.gyro_cal
        cal.configure(duration_s, max_dev_rad_s)
        self._previous_gyro_cal = cal.recalibrate()
        self._vehicle._publish_state()
        return OK

    def cancel_gyro_calibration(self) -> Result:
        previous, self._previous_gyro_cal = self._previous_gyro_cal, None
        if previous is not None:
            self._vehicle.gyro_cal.restore(previous)  # as PX4 keeps its old offsets
        self._vehicle._publish_state()
        return OK

    # --- the ground calibrations' ---
    def start_accel_calibration(self) -> Result:
        return self._vehicle.start_ground_calibration("accel")

    def start_level_calibration(self) -> Result:
        return self._vehicle.start_ground_calibration("level")

    def start_mag_calibration(self, declination_deg: float = NAN) -> Result:
        return self._vehicle.start_ground_calibration("mag", declination_deg)

    def start_baro_calibration(self, origin_alt_m: float) -> Result:
        return self._vehicle.start_ground_calibration("baro", origin_alt_m=origin_alt_m)

    def cancel_calibration(self) -> Result:
        return self._vehicle.cancel_ground_calibration()
