"""When the motors saturate, altitude wins over yaw and over the horizontal demand (issue "Safety").

Two ground-station flights that used to end on the ground, flown in lockstep SIL exactly as the clients send
them, over seeds 0-4:
- MAVSDK-Python's ``examples/offboard_velocity_ned.py``: armed on the ground, OFFBOARD, up at 2 m/s for 4 s,
  then NED velocities of 2 m/s with vz = 0 and heading steps (north facing east, south facing west: a
  velocity reversal with a 180 deg turn, west facing east: another 180 deg turn, east, face south for 2 s),
  last down at 1 m/s facing north.
- PX4's ``test/mavsdk_tests/test_multicopter_offboard.cpp`` "Offboard position control": take off to 2 m,
  then (0, 5, -2) facing 180 deg, (5, 5, -4) facing 180, (5, 0, -4) facing 90, back to (0, 0, -2) facing 0;
  each next setpoint once within 0.1 m of the last, as its ``offboard_goto`` does.

Before the fix (the commit before this file; same metrics, seed 0-4): the MAVSDK flight sank 6.4-7.2 m from
7.2 m and hit the ground in 4 of 5 seeds, tilt 46-51 deg against the 30 deg limit; PX4's 5 m / 180 deg step lost
1.9 m of its 2 m and touched down in every seed, tilt 46-49 deg. The cause: the heading loop's 180 deg step
asked an Euler yaw rate of 8.8 rad/s, and only the body r was limited to MC_YAWRATE_MAX, after the map to body
rates; at 30 deg of tilt p and q got several rad/s of that turn, which the yaw motors could not follow, so the
vehicle pitched and rolled by them alone (the commanded tilt stayed at 30 deg), and the roll/pitch torques then
took the collective down while the saturated yaw torque took the rest of the headroom.

Every figure is the simulator's truth. The comment beside each bound gives the worst of seeds 0-4 after the fix.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.core.messages import FlightMode, TrajectorySetpoint
from autopilot.core.params import Params
from autopilot.runtime.sil import Sil

M = FlightMode
DEG = math.pi / 180.0
SEEDS = range(5)


# --- helpers ------------------------------------------------------------------------------------------


class Companion:
    """A ground station streaming the current offboard setpoint through the command interface every tick."""

    def __init__(self, sil: Sil, setpoint: TrajectorySetpoint) -> None:
        self.sil, self.setpoint = sil, setpoint
        sil.services.append(self)
        self(sil.now_s)

    def __call__(self, now_s: float) -> None:
        assert self.sil.commands.set_offboard_setpoint(self.setpoint, now_s).ok


class Record:
    """Per tick: truth height and tilt, the commanded tilt, whether the mixer saturated or a motor sat at a limit."""

    FIELDS = ("t", "h", "tilt", "tilt_sp", "saturated", "motor_at_limit", "on_ground")

    def __init__(self, sil: Sil) -> None:
        self.sil, self.rows = sil, []
        sil.services.append(self)

    def __call__(self, now_s: float) -> None:
        truth, v = self.sil.truth, self.sil.vehicle
        sp = v.attitude_sp
        tilt_sp = 0.0 if sp is None else _tilt(sp.roll_rad, sp.pitch_rad)
        motors = v.motors[1:]
        self.rows.append((now_s, -truth.z_m, _tilt(truth.roll_rad, truth.pitch_rad), tilt_sp, any(v._saturation),
                          max(motors) >= 1.0 or min(motors) <= 0.0, truth.on_ground))

    def between(self, t0: float = -math.inf, t1: float = math.inf) -> dict[str, np.ndarray]:
        a = np.array(self.rows, dtype=float)
        a = a[(a[:, 0] >= t0) & (a[:, 0] < t1)]
        return {name: a[:, i] for i, name in enumerate(self.FIELDS)}


def _tilt(roll: float, pitch: float) -> float:
    return math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch))))


def heading_error_deg(yaw_rad: float, yaw_deg: float) -> float:
    return abs(math.remainder(yaw_rad - yaw_deg * DEG, 2.0 * math.pi)) / DEG


def started(seed: int, params: Params | None = None) -> Sil:
    sil = Sil(params, seed=seed)
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 10.0), c.prearm_check().reason
    return sil


def report(name: str, **values) -> None:
    print(name, {k: round(float(v), 4) if isinstance(v, (float, np.floating)) else v for k, v in values.items()})


# --- MAVSDK-Python examples/offboard_velocity_ned.py ----------------------------------------------------

# (vx, vy, vz) m/s NED, yaw deg, seconds: the example's set_velocity_ned calls and its asyncio.sleep()s.
MAVSDK_LEGS = (
    ((0.0, 0.0, -2.0), 0.0, 4.0),  # Go up 2 m/s
    ((2.0, 0.0, 0.0), 90.0, 4.0),  # Go North 2 m/s, turn to face East
    ((-2.0, 0.0, 0.0), 270.0, 4.0),  # Go South 2 m/s, turn to face West
    ((0.0, -2.0, 0.0), 90.0, 4.0),  # Go West 2 m/s, turn to face East
    ((0.0, 2.0, 0.0), 90.0, 4.0),  # Go East 2 m/s
    ((0.0, 0.0, 0.0), 180.0, 2.0),  # Turn to face South
    ((0.0, 0.0, 1.0), 0.0, 4.0),  # Go down 1 m/s, turn to face North
)


def fly_mavsdk_velocity_example(seed: int):
    sil = started(seed)
    companion = Companion(sil, TrajectorySetpoint(sil.now_s, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, yaw_rad=0.0))
    assert sil.commands.arm().ok
    assert sil.commands.set_mode(M.OFFBOARD).ok  # the example starts offboard on the ground
    record = Record(sil)
    starts, heading_errors, estimate_errors = [], [], []
    for (vx, vy, vz), yaw_deg, duration_s in MAVSDK_LEGS:
        companion.setpoint = TrajectorySetpoint(sil.now_s, vx_m_s=vx, vy_m_s=vy, vz_m_s=vz,
                                                yaw_rad=math.remainder(yaw_deg * DEG, 2.0 * math.pi))
        starts.append(sil.now_s)
        sil.run_for(duration_s)
        heading_errors.append(heading_error_deg(sil.truth.yaw_rad, yaw_deg))
        estimate_errors.append(heading_error_deg(sil.vehicle.attitude.yaw_rad, yaw_deg))
    starts.append(sil.now_s)
    return sil, record, starts, heading_errors, estimate_errors


@pytest.mark.parametrize("seed", SEEDS)
def test_mavsdk_offboard_velocity_ned_example_keeps_its_altitude(seed):
    sil, record, starts, heading_errors, estimate_errors = fly_mavsdk_velocity_example(seed)
    level = record.between(starts[1], starts[6])  # every vz = 0 leg: from the end of the climb to the descent
    h0 = level["h"][0]
    peak_so_far = np.maximum.accumulate(level["h"])
    fall = float(np.max(peak_so_far - level["h"]))
    # The height lost within 2 s of each velocity/heading step, where the motors saturate.
    step_loss = max(float(np.interp(t, level["t"], level["h"]) - record.between(t, t + 2.0)["h"].min())
                    for t in starts[1:6])
    tilt_max = float(np.max(level["tilt"])) / DEG
    tilt_sp_max = float(np.max(level["tilt_sp"])) / DEG
    limit_deg = sil.params["MPC_TILTMAX_AIR"]
    report("mavsdk offboard_velocity_ned", seed=seed, climb_end_m=h0, lowest_m=float(level["h"].min()),
           highest_m=float(level["h"].max()), fall_m=fall, step_loss_m=step_loss, tilt_deg=tilt_max,
           tilt_sp_deg=tilt_sp_max, saturated=float(level["saturated"].mean()),
           motor_at_limit=float(level["motor_at_limit"].mean()),
           heading_errors_deg=[round(e, 1) for e in heading_errors],
           estimate_heading_errors_deg=[round(e, 1) for e in estimate_errors])
    assert not record.between(starts[1])["on_ground"].any()
    assert sil.vehicle.commander.mode.name is M.OFFBOARD
    assert h0 > 6.5  # the climb: 4 s at 2 m/s (7.2 m)
    # Altitude: never below the end of the climb by more than 0.5 m (0.0 m: it never went below), and no fall of
    # more than 0.5 m from any earlier height (0.40 m: the climb-stop overshoot of 0.54 m drifting back at
    # 0.02 m/s, climb-rate control's known sink; see test_offboard_velocity_setpoint_moves_at_that_velocity).
    assert float(level["h"].min()) > h0 - 0.5
    assert fall < 0.5
    assert step_loss < 0.2  # 0.10 m in the 2 s after a step; 6-7 m before the fix
    # The tilt asked never exceeds MPC_TILTMAX_AIR; the tilt flown exceeds it by the attitude loop's own step
    # overshoot (36.0 deg: 30 deg setpoint steps overshoot by 15-20 %, as the paper's 10 deg roll step by 17 %).
    assert tilt_sp_max <= limit_deg + 1e-6
    assert tilt_max < limit_deg + 7.5  # 46-51 deg before the fix
    # The turns are flown, not given up: 180 deg in 4 s is past what this airframe's yaw authority allows
    # (at MPC_YAWRAUTO_ACC 60 deg/s^2 at least 3.5 s), so the 4 s legs end short by up to 29 deg. The heading
    # the east leg keeps (asked since the west leg, 8 s) is held on the estimate (0.9 deg); the truth is off by
    # the estimator's heading error after two 180 deg turns (up to 6.3 deg: gyro scale error, slow mag fusion).
    assert max(heading_errors[1:6]) < 45.0
    assert estimate_errors[4] < 2.0
    assert heading_errors[4] < 12.0


# --- PX4 test/mavsdk_tests/test_multicopter_offboard.cpp, "Offboard position control" --------------------

PX4_SETPOINTS = (  # north, east, down (m), yaw (deg)
    ((0.0, 5.0, -2.0), 180.0),
    ((5.0, 5.0, -4.0), 180.0),
    ((5.0, 0.0, -4.0), 90.0),
    ((0.0, 0.0, -2.0), 0.0),
)
ACCEPTANCE_M = 0.1  # offboard_goto's acceptance radius
GOTO_TIMEOUT_S = 60.0  # PX4 allows 120 s


@pytest.mark.parametrize("seed", SEEDS)
def test_px4_offboard_position_test_five_metre_step_with_a_180_degree_turn(seed):
    sil = started(seed)
    companion = Companion(sil, TrajectorySetpoint(sil.now_s, 0.0, 0.0, -2.0, yaw_rad=0.0))
    assert sil.commands.arm().ok
    assert sil.commands.set_mode(M.OFFBOARD).ok

    def within(x, y, z):
        t = sil.truth
        return math.dist((t.x_m, t.y_m, t.z_m), (x, y, z)) < ACCEPTANCE_M

    assert sil.run_until(lambda: within(0.0, 0.0, -2.0), GOTO_TIMEOUT_S)
    record = Record(sil)
    legs = []
    for target, yaw_deg in PX4_SETPOINTS:
        x, y, z = target
        t0, h_before = sil.now_s, -sil.truth.z_m
        companion.setpoint = TrajectorySetpoint(sil.now_s, x, y, z, yaw_rad=math.remainder(yaw_deg * DEG, 2 * math.pi))
        reached = sil.run_until(lambda target=target: within(*target), GOTO_TIMEOUT_S)
        leg = record.between(t0)
        lowest_allowed = min(h_before, -z)  # the lower of where it was and where it goes
        legs.append(dict(reached=reached, time_s=sil.now_s - t0, below_m=lowest_allowed - float(leg["h"].min()),
                         tilt_deg=float(leg["tilt"].max()) / DEG, tilt_sp_deg=float(leg["tilt_sp"].max()) / DEG,
                         heading_error_deg=heading_error_deg(sil.truth.yaw_rad, yaw_deg),
                         saturated=float(leg["saturated"].mean())))
    for i, leg in enumerate(legs, 1):
        report(f"px4 offboard leg {i}", seed=seed, **leg)
    limit_deg = sil.params["MPC_TILTMAX_AIR"]
    assert all(leg["reached"] for leg in legs)  # 4.3-17 s each
    assert not record.between()["on_ground"].any()
    # The 5 m step with the 180 deg turn at 2 m: nothing lost (0.00 m; 1.9 m and a touch-down before the fix).
    assert legs[0]["below_m"] < 0.3
    # The others: the 2 m descent of the last leg undershoots by the altitude loop's own step overshoot (0.41 m,
    # 20 % as the paper's altitude step); the rest lose nothing (0.01 m).
    assert max(leg["below_m"] for leg in legs[1:3]) < 0.1
    assert legs[3]["below_m"] < 0.6
    for leg in legs:
        assert leg["tilt_sp_deg"] <= limit_deg + 1e-6
        assert leg["tilt_deg"] < limit_deg + 7.5  # 35.8 deg (46-49 deg on the first leg before the fix)
        assert leg["heading_error_deg"] < 8.0  # 3.8 deg: the heading arrives with the position


# --- altitude first when climbing and moving at once ---------------------------------------------------


def climb_while_moving(seed: int, margin: float):
    """From a 2 m hover, a setpoint 8 m north and 3 m up at once: both loops ask more than the motors have."""
    params = Params()
    params.set("MPC_THR_XY_MARG", margin)
    sil = started(seed, params)
    companion = Companion(sil, TrajectorySetpoint(sil.now_s, 0.0, 0.0, -2.0, yaw_rad=0.0))
    assert sil.commands.arm().ok and sil.commands.set_mode(M.OFFBOARD).ok
    sil.run_for(12.0)
    record = Record(sil)
    limits = []
    sil.services.append(lambda now_s: limits.append(sil.vehicle.position_control.tilt_limit))
    t0, h0 = sil.now_s, -sil.truth.z_m
    companion.setpoint = TrajectorySetpoint(sil.now_s, 8.0, 0.0, -5.0, yaw_rad=0.0)
    sil.run_for(8.0)
    a = record.between(t0)
    climbed_s = float(a["t"][np.argmax(a["h"] >= h0 + 0.9 * 3.0)] - t0)
    return sil, a, np.array(limits), climbed_s


@pytest.mark.parametrize("seed", SEEDS)
def test_climbing_while_flying_away_the_tilt_gives_way_to_the_climb(seed):
    sil, a, limits, climbed_s = climb_while_moving(seed, margin=0.3)
    # MPC_THR_XY_MARG 0.5 leaves the 30 deg limit alone (0.95 * sin 30 < 0.5): no vertical priority, for contrast.
    _, _, _, climbed_without_s = climb_while_moving(seed, margin=0.5)
    t_max = sil.params["MPC_THR_MAX"]
    margin_tilt = math.asin(0.3 / t_max)  # 18.4 deg: at full collective, 0.3 horizontal and 0.90 vertical
    report("climb while moving", seed=seed, climbed_90pct_s=climbed_s, without_priority_s=climbed_without_s,
           smallest_tilt_limit_deg=float(limits.min()) / DEG, tilt_sp_deg=float(a["tilt_sp"].max()) / DEG)
    # While the altitude loop asks more than full thrust, the tilt asked is held to the margin's 18.4 deg...
    assert float(limits.min()) == pytest.approx(margin_tilt)
    assert float(np.max(a["tilt_sp"][: len(limits)] - limits[: len(a["tilt_sp"])])) <= 1e-6
    # ...so the climb comes first: 90 % of 3 m in 1.8 s, against 2.0 s with the tilt left at 30 deg.
    assert climbed_s < climbed_without_s - 0.15
    assert not a["on_ground"].any()
