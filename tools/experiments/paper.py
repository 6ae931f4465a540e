"""The paper's five experiments (its figures 6-10), flown in lockstep SIL with Madgwick in the loop.

Each ``run_*`` flies one experiment on a fresh ``Sil`` and returns a ``Flight``: the recorded time
series and the figures of merit. The seed's coordinates are (x, y) with altitude up, x east and y north
(Gazebo's ENU); ``enu_to_ned`` converts them for our NED API.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from autopilot.core.messages import FlightMode, ManualControl
from autopilot.runtime.scenario import waypoints_mission
from autopilot.runtime.sil import Sil, profile_params
from autopilot.sim.airframe import NOMINAL, Airframe
from autopilot.sim.sensors import DEFAULT_GRADE
from tools.experiments import metrics

DEG = 180.0 / math.pi
HOVER_ALT_M = 2.5
# The paper's square, seed coordinates (x east, y north), flown from (0, 0).
SQUARE_ENU = [(2.0, 2.0), (-2.0, 2.0), (-2.0, -2.0), (2.0, -2.0), (2.0, 2.0)]

# name: (unit, the paper's figure, must, goal)
TARGETS = {
    "roll_rate_step": ("deg/s", 0.2, 0.2, 0.1),
    "roll_angle_step": ("deg", 0.35, 0.35, 0.15),
    "position_hold": ("m", 0.4, 0.4, 0.1),
    "altitude_hold": ("m", 0.05, 0.05, 0.02),
    "square_trajectory": ("m", math.nan, 0.5, 0.2),  # cross-track error
}


def enu_to_ned(x_east: float, y_north: float, up: float = 0.0) -> tuple[float, float, float]:
    return (y_north, x_east, -up)


@dataclass(frozen=True)
class Setup:
    """What else a flight is flown with: the airframe JSBSim flies (the flight stack is not told), gusts on the
    wind (``Sil``'s ``gusts``), parameters changed from the table (e.g. ATT_ACC_COMP, ATT_BETA), and ``sil``: a
    vehicle already built (and, for the calibrated grade, already through its ground calibrations) to fly on
    instead of a new one; ``params`` are then set on it as a ground station would, before the flight; ``plugins``
    the plug-ins a new one flies."""

    airframe: Airframe = NOMINAL
    gusts: float = 0.0
    params: Mapping[str, float] = field(default_factory=dict)
    sil: Sil | None = None
    plugins: Mapping[str, str] | None = None  # slot -> plug-in name (autopilot.runtime.plugins); None: built-ins


@dataclass
class Flight:
    name: str
    t: np.ndarray
    series: dict[str, np.ndarray]  # name -> values, same length as t
    figures: dict[str, float] = field(default_factory=dict)
    hold: tuple[float, float] = (0.0, 0.0)  # the hold segment [start, end] the steady state is read from


class Recorder:
    """Samples named quantities every tick while recording."""

    def __init__(self, sil: Sil, probes: dict) -> None:
        self.sil, self.probes = sil, probes
        self.rows: list[tuple] = []
        sil.services.append(self._sample)
        self.on = False

    def _sample(self, now_s: float) -> None:
        if self.on:
            self.rows.append((now_s, *(probe() for probe in self.probes.values())))

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        a = np.array(self.rows, dtype=float)
        return a[:, 0], {name: a[:, i + 1] for i, name in enumerate(self.probes)}


PAPER_CRUISE_M_S = 2.0  # the speed the paper's square was flown at (the table's default until PX4's 5 m/s)


def _new_sil(seed: int, profile: str, wind: tuple[float, float, float], sensors: str = DEFAULT_GRADE,
             setup: Setup | None = None) -> Sil:
    # Explicitly the profile's height reference: vision (EKF2_HGT_REF=3) for motion capture, whose 2 cm beat the
    # baro's drift (with the baro as reference the altitude experiment's error was 0.059 m, not 0.008 m); the
    # table's default, the baro, for GPS. The paper's square speed, not PX4's 5 m/s default, unless the setup says.
    setup = setup or Setup()
    if setup.sil is not None:
        sil = setup.sil
        sil.params.set("MPC_XY_CRUISE", PAPER_CRUISE_M_S)
        for name, value in setup.params.items():
            sil.params.set(name, value)
        return sil
    params = profile_params(profile)
    params.set("MPC_XY_CRUISE", PAPER_CRUISE_M_S)
    for name, value in setup.params.items():
        params.set(name, value)
    return Sil(params, seed=seed, position_profile=profile, wind_ned_m_s=wind, sensors=sensors,
               airframe=setup.airframe, gusts=setup.gusts, plugins=setup.plugins)


def _hover(sil: Sil, alt_m: float = HOVER_ALT_M, settle_s: float = 5.0) -> None:
    """Start-up (gyro calibration, filter init), arm, take off, and settle in HOLD."""
    c = sil.vehicle.commander
    if not sil.run_until(lambda: c.prearm_check().ok, 10.0):
        raise RuntimeError(f"pre-arm checks never passed: {c.prearm_check().reason}")
    for result in (c.arm(), c.takeoff(alt_m)):
        if not result.ok:
            raise RuntimeError(result.reason)
    if not sil.run_until(lambda: c.mode.name is FlightMode.HOLD, 20.0):
        raise RuntimeError("take-off did not finish")
    sil.run_for(settle_s)


def _sticks(sil: Sil, roll=0.0, pitch=0.0, yaw=0.0, throttle=0.5) -> None:
    sil.vehicle.set_manual(ManualControl(sil.now_s, roll, pitch, yaw, throttle))


class _StickHold:
    """Keeps the sticks fresh every tick (a transmitter repeats its frames)."""

    def __init__(self, sil: Sil) -> None:
        self.sil = sil
        self.roll = 0.0
        sil.services.append(self)

    def __call__(self, now_s: float) -> None:
        _sticks(self.sil, roll=self.roll)


def _step_figures(t, value, setpoint, hold, band_abs) -> dict[str, float]:
    window = (hold[0] - 1.0, hold[1])
    return {
        "overshoot_pct": metrics.overshoot(t, value, setpoint, window),
        "rise_time_s": metrics.rise_time(t, value, setpoint, window),
        "settling_time_s": metrics.settling_time(t, value, setpoint, window, band_abs=band_abs),
    }


def _roll_stick_step(name: str, sil: Sil, mode: FlightMode, stick: float, hold_s: float, probes, band_abs: float,
                     altitude_hold: bool = False) -> Flight:
    """Hover, switch to a stick mode, hold the roll stick at ``stick`` for ``hold_s``, centre it again."""
    c = sil.vehicle.commander
    _hover(sil)
    sticks = _StickHold(sil)
    sticks(sil.now_s)
    results = [c.set_mode(mode)] + ([c.set_altitude_hold(True)] if altitude_hold else [])
    for result in results:
        if not result.ok:
            raise RuntimeError(result.reason)
    rec = Recorder(sil, probes)
    rec.on = True
    sil.run_for(2.0)
    t0 = sil.now_s
    sticks.roll = stick
    sil.run_for(hold_s)
    t1 = sil.now_s
    sticks.roll = 0.0
    sil.run_for(1.5)
    rec.on = False
    c.set_mode(FlightMode.HOLD)  # level out again
    t, s = rec.arrays()
    flight = Flight(name, t, s, hold=(t0, t1))
    flight.figures["steady_state_error"] = metrics.steady_state_error(t, s["truth"], s["setpoint"], (t0, t1))
    flight.figures.update(_step_figures(t, s["truth"], s["setpoint"], (t0, t1), band_abs=band_abs))
    return flight


def run_roll_rate_step(seed=0, profile="mocap", wind=(0.0, 0.0, 0.0), sensors=DEFAULT_GRADE, setup=None,
        rate_dps=5.0, hold_s=7.0) -> Flight:
    """Figure 6: rate stabilisation (acro, altitude hold on), a roll-rate step held ``hold_s``.

    The rate is small because a held roll rate keeps rolling: 5 deg/s for 7 s ends at 35 deg of bank.
    """
    sil = _new_sil(seed, profile, wind, sensors, setup)
    v = sil.vehicle
    probes = {
        "setpoint": lambda: v.rate_sp.roll_rad_s * DEG,
        "truth": lambda: sil.truth.p_rad_s * DEG,
        "estimate": lambda: v.attitude.rollspeed_rad_s * DEG,
    }
    stick = rate_dps / sil.params["MC_ACRO_R_MAX"]
    return _roll_stick_step("roll_rate_step", sil, FlightMode.ACRO, stick, hold_s, probes, 0.2, altitude_hold=True)


def run_roll_angle_step(seed=0, profile="mocap", wind=(0.0, 0.0, 0.0), sensors=DEFAULT_GRADE, setup=None,
        angle_deg=10.0, hold_s=10.0) -> Flight:
    """Figure 7: angle stabilisation (altitude mode), a roll-angle step held ``hold_s``."""
    sil = _new_sil(seed, profile, wind, sensors, setup)
    v = sil.vehicle
    probes = {
        "setpoint": lambda: v.attitude_sp.roll_rad * DEG,
        "truth": lambda: sil.truth.roll_rad * DEG,
        "estimate": lambda: v.attitude.roll_rad * DEG,
    }
    stick = angle_deg / sil.params["MPC_MAN_TILT_MAX"]
    return _roll_stick_step("roll_angle_step", sil, FlightMode.ALTITUDE, stick, hold_s, probes, 0.35)


def _position_probes(sil: Sil, target) -> dict:
    v = sil.vehicle
    return {
        "x_setpoint": lambda: target()[0],
        "y_setpoint": lambda: target()[1],
        "x_truth": lambda: sil.truth.x_m,
        "y_truth": lambda: sil.truth.y_m,
        "x_estimate": lambda: v.local_position.x_m,
        "y_estimate": lambda: v.local_position.y_m,
        "alt_truth": lambda: -sil.truth.z_m,
    }


def run_position_hold(seed=0, profile="mocap", wind=(0.0, 0.0, 0.0), sensors=DEFAULT_GRADE, setup=None,
        hold_s=20.0) -> Flight:
    """Figure 8: position hold, from (0, 0) to (2, 2) (seed coordinates) at 2.5 m."""
    sil = _new_sil(seed, profile, wind, sensors, setup)
    c = sil.vehicle.commander
    _hover(sil)
    hold = c.modes[FlightMode.HOLD]
    rec = Recorder(sil, _position_probes(sil, lambda: hold.target))
    rec.on = True
    sil.run_for(2.0)
    t0 = sil.now_s
    n, e, _ = enu_to_ned(2.0, 2.0)
    if not (r := c.goto(n, e, -HOVER_ALT_M)).ok:
        raise RuntimeError(r.reason)
    sil.run_for(hold_s)
    t1 = sil.now_s
    rec.on = False
    t, s = rec.arrays()
    flight = Flight("position_hold", t, s, hold=(t0, t1))
    dist = np.hypot(s["x_truth"] - s["x_setpoint"], s["y_truth"] - s["y_setpoint"])
    flight.figures["steady_state_error"] = metrics.steady_state_error(t, dist, np.zeros_like(dist), (t0, t1))
    flight.figures.update(_step_figures(t, s["x_truth"], s["x_setpoint"], (t0, t1), band_abs=0.1))
    return flight


def run_square_trajectory(seed=0, profile="mocap", wind=(0.0, 0.0, 0.0), sensors=DEFAULT_GRADE, setup=None,
        hold_s=8.0) -> Flight:
    """Figure 9: fly through the paper's square from (0, 0), the seed's trajectory algorithm."""
    sil = _new_sil(seed, profile, wind, sensors, setup)
    c = sil.vehicle.commander
    _hover(sil)
    points = [enu_to_ned(x, y, HOVER_ALT_M) for x, y in SQUARE_ENU]
    mission = c.modes[FlightMode.MISSION]
    mission.set_mission(waypoints_mission(points))
    traj = mission.runner.trajectory
    rec = Recorder(sil, _position_probes(sil, lambda: traj.target))
    rec.on = True
    start = (sil.truth.x_m, sil.truth.y_m)
    if not (r := c.set_mode(FlightMode.MISSION)).ok:
        raise RuntimeError(r.reason)
    t0 = sil.now_s
    if not sil.run_until(lambda: mission.runner.finished, 120.0):
        raise RuntimeError("the square mission did not finish in 120 s")
    t_done = sil.now_s
    sil.run_for(hold_s)
    t1 = sil.now_s
    rec.on = False
    t, s = rec.arrays()
    flight = Flight("square_trajectory", t, s, hold=(t_done, t1))
    fly = (t >= t0) & (t <= t_done)
    ct = metrics.cross_track_error(s["x_truth"][fly], s["y_truth"][fly], [p[:2] for p in points], start)
    after = t >= t0  # the hold after the mission included: the last point is reached as it finishes
    track = np.column_stack([s["x_truth"][after], s["y_truth"][after]])
    last = points[-1]
    dist = np.hypot(s["x_truth"] - last[0], s["y_truth"] - last[1])
    flight.figures.update({
        "steady_state_error": ct.max_m,
        "final_hold_error_m": metrics.steady_state_error(t, dist, np.zeros_like(dist), (t_done, t1)),
        "max_cross_track_m": ct.max_m,
        "rms_cross_track_m": ct.rms_m,
        "all_points_passed": float(metrics.all_points_passed(track, [p[:2] for p in points],
                                                             sil.params["NAV_ACC_RAD"])),
        "mission_time_s": t_done - t0,
    })
    flight.series["path"] = np.array([start] + [p[:2] for p in points])  # not a time series
    return flight


def run_altitude_hold(seed=0, profile="mocap", wind=(0.0, 0.0, 0.0), sensors=DEFAULT_GRADE, setup=None,
        step_m=1.0, hold_s=15.0) -> Flight:
    """Figure 10: altitude hold (altitude mode), a 1 m step of the held altitude."""
    sil = _new_sil(seed, profile, wind, sensors, setup)
    v, c = sil.vehicle, sil.vehicle.commander
    _hover(sil)
    _StickHold(sil)(sil.now_s)
    if not (r := c.set_mode(FlightMode.ALTITUDE)).ok:
        raise RuntimeError(r.reason)
    climb = c.mode.climb
    rec = Recorder(sil, {
        "setpoint": lambda: -climb.target_z_m,
        "truth": lambda: -sil.truth.z_m,
        "estimate": lambda: -v.local_position.z_m,
    })
    rec.on = True
    sil.run_for(2.0)
    t0 = sil.now_s
    climb.target_z_m -= step_m
    sil.run_for(hold_s)
    t1 = sil.now_s
    rec.on = False
    t, s = rec.arrays()
    flight = Flight("altitude_hold", t, s, hold=(t0, t1))
    flight.figures["steady_state_error"] = metrics.steady_state_error(t, s["truth"], s["setpoint"], (t0, t1))
    flight.figures.update(_step_figures(t, s["truth"], s["setpoint"], (t0, t1), band_abs=0.05))
    return flight


EXPERIMENTS = {
    "roll_rate_step": run_roll_rate_step,
    "roll_angle_step": run_roll_angle_step,
    "position_hold": run_position_hold,
    "square_trajectory": run_square_trajectory,
    "altitude_hold": run_altitude_hold,
}
