"""Lockstep software-in-the-loop: JSBSim, the sensor models and the flight stack in one process.

One tick: the sensors sample the simulator's state at time t, the vehicle computes its motor
commands, JSBSim integrates them to t + 1/LOOP_HZ, the simulated clock follows. Nothing waits on
the wall clock unless pacing is asked for, so a run is as fast as the CPU allows and, for a given
seed, bit-identical every time.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

from autopilot.core.clock import SimClock
from autopilot.core.commands import Result
from autopilot.core.failures import OK, T_FAILURE, FailureInjected, describe
from autopilot.core.geomag import declination_deg
from autopilot.core.messages import SEVERITY_INFO, SEVERITY_WARNING, Announcement, MotorOutputs, VehicleTruth
from autopilot.core.params import Params
from autopilot.core.slots import Factory
from autopilot.core.topics import T_ANNOUNCEMENT, T_BATTERY, T_CALIBRATION, T_TRUTH, Readings
from autopilot.runtime.loop import Loop
from autopilot.runtime.plugins import chosen as chosen_plugins
from autopilot.runtime.plugins import resolve as resolve_plugins
from autopilot.sim.airframe import NOMINAL, Airframe
from autopilot.sim.battery import LipoBattery
from autopilot.sim.failures import SimFailures
from autopilot.sim.handling import Handling
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN, JSBSimQuad
from autopilot.sim.sensors import DEFAULT_GRADE, SensorSuite, sensor_grade
from autopilot.sim.wind import GustyWind
from autopilot.sim.world import build_world
from autopilot.vehicle import Vehicle

if TYPE_CHECKING:
    from autopilot.core.messages import CalibrationEvent

# The height reference (EKF2_HGT_REF) a position profile is flown with when nobody chose one: motion capture is
# the vision source, and with 2 cm of white noise and no drift it is a better height than the baro (0.2 m of noise
# and a 0.01 m/sqrt(s) drift: 6 cm in the 40 s of the altitude experiment), so a mocap vehicle is set up as PX4's
# are for motion capture, with vision as the reference. GPS keeps the table's default, the baro: its 1.5 m
# vertical wander is worse than the baro's. Applied by ``Sil`` when it makes its own parameters and by
# ``autopilot sil`` when the state file does not set it: a value someone chose always wins.
PROFILE_HGT_REF = {"mocap": 3}


def profile_params(profile: str) -> Params:
    """Fresh parameters (no state file) as a ``profile`` vehicle is flown: the table, and the profile's height
    reference."""
    params = Params()
    if profile in PROFILE_HGT_REF:
        params.set("EKF2_HGT_REF", PROFILE_HGT_REF[profile])
    return params


class SimSensors:
    """The vehicle's sensor source in SIL: the sensor models read the simulator's current state."""

    def __init__(self, sim: JSBSimQuad, suite: SensorSuite, handling: Handling | None = None) -> None:
        self.sim = sim
        self.suite = suite
        self.handling = handling  # the hands that may hold the airframe on a side (ground calibrations)
        self.truth: VehicleTruth = sim.truth()

    def read(self, now_s: float) -> Readings:
        truth = self.truth if self.handling is None else self.handling.apply(self.truth)
        return self.suite.sample(truth)  # (the suite's SensorReadings are Readings)


class SimMotors:
    """The vehicle's motor sink in SIL: holds the commands for the next physics step."""

    def __init__(self) -> None:
        self.motors = MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0)

    def write(self, motors: MotorOutputs) -> None:
        self.motors = motors


class SilFailures:
    """The SIL's ``autopilot.core.failures.FailureInjector``: failures of the simulated world (``SimFailures``:
    the sensor models, the battery's reading, the motor commands before JSBSim), while SYS_FAILURE_EN is 1.

    Each accepted injection is published on ``T_FAILURE`` and announced in PX4's words ("Failure injection: gyro
    off"), so the console, STATUSTEXT and the flight log all have it, whoever asked (MAVLink, a scenario, a test).
    """

    def __init__(self, loop: Sil, world: SimFailures) -> None:
        self._loop = loop
        self.world = world

    def supports(self, unit: int, kind: int) -> bool:
        return self.world.supports(unit, kind)

    def signal_lost(self, unit: int) -> bool:
        return self.world.signal_lost(unit)

    def inject(self, unit: int, kind: int, instance: int) -> Result:
        loop = self._loop
        if not int(loop.params["SYS_FAILURE_EN"]):
            return Result(False, "Failure injection is disabled (SYS_FAILURE_EN 0)")
        result = self.world.inject(unit, kind, instance)
        if result.ok:
            now_s = loop.now_s
            loop.bus.publish(T_FAILURE, FailureInjected(now_s, unit, kind, instance))
            severity = SEVERITY_INFO if kind == OK else SEVERITY_WARNING
            loop.bus.publish(T_ANNOUNCEMENT, Announcement(now_s, describe(unit, kind, instance), severity))
        return result


class Sil(Loop):
    """The SIL backend: one tick is the vehicle's, then JSBSim integrates its motor commands over the tick."""

    IDLE_POLL_S = 0.0005
    # A paced run with nothing arriving wakes once per PACE_BATCH_S of wall time and runs the ticks then due back
    # to back (4 at LOOP_HZ 250), instead of waking for every tick: each wake-up finds the caches cold and the CPU
    # clocked down, so a lone tick cost ~4x a lockstep one, and the hover a fifth of a core. Physics is lockstep,
    # so the vehicle cannot tell; simulated time lags the wall clock by at most this (half on average), and a
    # packet still wakes the loop at once. Longer batches save more (measured, in-process hover with a link: 0 ms
    # 18 %, 8 ms 16 %, 16 ms 11 %, 32 ms 7 % of a core, on a busy machine; `autopilot sil` hovering with a pymavlink
    # ground station, as tools.bench section 9, three runs each, load 3-4: 16 ms 9.1-9.5 %, 32 ms 7.0-7.2 %) but the
    # telemetry a ground station sees then lags by up to the batch and leaves in bursts: a batch is never longer than
    # the links allow (``burst_limits``: the MAVLink server's is half its fastest stream's period), so no stream has
    # two messages in one burst and none leaves more than half its period late (PX4's ground-station streams,
    # fastest ATTITUDE at 15 Hz: 32 ms; a client asking for ATTITUDE at 50 Hz gets 10 ms batches). The hardware
    # scheduler (real IMU timing) and HIL (the simulator drives the steps) never batch.
    PACE_BATCH_S = 0.032

    def __init__(
        self,
        params: Params | None = None,
        seed: int = 0,
        position_profile: str = "mocap",
        wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        physics_hz: int = 1000,
        origin: tuple[float, float, float] = PX4_SITL_ORIGIN,
        ideal_sensors: bool = False,
        sensors: str = DEFAULT_GRADE,
        plugins: Mapping[str, str | Factory] | None = None,
        airframe: Airframe = NOMINAL,
        gusts: float = 0.0,
    ) -> None:
        """``sensors``: the sensor grade (``autopilot.sim.sensors.SENSOR_GRADES``: ideal, legacy, datasheet,
        calibrated); ``ideal_sensors`` is the grade ideal. ``plugins``: slot -> plug-in name
        (``autopilot.runtime.plugins``), e.g. ``{"attitude_estimator": "mahony"}``, or a factory taking the
        parameters (a class of the caller's own, unregistered); PluginError if one cannot
        fly. ``airframe``: the vehicle JSBSim flies (``autopilot.sim.airframe``; the flight stack keeps its nominal
        tuning). ``gusts``: Dryden turbulence on top of ``wind_ned_m_s`` at this multiple of the standard's
        intensity for that wind (0: steady wind)."""
        factories = resolve_plugins(plugins)  # before the simulator is built: a bad name costs nothing
        params = params if params is not None else profile_params(position_profile)
        loop_hz = int(params["LOOP_HZ"])
        self.origin = origin
        self.clock = SimClock()
        self.sensor_grade = "ideal" if ideal_sensors else sensors
        self.sim, self.suite = build_world(loop_hz, seed, position_profile, wind_ned_m_s, physics_hz, origin,
                                           sensors=self.sensor_grade, airframe=airframe)
        self.airframe = airframe
        self.wind = GustyWind(wind_ned_m_s, seed, intensity=gusts) if gusts > 0.0 else None
        self.sensors = SimSensors(self.sim, self.suite)
        self.motors = SimMotors()
        super().__init__(Vehicle(params, self.sensors, self.motors, plugins=factories), params)
        self.plugins = chosen_plugins(plugins)
        # The person who turns the airframe for the ground calibrations (MAVLink MAV_CMD_USER_1, scenarios, tests).
        self.handling = self.sensors.handling = Handling(self.bus, seed)
        self.battery = LipoBattery()  # drained by the motor commands; published for the MAVLink server
        # Failures of the simulated world, injected on request (MAV_CMD_INJECT_FAILURE, scenarios, tests).
        self.faults = SimFailures(self.suite, seed, origin)
        self.failures = SilFailures(self, self.faults)
        # The longest burst each sender of timed messages allows a paced run's batch, in simulated seconds (assemble
        # adds the MAVLink server's, ``MavlinkServer.burst_limit_s``); asked before every wait, as rates can change.
        self.burst_limits: list[Callable[[], float]] = []
        if sensor_grade(self.sensor_grade).calibrate:
            self.calibration_report = calibrate_on_the_ground(self)

    @property
    def now_s(self) -> float:
        return self.clock.now()

    @property
    def truth(self) -> VehicleTruth:
        return self.sensors.truth

    def step(self) -> VehicleTruth:
        self.tick(self.clock.now())
        return self.sensors.truth

    def after_tick(self, now_s: float, motors: MotorOutputs) -> None:
        faults = self.faults
        motors = faults.motors.apply(motors)  # what the failed motors make of the vehicle's commands
        self.battery.update(now_s, motors, self.dt_s)
        self.bus.publish(T_BATTERY, faults.battery.apply(self.battery.state()))
        if self.wind is not None:
            self.sim.set_wind(*self.wind.step(self.dt_s))
        self.sensors.truth = truth = self.sim.step(motors, self.dt_s)
        handling = self.handling
        self.bus.publish(T_TRUTH, truth if not handling.held else handling.apply(truth))
        self.clock.advance(self.dt_s)

    def run_paced(
        self,
        seconds: float | None = None,
        speed: float = 1.0,
        stop: Callable[[], bool] = lambda: False,
        wall_clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        batch_s: float | None = None,
    ) -> None:
        """Step in time with the wall clock at ``speed`` times real time (for a ground station watching).

        Between ticks it sleeps on the links' sockets (``select``) until ticks are due or a packet arrives, and
        then runs the ``idle`` callbacks (the MAVLink links), so a ground station's request is answered within
        about a millisecond, not at the next tick. With nothing arriving it sleeps until ``batch_s`` of wall time
        (default ``PACE_BATCH_S``, never longer than ``burst_limits`` allow; 0: every tick on its own) are due and
        runs those ticks back to back; after a packet the ticks already due run at once and the next one on time. A
        link without a descriptor is polled every ``IDLE_POLL_S`` instead.
        """
        batch_s = self.PACE_BATCH_S if batch_s is None else batch_s
        tick_wall_s = self.dt_s / speed
        limits = self.burst_limits
        start_wall, start_sim = wall_clock(), self.now_s
        last_wake = -math.inf
        while not stop() and (seconds is None or self.now_s - start_sim < seconds):
            self.step()
            due = start_wall + (self.now_s - start_sim) / speed  # the next tick's wall time
            if due <= wall_clock():
                continue  # late already (the rest of a batch, or an overrun): no waiting
            burst_s = batch_s
            for limit in limits:
                burst_s = min(burst_s, limit() / speed)
            # How late the first tick of a batch may run: then the batch's last tick is due.
            wake = due + max(0.0, burst_s - tick_wall_s)
            while (wait := wake - wall_clock()) > 0:
                fds = self._wake_fds() if self.wake_fds else None  # idle callbacks with no descriptors: poll
                if fds is None or not self.idle:
                    for poll in self.idle:
                        poll(self.now_s)
                    sleep(min(wait, self.IDLE_POLL_S) if self.idle else wait)
                    continue
                if not select.select(fds, (), (), wait)[0]:
                    continue  # the batch is due
                # A socket can stay readable with nothing to take (a TCP peer gone): wake no more often than the
                # old polling did.
                if (gap := wall_clock() - last_wake) < self.IDLE_POLL_S:
                    sleep(self.IDLE_POLL_S - gap)
                last_wake = wall_clock()
                for poll in self.idle:
                    poll(self.now_s)
                # Awake anyway: what the request changed reaches the vehicle with the next tick, on time.
                wake = due

    def _wake_fds(self) -> list[int] | None:
        fds: list[int] = []
        for source in self.wake_fds:
            more = source()
            if more is None:
                return None
            fds.extend(more)
        return fds


def calibrate_on_the_ground(sil: Sil, timeout_s: float = 180.0) -> dict[str, float]:
    """The product's own ground calibrations, as a person does them before a first flight: the accelerometer on
    its six sides, the level horizon, then the magnetometer (six sides turned about the vertical; the declination
    at the origin from the world magnetic model), with a GNSS the barometer, and the gyro last, asked through the
    command interface with the simulated hands turning the airframe (``Sil.handling`` in auto). Returns what was stored;
    raises if a calibration fails. The clock runs on (a minute or two): the flight that follows starts later, with
    a warmer board, as a real one would."""
    from autopilot.core.params import BY_NAME

    events: list[CalibrationEvent] = []
    unsubscribe = sil.bus.subscribe(T_CALIBRATION, events.append)
    hands = sil.handling
    try:
        hands.set_auto(True)
        c = sil.vehicle.commander
        if not sil.run_until(lambda: c.prearm_check().ok, timeout_s=30.0):
            raise RuntimeError(f"ground calibration: the vehicle never became ready ({c.prearm_check().reason})")
        decl = declination_deg(sil.origin[0], sil.origin[1])
        for name, start in (("accel", sil.commands.start_accel_calibration),
                            ("level", sil.commands.start_level_calibration),
                            ("mag", lambda: sil.commands.start_mag_calibration(decl)),
                            *((("baro", lambda: sil.commands.start_baro_calibration(sil.origin[2])),)
                              if sil.suite.position.config.num_sats > 0 else ())):
            result = start()
            if not result.ok:
                raise RuntimeError(f"{name} calibration refused: {result.reason}")
            if not sil.run_until(lambda: bool(events) and events[-1].kind in ("done", "failed", "cancelled"),
                                 timeout_s):
                raise RuntimeError(f"{name} calibration did not end in {timeout_s} s")
            if events[-1].kind != "done":
                raise RuntimeError(f"{name} calibration {events[-1].kind}: {events[-1].detail}")
            events.clear()
            # Back on its legs, and a second's rest, before the next one (the level horizon needs it level).
            sil.run_until(lambda: not hands.held, timeout_s=10.0)
            sil.run_for(1.0)
        # Last the gyro, still on its legs, as QGroundControl's sensor page offers it: the start-up bias is a minute
        # or two old by now and the board has warmed, which moves the MPU-6050's zero-rate output (0.08 deg/s per
        # C): seed 1 flew the rate step 0.39 deg/s off with its power-on bias.
        result = sil.commands.start_gyro_calibration(sil.params["CAL_GYRO_TIME"], sil.params["CAL_GYRO_MAXDEV"])
        if not result.ok:
            raise RuntimeError(f"gyro calibration refused: {result.reason}")
        if not sil.run_until(lambda: sil.vehicle.gyro_cal.done, timeout_s=30.0):
            raise RuntimeError(f"gyro calibration did not end in 30 s ({sil.vehicle.gyro_cal.refusal})")
        sil.run_until(lambda: c.prearm_check().ok, timeout_s=30.0)
    finally:
        hands.set_auto(False)
        unsubscribe()
    kept = ("CAL_ACC0_", "CAL_GYRO0_", "CAL_MAG0_", "CAL_BARO0_", "SENS_BOARD_")
    names = [n for n in BY_NAME if n.startswith(kept) or n == "ATT_MAG_DECL"]
    return {n: sil.params[n] for n in names}
