"""Closed-loop flights in lockstep SIL: JSBSim, the calibrated sensor models, Madgwick and the position
filter in the loop, every mode entered through the commander as a pilot or ground station would.

Every number is checked against the simulator's truth. The comment beside each bound gives the value
measured with seed 0 (the seed flown here) and, as "worst", the worst of seeds 0-3; bounds are about twice
the worst, except where the paper's own figure or the requirement is tighter, which then is the bound.
Flights are as short as the assertion allows; a simulated second costs about 30 ms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.core.messages import AttitudeSetpoint, FlightMode, ManualControl, RateSetpoint, TrajectorySetpoint
from autopilot.core.params import ParamError
from autopilot.core.topics import T_ANNOUNCEMENT
from autopilot.modes.auto import trajectory_config
from autopilot.runtime.scenario import waypoints_mission
from autopilot.runtime.sil import Sil
from tools.experiments import metrics, paper

M = FlightMode
DEG = math.pi / 180.0
ALT_M = 2.5  # the paper's hover altitude


# --- helpers ------------------------------------------------------------------------------------------


class Sticks:
    """A transmitter: repeats the current stick positions every tick while ``on``.

    The first frame goes out at once, so a mode that needs sticks can be entered right away.
    """

    def __init__(self, sil: Sil, roll=0.0, pitch=0.0, yaw=0.0, throttle=0.5) -> None:
        self.sil = sil
        self.roll, self.pitch, self.yaw, self.throttle = roll, pitch, yaw, throttle
        self.on = True
        sil.services.append(self)
        self(sil.now_s)

    def __call__(self, now_s: float) -> None:
        if self.on:
            self.sil.vehicle.set_manual(ManualControl(now_s, self.roll, self.pitch, self.yaw, self.throttle))


class Stream:
    """A companion computer: sends the current offboard setpoint again every tick. The first goes out at
    once, so OFFBOARD (which needs setpoints fresher than COM_OF_LOSS_T) can be entered right away."""

    def __init__(self, sil: Sil, setpoint) -> None:
        self.offboard = sil.vehicle.commander.modes[M.OFFBOARD]
        self.setpoint = setpoint
        sil.services.append(self)
        self(sil.now_s)

    def __call__(self, now_s: float) -> None:
        self.offboard.set_setpoint(self.setpoint, now_s)


def hold_here(sil: Sil) -> TrajectorySetpoint:
    t = sil.vehicle.local_position
    return TrajectorySetpoint(sil.now_s, t.x_m, t.y_m, t.z_m, yaw_rad=sil.vehicle.attitude.yaw_rad)


class Log:
    """Truth and the position estimate, one row per tick from the moment it is made."""

    FIELDS = ("t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "p", "q", "r", "ex", "ey", "ez")

    def __init__(self, sil: Sil) -> None:
        self.sil = sil
        self.rows: list[tuple] = []
        sil.services.append(self)

    def __call__(self, now_s: float) -> None:
        t, e = self.sil.truth, self.sil.vehicle.local_position
        self.rows.append((now_s, t.x_m, t.y_m, t.z_m, t.vx_m_s, t.vy_m_s, t.vz_m_s, t.roll_rad, t.pitch_rad,
                          t.yaw_rad, t.p_rad_s, t.q_rad_s, t.r_rad_s, e.x_m, e.y_m, e.z_m))

    def between(self, t0: float = -np.inf, t1: float = np.inf) -> dict[str, np.ndarray]:
        a = np.array(self.rows, dtype=float)
        a = a[(a[:, 0] >= t0) & (a[:, 0] <= t1)]
        return {name: a[:, i] for i, name in enumerate(self.FIELDS)}


def listened(sil: Sil) -> Sil:
    """``sil`` with every announcement kept in ``sil.said`` (the commander's, as the console hears them)."""
    sil.said = []
    sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: sil.said.append(a.text))
    return sil


def start_up(seed: int = 0) -> Sil:
    """A fresh SIL run until the pre-arm checks pass (gyro calibration and filter init done)."""
    sil = listened(Sil(seed=seed))
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 10.0), c.prearm_check().reason
    return sil


def hovering(seed: int = 0, settle_s: float = 3.0) -> Sil:
    """Started up, armed, taken off to 2.5 m and settled ``settle_s`` in HOLD."""
    sil = listened(Sil(seed=seed))
    paper._hover(sil, ALT_M, settle_s)
    assert sil.vehicle.commander.mode.name is M.HOLD
    return sil


def horizontal(a: dict, x: float, y: float) -> np.ndarray:
    return np.hypot(a["x"] - x, a["y"] - y)


def estimate_error(a: dict) -> float:
    """Largest distance (m) between the position estimate and the truth."""
    return float(np.max(np.sqrt((a["ex"] - a["x"]) ** 2 + (a["ey"] - a["y"]) ** 2 + (a["ez"] - a["z"]) ** 2)))


def report(name: str, **values) -> None:
    """The measured figures, shown with ``pytest -s`` and on failure."""
    print(name, {k: round(v, 4) if isinstance(v, float) else v for k, v in values.items()})


def messages(sil: Sil) -> list[str]:
    return list(sil.said)


# --- 1. take-off --------------------------------------------------------------------------------------


def test_takeoff_climbs_to_the_commanded_altitude_and_holds_it_in_hold():
    sil = start_up()
    c = sil.vehicle.commander
    assert c.arm().ok and c.takeoff(ALT_M).ok
    assert c.mode.name is M.TAKEOFF
    home_x, home_y, home_z = c.home
    log = Log(sil)
    t_arm = sil.now_s
    assert sil.run_until(lambda: c.mode.name is M.HOLD, 20.0)
    climb_s = sil.now_s - t_arm
    assert not c.landed and c.armed
    assert messages(sil)[-3:] == ["Armed", "Mode TAKEOFF", "Mode HOLD"]
    sil.run_for(12.0)
    t_settled = sil.now_s - 4.0
    every = log.between()
    a = log.between(t_settled)
    target_z = home_z - ALT_M
    peak_overshoot = float(np.max(target_z - every["z"]))
    alt_error = float(np.max(np.abs(a["z"] - target_z)))
    drift = float(np.max(horizontal(a, home_x, home_y)))
    report("takeoff", climb_s=climb_s, peak_overshoot_m=peak_overshoot, alt_error_m=alt_error, drift_m=drift,
           estimate_error_m=estimate_error(a))
    p = sil.params
    ramp_s = ALT_M / p["MPC_TKO_SPEED"] + p["MPC_TKO_SPEED"] / p["MPC_ACC_UP_MAX"]  # cruise + speeding up, slowing
    assert ramp_s - 0.1 <= climb_s <= ramp_s + 0.5  # 2.008 s
    # The ramp's acceleration is fed forward to the altitude loop; without it the climb overshot by 0.29 m.
    assert peak_overshoot < 0.08  # 0.028 m
    # 8 s after the hand-over: the altitude integrator restarts at each mode change, so HOLD first sags.
    assert alt_error < 0.04  # 0.009 m (0.018 worst)
    assert drift < 0.1  # 0.051 m (0.051 worst)
    assert estimate_error(a) < 0.06  # 0.028 m (0.031 worst)


# --- 2. the paper's experiments, each through its real path ------------------------------------------


def test_acro_roll_rate_stick_gives_the_commanded_rate():
    """Figure 6: ACRO with altitude hold, sticks repeated every tick, a 5 deg/s roll-rate stick held 7 s."""
    f = paper.run_roll_rate_step(seed=0)
    t, s = f.t, f.series
    hold = (t > f.hold[0] + 0.01) & (t < f.hold[1])  # from the first tick that saw the new stick
    report("acro", **f.figures, estimate_error_dps=float(np.max(np.abs(s["estimate"][hold] - s["truth"][hold]))))
    # The rate setpoint is the stick scaled by MC_ACRO_R_MAX, straight through: ACRO flew the whole segment.
    assert np.all(s["setpoint"][hold] == pytest.approx(5.0, abs=1e-9))
    assert f.figures["steady_state_error"] < 0.2  # 0.063 deg/s (0.13 worst); the paper's 0.2
    assert f.figures["rise_time_s"] < 0.35  # 0.17 s
    assert f.figures["overshoot_pct"] < 30.0  # 10 % (15.5 worst)
    assert np.max(np.abs(s["estimate"][hold] - s["truth"][hold])) < 0.6  # 0.30 deg/s: gyro noise


def test_altitude_mode_roll_stick_gives_the_commanded_angle():
    """Figure 7: ALTITUDE (angle stabilisation + altitude hold), a 10 deg roll stick held 10 s."""
    f = paper.run_roll_angle_step(seed=0)
    t, s = f.t, f.series
    hold = (t > f.hold[0] + 0.01) & (t < f.hold[1])  # from the first tick that saw the new stick
    est_err = float(np.max(np.abs(s["estimate"][hold] - s["truth"][hold])))
    report("angle", **f.figures, estimate_error_deg=est_err)
    assert np.all(s["setpoint"][hold] == pytest.approx(10.0, abs=1e-9))
    assert f.figures["steady_state_error"] < 0.35  # 0.24 deg; the paper's 0.35 is tighter than 2x
    assert f.figures["rise_time_s"] < 0.4  # 0.20 s
    assert f.figures["overshoot_pct"] < 40.0  # 16.5 % (20.8 worst)
    assert est_err < 0.6  # 0.26 deg (0.30 worst): Madgwick against truth while banked


def test_hold_goto_reaches_the_point_and_holds_it():
    """Figure 8: commander.goto from (0, 0) to (2, 2) at 2.5 m."""
    f = paper.run_position_hold(seed=0)
    t, s = f.t, f.series
    last = t >= f.hold[1] - 5.0
    est_err = float(np.max(np.hypot(s["x_estimate"] - s["x_truth"], s["y_estimate"] - s["y_truth"])))
    alt_err = float(np.max(np.abs(s["alt_truth"][last] - ALT_M)))
    report("hold", **f.figures, estimate_error_m=est_err, alt_error_m=alt_err)
    assert (s["x_setpoint"][-1], s["y_setpoint"][-1]) == pytest.approx((2.0, 2.0))
    assert f.figures["steady_state_error"] < 0.18  # 0.074 m (0.089 worst); the paper's 0.4
    assert alt_err < 0.03  # 0.006 m (0.011 worst)
    assert est_err < 0.06  # 0.028 m (0.030 worst)


def test_altitude_mode_holds_an_altitude_step():
    """Figure 10: ALTITUDE mode, the held altitude stepped up 1 m and held 15 s."""
    f = paper.run_altitude_hold(seed=0)
    t, s = f.t, f.series
    hold = (t > f.hold[0] + 0.01) & (t < f.hold[1])  # from the first tick that saw the step
    est_err = float(np.max(np.abs(s["estimate"][hold] - s["truth"][hold])))
    report("altitude", **f.figures, estimate_error_m=est_err)
    step = metrics.find_step(t, s["setpoint"], (f.hold[0] - 1.0, f.hold[1]))
    assert step.size == pytest.approx(1.0)
    assert f.figures["steady_state_error"] < 0.03  # 0.0076 m (0.016 worst); the paper's 0.05
    assert f.figures["overshoot_pct"] < 40.0  # 19.5 % (20.0 worst)
    assert f.figures["settling_time_s"] < 14.0  # 7.0 s into a 5 cm band
    assert est_err < 0.07  # 0.023 m (0.035 worst)


# --- 3. take-off -> the paper's square -> land ------------------------------------------------------


def test_mission_flies_the_square_then_lands_and_disarms():
    sil = hovering(settle_s=3.0)
    c = sil.vehicle.commander
    points = [paper.enu_to_ned(x, y, ALT_M) for x, y in paper.SQUARE_ENU]
    mission = c.modes[M.MISSION]
    mission.set_mission(waypoints_mission(points))
    start = (sil.truth.x_m, sil.truth.y_m)
    log = Log(sil)
    assert c.set_mode(M.MISSION).ok
    t0 = sil.now_s
    assert sil.run_until(lambda: mission.runner.finished, 60.0)
    t_done = sil.now_s
    fly = log.between(t0, t_done)
    ct = metrics.cross_track_error(fly["x"], fly["y"], [p[:2] for p in points], start)
    # Altitude once the first leg has climbed from the hover altitude to the mission's.
    legs = log.between(t0 + 3.0, t_done)
    alt_err = float(np.max(np.abs(legs["z"] + ALT_M)))
    sil.run_for(3.0)  # after the last point the mission holds it
    assert c.mode.name is M.MISSION
    last = points[-1]
    track = log.between(t0)
    hold_dist = math.hypot(sil.truth.x_m - last[0], sil.truth.y_m - last[1])
    passed = metrics.all_points_passed(np.column_stack([track["x"], track["y"]]), [p[:2] for p in points],
                                       sil.params["NAV_ACC_RAD"])

    assert c.set_mode(M.LAND).ok
    t_land = sil.now_s
    assert sil.run_until(lambda: c.landed, 15.0)
    t_landed = sil.now_s
    touchdown = sil.truth
    assert sil.run_until(lambda: not c.armed, 5.0)
    disarm_after_s = sil.now_s - t_landed
    final = float(math.hypot(sil.truth.x_m - last[0], sil.truth.y_m - last[1]))
    report("mission", mission_s=t_done - t0, max_ct_m=ct.max_m, rms_ct_m=ct.rms_m, alt_error_m=alt_err,
           reached=mission.reached, hold_dist_m=hold_dist, land_s=t_landed - t_land, disarm_after_s=disarm_after_s,
           final_dist_m=final)
    assert mission.reached == [0, 1, 2, 3, 4]
    assert passed  # by the truth, within NAV_ACC_RAD of each point in order
    assert t_done - t0 < 23.0  # 11.3 s (11.4 worst)
    assert ct.max_m < 0.3  # 0.117 m (0.134 worst); the must is 0.5
    assert ct.rms_m < 0.17  # 0.055 m (0.085 worst)
    assert alt_err < 0.08  # 0.018 m (0.039 worst)
    assert hold_dist < 0.3  # 0.109 m after 3 s (0.163 worst)
    assert touchdown.on_ground and -touchdown.z_m < 0.05  # the land detector fired on the ground
    assert t_landed - t_land < 11.0  # 5.66 s (5.70 worst): 3.6 s at MPC_LAND_SPEED, then LNDMC_TRIG_TIME
    assert abs(disarm_after_s - sil.params["COM_DISARM_LAND"]) <= 2 * sil.dt_s  # 2.000 s: COM_DISARM_LAND
    assert messages(sil)[-1] == "Disarmed: landed"
    assert final < 0.3  # 0.152 m from the last point (0.152 worst)
    assert sil.vehicle.motors[1:] == (0.0, 0.0, 0.0, 0.0)


# --- 4. return to launch -------------------------------------------------------------------------------


def test_rtl_from_five_metres_returns_lands_at_home_and_disarms():
    sil = hovering(settle_s=1.0)
    c = sil.vehicle.commander
    home = c.home
    assert c.goto(3.0, 4.0, -ALT_M).ok  # 5 m from home
    assert sil.run_until(lambda: math.hypot(sil.truth.x_m - 3.0, sil.truth.y_m - 4.0) < 0.3, 20.0)
    sil.run_for(1.0)
    log = Log(sil)
    assert c.set_mode(M.RTL).ok
    t0 = sil.now_s
    assert sil.run_until(lambda: c.mode.name is M.LAND, 40.0)
    return_s = sil.now_s - t0
    assert sil.run_until(lambda: not c.armed, 25.0)
    a = log.between()
    peak_alt = float(-np.min(a["z"]) + home[2])
    final = float(math.hypot(sil.truth.x_m - home[0], sil.truth.y_m - home[1]))
    report("rtl", return_s=return_s, peak_alt_m=peak_alt, total_s=sil.now_s - t0, final_dist_m=final)
    rtl_alt = sil.params["RTL_RETURN_ALT"]
    assert rtl_alt - 0.3 < peak_alt < rtl_alt + 0.5  # 5.14 m (5.17 worst): climbed to RTL_RETURN_ALT first
    assert return_s < 8.0  # 3.88 s (3.88 worst)
    assert sil.truth.on_ground and c.landed
    assert messages(sil)[-3:] == ["Mode RTL", "Mode LAND", "Disarmed: landed"]
    # LAND is handed home as its target (not where the return path was declared done, still moving).
    assert final < 0.25


# --- 5. position mode -----------------------------------------------------------------------------------


def test_position_mode_forward_stick_flies_north_and_released_sticks_hold():
    sil = hovering(settle_s=3.0)
    c = sil.vehicle.commander
    sticks = Sticks(sil)
    assert c.set_mode(M.POSITION).ok
    assert abs(sil.truth.yaw_rad) < 2 * DEG  # heading north: forward is north
    log = Log(sil)
    x0 = sil.truth.x_m
    sticks.pitch = 0.5  # half forward
    t0 = sil.now_s
    sil.run_for(3.5)
    dz = sil.params["MPC_HOLD_DZ"]
    v_cmd = sil.params["MPC_VEL_MANUAL"] * (0.5 - dz) / (1.0 - dz)  # 2.22 m/s past the deadzone
    accel = log.between(t0, t0 + 1.0)
    cruise = log.between(t0 + 1.5)
    vx, vy = float(np.mean(cruise["vx"])), float(np.mean(cruise["vy"]))
    moved = sil.truth.x_m - x0
    sticks.pitch = 0.0
    t_release = sil.now_s
    assert sil.run_until(lambda: c.mode.lock is not None, 5.0)
    lock_s = sil.now_s - t_release
    lock = c.mode.lock
    t_lock = sil.now_s
    sil.run_for(5.0)
    held = log.between(t_lock)
    drift = float(np.max(horizontal(held, *lock)))
    late_drift = float(np.max(horizontal(log.between(t_lock + 3.0), *lock)))
    report("position", v_cmd=v_cmd, vx=vx, vy=vy, moved_m=moved, min_pitch_deg=float(np.min(accel["pitch"]) / DEG),
           lock_s=lock_s, drift_m=drift, late_drift_m=late_drift)
    assert c.mode.name is M.POSITION
    assert np.min(accel["pitch"]) < -10 * DEG  # nose down to go forward (-32 deg)
    assert vx == pytest.approx(v_cmd, abs=0.17)  # 2.137 m/s for 2.222 (0.085 short worst)
    assert abs(vy) < 0.15  # 0.009 m/s (0.070 worst)
    assert moved > 0.7 * v_cmd * 3.5  # 6.67 m
    assert lock_s < 1.0  # 0.456 s of braking before the position locks
    assert drift < 0.2  # 0.107 m past the lock point (0.119 worst)
    assert late_drift < 0.12  # 0.051 m in the last 2 s (0.065 worst)


# --- 6. offboard ----------------------------------------------------------------------------------------


def test_offboard_velocity_setpoint_moves_at_that_velocity():
    sil = hovering(settle_s=3.0)
    c = sil.vehicle.commander
    Stream(sil, TrajectorySetpoint(sil.now_s, vx_m_s=1.0, vy_m_s=0.5, vz_m_s=0.0))
    assert c.set_mode(M.OFFBOARD).ok
    log = Log(sil)
    t0 = sil.now_s
    sil.run_for(5.0)
    a = log.between(t0 + 2.0)
    vx, vy, vz = (float(np.mean(a[k])) for k in ("vx", "vy", "vz"))
    report("offboard velocity", vx=vx, vy=vy, vz=vz)
    assert c.mode.name is M.OFFBOARD
    assert vx == pytest.approx(1.0, abs=0.08)  # 0.972 m/s (0.959 worst)
    assert vy == pytest.approx(0.5, abs=0.05)  # 0.478 m/s (0.478 worst)
    # 0.024 m/s of sink (0.030 worst) although 0 was asked: climb-rate control has no integral and the
    # altitude trim (hover thrust against MPC_THR_HOVER) restarts at each mode change.
    assert abs(vz) < 0.06


def test_offboard_attitude_setpoint_with_nan_thrust_holds_altitude():
    """NaN thrust asks for altitude hold: the altitude the vehicle had when such setpoints began."""
    sil = hovering(settle_s=2.0)
    c = sil.vehicle.commander
    stream = Stream(sil, hold_here(sil))
    assert c.set_mode(M.OFFBOARD).ok
    sil.run_for(1.0)
    z0 = sil.truth.z_m
    log = Log(sil)
    stream.setpoint = AttitudeSetpoint(sil.now_s, 5.0 * DEG, 0.0, sil.truth.yaw_rad, 0.0, math.nan)
    t0 = sil.now_s
    sil.run_for(6.0)
    a = log.between(t0 + 3.0)
    roll_err = float(np.max(np.abs(a["roll"] - 5.0 * DEG)) / DEG)
    height_err = float(np.max(np.abs(a["z"] - z0)))
    report("offboard attitude, NaN thrust", roll_err_deg=roll_err, height_err_m=height_err)
    assert c.mode.name is M.OFFBOARD and not c.landed
    assert roll_err < 0.45
    assert height_err < 0.15


def test_offboard_attitude_and_rate_setpoints_with_explicit_thrust():
    sil = hovering(settle_s=3.0)
    v, c = sil.vehicle, sil.vehicle.commander
    stream = Stream(sil, hold_here(sil))
    assert c.set_mode(M.OFFBOARD).ok
    thrusts = []
    sil.services.append(lambda now_s: thrusts.append(v.torque_sp.thrust))
    sil.run_for(2.0)
    # What hovered over the last second, leaned 5 degrees: open-loop thrust must be close to keep height.
    thrust = float(np.mean(thrusts[-sil.loop_hz:])) / math.cos(5.0 * DEG)
    yaw = sil.truth.yaw_rad
    log = Log(sil)
    stream.setpoint = AttitudeSetpoint(sil.now_s, 5.0 * DEG, 0.0, yaw, 0.0, thrust)
    t0 = sil.now_s
    sil.run_for(1.5)
    att = log.between(t0 + 1.0)
    roll_err = float(np.max(np.abs(att["roll"] - 5.0 * DEG)) / DEG)
    pitch_err = float(np.max(np.abs(att["pitch"])) / DEG)
    stream.setpoint = RateSetpoint(sil.now_s, 0.0, 0.0, 20.0 * DEG, thrust)
    t1 = sil.now_s
    sil.run_for(4.0)  # the yaw-rate loop overshoots to 23 deg/s and takes seconds to come back
    rate = log.between(t1 + 3.5)
    r_err = float(np.max(np.abs(rate["r"] - 20.0 * DEG)) / DEG)
    pq_err = float(np.max(np.abs(np.concatenate([rate["p"], rate["q"]]))) / DEG)
    every = log.between()
    height_change = float(np.max(np.abs(every["z"] - every["z"][0])))
    report("offboard attitude/rate", thrust=thrust, roll_err_deg=roll_err, pitch_err_deg=pitch_err,
           yaw_rate_err_dps=r_err, pq_dps=pq_err, height_change_m=height_change)
    assert c.mode.name is M.OFFBOARD and not c.landed
    assert height_change < 1.5  # 0.29 m (0.86 worst): open loop, but airborne throughout
    assert v.rate_sp.thrust == thrust  # the explicit thrust went through untouched
    assert roll_err < 0.45  # 0.155 deg (0.212 worst)
    assert pitch_err < 0.9  # 0.150 deg (0.455 worst)
    assert r_err < 3.7  # 1.83 deg/s (1.83 worst; the gyro's scale error alone is up to 3 %)
    assert pq_err < 0.1  # 0.022 deg/s (0.028 worst)


# --- 7. failsafes -----------------------------------------------------------------------------------------


def test_position_lost_in_hold_lands_blind_and_disarms():
    sil = hovering(settle_s=3.0)
    c = sil.vehicle.commander
    x0, y0 = sil.truth.x_m, sil.truth.y_m
    sil.suite.position.sample = lambda truth: None  # the motion-capture fixes stop
    t0 = sil.now_s
    assert sil.run_until(lambda: c.mode.name is M.LAND, 2.0)
    to_land_s = sil.now_s - t0
    assert not sil.vehicle.local_position.xy_valid and sil.vehicle.local_position.z_valid  # baro keeps z
    assert "Failsafe: position lost, landing" in messages(sil)
    assert sil.run_until(lambda: c.landed, 15.0)
    landed_s = sil.now_s - t0
    assert sil.truth.on_ground
    assert sil.run_until(lambda: not c.armed, 5.0)
    drift = math.hypot(sil.truth.x_m - x0, sil.truth.y_m - y0)
    report("position lost", to_land_s=to_land_s, landed_s=landed_s, drift_m=drift)
    # The estimator's 0.5 s validity timeout runs from the last fix, which came up to one mocap period (10 ms)
    # before the fixes stopped.
    assert 0.49 <= to_land_s <= 0.6  # 0.496 s
    assert landed_s < 12.0  # 6.0 s (6.9 worst)
    assert drift < 2.5  # 0.95 m (1.32 worst): dead reckoning, level, with zero velocity asked


def test_stick_loss_in_acro_falls_back_to_hold():
    sil = hovering(settle_s=3.0)
    c = sil.vehicle.commander
    sticks = Sticks(sil)
    assert c.set_mode(M.ACRO).ok and c.set_altitude_hold(True).ok
    sil.run_for(2.0)
    assert c.mode.name is M.ACRO
    sticks.on = False
    t_last = sil.vehicle.manual.timestamp_s
    assert sil.run_until(lambda: c.mode.name is not M.ACRO, 3.0)
    lost_after_s = sil.now_s - t_last
    assert c.mode.name is M.HOLD
    assert messages(sil)[-2:] == ["Failsafe: stick input lost, HOLD", "Mode HOLD"]
    x, y, z, _ = c.mode.target
    sil.run_for(5.0)
    t = sil.truth
    dist, alt_err = math.hypot(t.x_m - x, t.y_m - y), abs(t.z_m - z)
    report("stick loss", lost_after_s=lost_after_s, dist_m=dist, alt_error_m=alt_err)
    assert 1.0 < lost_after_s <= 1.0 + 3 * sil.dt_s  # 1.008 s: MANUAL_TIMEOUT_S
    assert c.armed and not c.landed
    assert dist < 0.2  # 0.005 m (0.108 worst: ACRO had let it drift, HOLD brakes from there)
    assert alt_err < 0.03  # 0.012 m (0.012 worst)


# --- 8. pre-arm checks and refusals -----------------------------------------------------------------------


def test_arming_is_refused_until_gyro_calibration_and_filter_init_finish():
    sil = Sil(seed=0)
    c = sil.vehicle.commander
    r = c.arm()
    assert (r.ok, r.temporary) == (False, True) and "no sensor data" in r.reason
    sil.run_for(0.5)
    r = c.arm()
    assert (r.ok, r.temporary) == (False, True)
    assert r.reason == "Preflight Fail: attitude gyro calibrating"
    assert not c.armed and not c.status(sil.now_s).prearm_ok
    assert sil.run_until(lambda: c.prearm_check().ok, 2.0)
    ready_s = sil.now_s
    report("prearm", ready_s=ready_s)
    assert ready_s >= sil.params["CAL_GYRO_TIME"]  # 1.004 s
    assert sil.vehicle.gyro_cal.done and sil.vehicle.attitude_filter.initialised
    assert c.arm().ok and c.armed


def test_refusals_on_the_ground():
    sil = start_up()
    c = sil.vehicle.commander
    r = c.set_mode(M.ACRO)
    assert not r.ok and r.reason == "ACRO: no stick input (MANUAL_CONTROL)"
    # Take-off may be selected before arming (as PX4); the vehicle stays on the ground until armed.
    assert c.takeoff(ALT_M).ok and c.mode.name is M.TAKEOFF
    sil.run_for(1.0)
    assert sil.truth.on_ground and not c.armed and sil.vehicle.motors[1:] == (0.0, 0.0, 0.0, 0.0)

    assert c.set_mode(M.LAND).ok
    r = c.arm()
    assert not r.ok and r.reason == "Preflight Fail: arming not allowed in LAND" and not r.temporary
    assert not c.armed
    assert c.set_mode(M.HOLD).ok

    Sticks(sil, throttle=0.0)
    sil.step()
    assert c.set_mode(M.ACRO).ok  # the same request, now that sticks arrive
    sil.run_for(1.0)
    assert not c.armed and sil.vehicle.motors[1:] == (0.0, 0.0, 0.0, 0.0)


def test_disarm_in_flight_needs_force():
    sil = hovering(settle_s=0.5)
    c = sil.vehicle.commander
    r = c.disarm()
    assert not r.ok and "in flight" in r.reason
    sil.run_for(0.5)
    assert c.armed and not c.landed and sil.truth.z_m < -2.0
    assert c.disarm(force=True).ok
    sil.step()
    assert not c.armed and sil.vehicle.motors[1:] == (0.0, 0.0, 0.0, 0.0)


# --- 9. determinism ----------------------------------------------------------------------------------------


def _short_flight(seed: int) -> list:
    sil = start_up(seed)
    c = sil.vehicle.commander
    assert c.arm().ok and c.takeoff(ALT_M).ok
    truths = []
    sil.services.append(lambda now_s: truths.append(sil.truth))
    sil.run_for(3.0)
    return truths


def test_same_seed_flies_bit_identically_and_another_seed_does_not():
    a, b, other = _short_flight(7), _short_flight(7), _short_flight(8)
    assert len(a) == len(b) == len(other) == 750
    assert a == b  # every field of every tick's truth, exactly
    assert a[-1] != other[-1]
    assert a[-1].z_m < -1.5 and other[-1].z_m < -1.5  # both flew
    assert abs(a[-1].x_m - other[-1].x_m) + abs(a[-1].y_m - other[-1].y_m) > 1e-6


# --- 10. live parameters ------------------------------------------------------------------------------------


def test_rate_gain_change_acts_at_once_and_a_refused_one_changes_nothing():
    twin, sil = hovering(settle_s=0.5), hovering(settle_s=0.5)  # same seed: identical so far
    assert twin.truth == sil.truth
    p, roll = sil.params, sil.vehicle.rate_control.roll
    default = p["MC_ROLLRATE_P"]

    with pytest.raises(ParamError):
        p.set("MC_ROLLRATE_P", 2.5)  # outside 0..2
    assert p["MC_ROLLRATE_P"] == default and roll.kp == default
    twin.step()
    sil.step()
    assert sil.truth == twin.truth and sil.vehicle.motors == twin.vehicle.motors  # nothing changed

    p.set("MC_ROLLRATE_P", 0.3)
    assert roll.kp == 0.3  # at once, before the next tick
    assert sil.vehicle.rate_control.pitch.kp == twin.vehicle.rate_control.pitch.kp == p["MC_PITCHRATE_P"]
    twin.step()
    sil.step()
    assert sil.vehicle.torque_sp.roll != twin.vehicle.torque_sp.roll  # the very next tick flies the new gain
    assert sil.vehicle.torque_sp.pitch == twin.vehicle.torque_sp.pitch
    log = Log(sil)
    sil.run_for(2.0)
    a = log.between()
    max_roll = float(np.max(np.abs(a["roll"])) / DEG)
    x, y, _, _ = sil.vehicle.commander.mode.target
    dist = float(np.max(horizontal(a, x, y)))
    report("live param", max_roll_deg=max_roll, dist_m=dist)
    assert sil.vehicle.commander.mode.name is M.HOLD  # and it flies on, as well as before
    assert max_roll < 5.0  # 1.5 deg (2.6 worst)
    assert dist < 0.1  # 0.029 m (0.052 worst)


def test_armed_in_hold_on_the_ground_stays_there_even_as_the_gps_height_wanders():
    """PX4's Hold waits for a take-off; holding the estimate's altitude at arming would lift off on GPS drift."""
    sil = Sil(seed=0, position_profile="gps")
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 10.0), c.prearm_check().reason
    assert c.mode.name is M.HOLD and c.arm().ok
    highest = 0.0
    for _ in range(round(6.0 * sil.loop_hz)):
        sil.step()
        highest = max(highest, -sil.truth.z_m)
    report("armed in HOLD on the ground, gps", highest_m=highest)
    assert highest < 0.02 and sil.truth.on_ground and c.landed and c.armed


def test_mpc_xy_vel_max_caps_offboard_velocity_and_the_mission_cruise():
    """MAVSDK's action.set_maximum_speed writes MPC_XY_VEL_MAX: every mode's horizontal speed obeys it."""
    sil = hovering(settle_s=3.0)
    c = sil.vehicle.commander
    assert sil.params.set("MPC_XY_VEL_MAX", 1.0) == 1.0
    Stream(sil, TrajectorySetpoint(sil.now_s, vx_m_s=3.0, vy_m_s=4.0, vz_m_s=0.0))  # 5 m/s asked
    assert c.set_mode(M.OFFBOARD).ok
    log = Log(sil)
    t0 = sil.now_s
    sil.run_for(5.0)
    a = log.between(t0 + 2.0)
    vx, vy = float(np.mean(a["vx"])), float(np.mean(a["vy"]))
    assert math.hypot(vx, vy) == pytest.approx(1.0, abs=0.1)  # capped at 1 m/s
    assert math.atan2(vy, vx) == pytest.approx(math.atan2(4.0, 3.0), abs=0.1)  # its direction kept
    assert sil.params.set("MPC_XY_CRUISE", 5.0) == 5.0
    assert trajectory_config(sil.params)[2] == 1.0  # what missions and returns fly at
