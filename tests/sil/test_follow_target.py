"""FOLLOW_TARGET in lockstep SIL: a target moving on a line and on a circle, its fixes fed at 1 Hz through the
command interface (as FOLLOW_TARGET messages arrive), the vehicle holding station on it.

Checked against the simulator's truth after settling: the horizontal distance to the target (FLW_TGT_DST),
the angle from the target's course (FLW_TGT_FA), the height above home (FLW_TGT_HT) and the heading (facing
the target). The comment beside each bound is the worst measured over the seeds flown.
"""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import FlightMode, FollowTargetFix
from autopilot.navigation.follow_target import TARGET_TIMEOUT_S, TargetFilter
from autopilot.runtime.sil import Sil

M = FlightMode
HEIGHT_M = 10.0
DISTANCE_M = 8.0
SPEED_M_S = 3.0
START_S = 5.0  # the target stands still this long after the mode is entered, then moves


def _wrap_deg(a: float) -> float:
    return math.degrees(math.remainder(math.radians(a), 2.0 * math.pi))


def airborne(seed: int, angle_deg: float = 180.0) -> Sil:
    sil = Sil(seed=seed)
    c, cmd, p = sil.vehicle.commander, sil.vehicle.commands, sil.params
    assert sil.run_until(lambda: c.prearm_check().ok, 20.0), c.prearm_check().reason
    assert cmd.arm().ok
    assert cmd.takeoff(HEIGHT_M).ok
    assert sil.run_until(lambda: c.mode.name is M.HOLD, 30.0)
    p.set_many({"FLW_TGT_HT": HEIGHT_M, "FLW_TGT_DST": DISTANCE_M, "FLW_TGT_FA": angle_deg, "FLW_TGT_MAX_VEL": 8.0})
    return sil


class Target:
    """A target starting below the vehicle, still for START_S, then on a line north or on a circle; its fix
    (true position and velocity) is sent every ``period_s``."""

    def __init__(self, sil: Sil, shape: str, period_s: float = 1.0) -> None:
        pos = sil.vehicle.local_position
        self.x0, self.y0, self.t0 = pos.x_m, pos.y_m, sil.now_s
        self.shape, self.period_s, self.sil = shape, period_s, sil
        self.sent_s = -math.inf
        self.on = True
        sil.services.append(self)

    def at(self, t: float) -> tuple[float, float, float, float]:
        tt = max(t - self.t0 - START_S, 0.0)
        moving = t - self.t0 > START_S
        if self.shape == "line":
            return self.x0 + SPEED_M_S * tt, self.y0, SPEED_M_S if moving else 0.0, 0.0
        r = 30.0
        w = SPEED_M_S / r
        v = SPEED_M_S if moving else 0.0
        return (self.x0 + r * math.sin(w * tt), self.y0 + r * (1.0 - math.cos(w * tt)),
                v * math.cos(w * tt), v * math.sin(w * tt))

    def __call__(self, now_s: float) -> None:
        if self.on and now_s - self.sent_s >= self.period_s - 1e-9:
            self.sent_s = now_s
            x, y, vx, vy = self.at(now_s)
            assert self.sil.vehicle.commands.set_follow_target(FollowTargetFix(now_s, x, y, 0.0, vx, vy, 0.0)).ok


def station_errors(sil: Sil, target: Target, angle_deg: float) -> tuple[float, float, float, float]:
    """(distance error m, angle error deg, height error m, heading error deg) of the vehicle now, by truth."""
    tr = sil.truth
    x, y, vx, vy = target.at(sil.now_s)
    dx, dy = tr.x_m - x, tr.y_m - y
    course = math.degrees(math.atan2(vy, vx))
    angle = math.degrees(math.atan2(dy, dx)) - course
    facing = math.degrees(math.atan2(-dy, -dx))
    home_z = sil.vehicle.commander.home[2]
    return (abs(math.hypot(dx, dy) - DISTANCE_M), abs(_wrap_deg(angle - angle_deg)),
            abs(-(tr.z_m - home_z) - HEIGHT_M), abs(_wrap_deg(math.degrees(tr.yaw_rad) - facing)))


def fly(sil: Sil, target: Target, angle_deg: float, settle_s: float, for_s: float) -> list[tuple]:
    assert sil.vehicle.commands.set_mode(M.FOLLOW_TARGET).ok
    sil.run_for(START_S + settle_s)
    worst = []
    end = sil.now_s + for_s
    while sil.now_s < end:
        sil.run_for(0.5)
        assert sil.vehicle.commander.mode.name is M.FOLLOW_TARGET
        worst.append(station_errors(sil, target, angle_deg))
    return worst


def _max(rows, i):
    return max(r[i] for r in rows)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_follows_a_target_on_a_line_from_behind(seed):
    sil = airborne(seed)
    target = Target(sil, "line")
    rows = fly(sil, target, 180.0, settle_s=10.0, for_s=30.0)
    print("line", seed, [round(_max(rows, i), 3) for i in range(4)])
    assert _max(rows, 0) < 0.4  # distance: 0.155 m worst of seeds 0-2
    assert _max(rows, 1) < 1.0  # angle: 0.16 deg worst
    assert _max(rows, 2) < 0.1  # height: 0.011 m worst
    assert _max(rows, 3) < 2.0  # heading: 0.89 deg worst


@pytest.mark.parametrize("seed", [0, 3])
def test_follows_a_target_on_a_circle_from_its_right(seed):
    sil = airborne(seed, angle_deg=90.0)
    target = Target(sil, "circle")
    rows = fly(sil, target, 90.0, settle_s=15.0, for_s=30.0)
    print("circle", seed, [round(_max(rows, i), 3) for i in range(4)])
    assert _max(rows, 0) < 1.2  # distance: 0.69 m worst of seeds 0 and 3
    assert _max(rows, 1) < 25.0  # angle: 12.9 deg worst (the course estimate lags a turning target)
    assert _max(rows, 2) < 0.5  # height: 0.38 m worst (banked in the turn)
    assert _max(rows, 3) < 35.0  # heading: 20.8 deg worst (the yaw loop lags the bearing's turn)


def test_a_lost_target_is_not_chased_the_vehicle_holds():
    sil = airborne(0)
    target = Target(sil, "line")
    fly(sil, target, 180.0, settle_s=5.0, for_s=1.0)
    target.on = False  # the tracker goes quiet
    sil.run_for(TARGET_TIMEOUT_S + 2.0)  # lost; braking from 3 m/s
    tr = sil.truth
    held = (tr.x_m, tr.y_m)
    sil.run_for(10.0)
    tr = sil.truth
    assert sil.vehicle.commander.mode.name is M.FOLLOW_TARGET
    assert math.hypot(tr.x_m - held[0], tr.y_m - held[1]) < 0.5  # it stays; the target went on 30 m
    assert math.hypot(tr.vx_m_s, tr.vy_m_s) < 0.2


def test_a_velocity_alone_does_not_move_the_vehicle():
    """PX4: a velocity needs a position to integrate from; with none the vehicle holds."""
    sil = airborne(0)
    cmd = sil.vehicle.commands
    start = (sil.truth.x_m, sil.truth.y_m)
    assert cmd.set_mode(M.FOLLOW_TARGET).ok

    def velocity_only(now_s):
        cmd.set_follow_target(FollowTargetFix(now_s, vx_m_s=2.0, vy_m_s=1.0, vz_m_s=0.5))

    sil.services.append(velocity_only)
    sil.run_for(15.0)
    tr = sil.truth
    assert math.hypot(tr.x_m - start[0], tr.y_m - start[1]) < 0.5


def test_the_command_interface_refuses_bad_fixes():
    sil = Sil(seed=0)
    cmd = sil.vehicle.commands
    assert not cmd.set_follow_target(FollowTargetFix(0.0)).ok  # nothing in it
    assert not cmd.set_follow_target(FollowTargetFix(0.0, x_m=1.0)).ok  # x without y
    assert not cmd.set_follow_target(FollowTargetFix(0.0, 1.0, math.inf)).ok
    assert not cmd.set_follow_target((0.0, 1.0, 2.0)).ok
    assert cmd.set_follow_target(FollowTargetFix(0.0, 1.0, 2.0)).ok


# --- the filter on its own ----------------------------------------------------------------------------------


def test_the_filter_predicts_between_fixes_and_smooths_noise():
    import random

    rng = random.Random(1)
    f = TargetFilter(0.1)
    errors = []
    for k in range(60):
        t = float(k)
        f.update(t, 2.0 * t + rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0), math.nan, math.nan, math.nan, math.nan)
        if k > 20:
            e = f.estimate(t + 0.5)
            errors.append((e.x_m - 2.0 * (t + 0.5), e.vx_m_s - 2.0))
    # Velocity learnt from positions alone, to within the noise; prediction half a second ahead.
    assert max(abs(v) for _, v in errors) < 1.0
    assert sum(abs(x) for x, _ in errors) / len(errors) < 1.0  # below the fixes' own 1 m noise (0.8 m mean)
    assert f.estimate(59.0 + TARGET_TIMEOUT_S + 0.1) is None  # lost


def test_the_filter_integrates_a_velocity_only_after_a_position():
    f = TargetFilter(0.1)
    f.update(0.0, math.nan, math.nan, math.nan, 1.0, 0.0, math.nan)
    assert f.estimate(0.0) is None
    f.update(1.0, 5.0, 5.0, math.nan, math.nan, math.nan, math.nan)
    for k in range(2, 6):
        f.update(float(k), math.nan, math.nan, math.nan, 1.0, 0.0, math.nan)
    e = f.estimate(5.0)
    assert e.x_m > 6.0 and e.vx_m_s > 0.9 and e.y_m == pytest.approx(5.0)
