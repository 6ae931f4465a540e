"""The densify-and-pass trajectory: points, passing, holding, events, speeds."""

from __future__ import annotations

import math

import pytest

from autopilot.navigation.trajectory import Trajectory, Waypoint, point_count, segment_points


def _dist(a, b) -> float:
    return math.dist(tuple(a)[:3], tuple(b)[:3])


def _speed(sp) -> float:
    return math.sqrt(sp.vx_m_s**2 + sp.vy_m_s**2 + sp.vz_m_s**2)


def fly(traj: Trajectory, start, t_end_s: float, dt: float = 0.02, kp: float = 2.0, v_max: float = 4.0):
    """A kinematic vehicle: velocity = feed-forward + kp * position error, limited. Returns the log."""
    x, y, z = start
    log = []
    t = 0.0
    while t < t_end_s:
        sp = traj.update((x, y, z), t)
        ff = (0.0, 0.0, 0.0) if math.isnan(sp.vx_m_s) else (sp.vx_m_s, sp.vy_m_s, sp.vz_m_s)
        v = [ff[0] + kp * (sp.x_m - x), ff[1] + kp * (sp.y_m - y), ff[2] + kp * (sp.z_m - z)]
        n = math.sqrt(sum(c * c for c in v))
        if n > v_max:
            v = [c * v_max / n for c in v]
        x, y, z = x + v[0] * dt, y + v[1] * dt, z + v[2] * dt
        log.append((t, (x, y, z), sp, traj.reached, traj.finished))
        t += dt
    return log


# --- densification ---------------------------------------------------------------------------------


def test_points_every_step_then_the_waypoint():
    pts = list(segment_points((0.0, 0.0, 0.0), (2.2, 0.0, 0.0), 0.5))
    assert [round(p[0], 9) for p in pts] == [0.5, 1.0, 1.5, 2.0, 2.2]
    assert point_count(2.2, 0.5) == 5


def test_exact_multiple_has_no_extra_point_and_spacing_is_the_step():
    pts = list(segment_points((0.0, 0.0, -1.0), (3.0, 4.0, -1.0), 1.0))  # 5 m long
    assert len(pts) == 5 == point_count(5.0, 1.0)
    prev = (0.0, 0.0, -1.0)
    for p in pts:
        assert _dist(prev, p) == pytest.approx(1.0)
        assert p[2] == -1.0
        prev = p
    assert pts[-1] == (3.0, 4.0, -1.0)
    # 0.3 / 0.1 is 2.9999999999999996 in floating point: still 3 points, not 4.
    assert point_count(0.3, 0.1) == 3


def test_trajectory_walks_the_same_points_as_segment_points():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([(2.2, 0.0, -1.0)], (0.0, 0.0, -1.0))
    assert traj.point_count == 5
    seen = []
    for p in segment_points((0.0, 0.0, -1.0), (2.2, 0.0, -1.0), 0.5):
        assert traj.target == pytest.approx(p)
        seen.append(traj.target)
        traj.update(p, 0.0)  # the vehicle sits on the point: passed
    assert len(seen) == 5
    assert traj.finished


def test_points_are_generated_lazily():
    gen = segment_points((0.0, 0.0, 0.0), (1e12, 0.0, 0.0), 0.01)  # 1e14 points: a list would not fit
    assert next(gen) == pytest.approx((0.01, 0.0, 0.0))
    traj = Trajectory(step_m=0.05, accept_radius_m=0.01, cruise_speed_m_s=2.0)
    traj.start([(1e7, 0.0, 0.0)], (0.0, 0.0, 0.0))
    assert traj.point_count == 200_000_000
    sp = traj.update((123456.78, 0.0, 0.0), 0.0)  # projection pass lands mid-segment directly
    assert sp.x_m == pytest.approx(123456.80)
    assert traj.point_index == 2_469_136


# --- passing ---------------------------------------------------------------------------------------


def test_point_is_passed_inside_the_radius_only():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([(2.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    sp = traj.update((0.0, 0.0, 0.0), 0.0)
    assert (sp.x_m, sp.y_m, sp.z_m) == pytest.approx((0.5, 0.0, 0.0))
    sp = traj.update((0.3, 0.25, 0.0), 0.1)  # 0.32 m from the point, and behind it
    assert sp.x_m == pytest.approx(0.5)
    sp = traj.update((0.35, 0.1, 0.0), 0.2)  # 0.18 m away, still behind it along the line
    assert sp.x_m == pytest.approx(1.0)
    assert traj.point_index == 2


def test_projection_beyond_a_point_passes_it_even_far_off_the_line():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([(4.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    traj.update((0.0, 0.0, 0.0), 0.0)
    sp = traj.update((1.2, 1.5, 0.0), 0.1)  # a gust threw it 1.5 m sideways and past two points
    assert (sp.x_m, sp.y_m) == pytest.approx((1.5, 0.0))  # the first point ahead, back on the line


def test_projection_never_passes_the_waypoint_itself():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([(2.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    sp = traj.update((3.0, 0.0, 0.0), 0.0)  # overshot by 1 m
    assert (sp.x_m, sp.y_m, sp.z_m) == (2.0, 0.0, 0.0)
    assert traj.reached == () and not traj.finished
    traj.update((2.1, 0.0, 0.0), 0.1)
    assert traj.reached == (0,) and traj.finished


def test_holds_the_last_point_with_no_velocity_once_finished():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.3, cruise_speed_m_s=1.0)
    traj.start([(1.0, 1.0, -2.0, math.nan, 0.0, 0.7)], (0.0, 0.0, -2.0))
    fly(traj, (0.0, 0.0, -2.0), 5.0)
    assert traj.finished
    for pos in [(1.1, 1.0, -2.0), (3.0, -2.0, -1.0)]:  # wherever it drifts, the target stays
        sp = traj.update(pos, 10.0)
        assert (sp.x_m, sp.y_m, sp.z_m) == (1.0, 1.0, -2.0)
        assert math.isnan(sp.vx_m_s) and math.isnan(sp.vy_m_s) and math.isnan(sp.vz_m_s)
        assert sp.yaw_rad == 0.7
        assert traj.reached == ()


def test_velocity_is_nan_while_the_final_point_is_the_target():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.1, cruise_speed_m_s=1.0)
    traj.start([(1.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    sp = traj.update((0.0, 0.0, 0.0), 0.0)
    assert sp.vx_m_s > 0.0
    sp = traj.update((0.5, 0.0, 0.0), 0.1)
    assert sp.x_m == 1.0 and math.isnan(sp.vx_m_s)


def test_reached_events_once_each_flying_the_square():
    square = [(2.0, 2.0, -2.0), (-2.0, 2.0, -2.0), (-2.0, -2.0, -2.0), (2.0, -2.0, -2.0), (2.0, 2.0, -2.0)]
    traj = Trajectory(step_m=0.5, accept_radius_m=0.3, cruise_speed_m_s=2.0)
    traj.start(square, (0.0, 0.0, -2.0))
    log = fly(traj, (0.0, 0.0, -2.0), 40.0)
    events = [i for _, _, _, reached, _ in log for i in reached]
    assert events == [0, 1, 2, 3, 4]
    assert traj.finished
    assert _dist(log[-1][1], square[-1]) < 0.3
    # Once on the square (after the diagonal first leg) it stays near the legs.
    on_square = False
    worst = 0.0
    for _, (x, y, _), _, reached, _ in log:
        on_square = on_square or 0 in reached
        if on_square:
            worst = max(worst, min(abs(abs(x) - 2.0), abs(abs(y) - 2.0)))
    assert worst < 0.35


def test_waypoint_index_follows_the_legs_and_segments_start_at_the_previous_waypoint():
    traj = Trajectory(step_m=1.0, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([(1.0, 0.0, 0.0), (1.0, 3.0, 0.0)], (0.0, 0.0, 0.0))
    traj.update((1.1, 0.0, 0.0), 0.0)
    assert traj.reached == (0,)
    assert traj.waypoint_index == 1
    assert traj.target == pytest.approx((1.0, 1.0, 0.0))  # 1 m from waypoint 0, not from the vehicle


# --- per-waypoint settings, speed --------------------------------------------------------------------


def test_hold_time_at_a_waypoint():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([Waypoint(1.0, 0.0, 0.0, hold_time_s=2.0), Waypoint(2.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    sp = traj.update((1.05, 0.0, 0.0), 10.0)
    assert traj.reached == (0,) and traj.holding
    assert sp.x_m == 1.0 and math.isnan(sp.vx_m_s)
    sp = traj.update((1.05, 0.0, 0.0), 11.99)
    assert traj.holding and traj.reached == () and sp.x_m == 1.0
    sp = traj.update((1.05, 0.0, 0.0), 12.0)
    assert not traj.holding and traj.waypoint_index == 1
    assert sp.x_m == pytest.approx(1.5) and sp.vx_m_s > 0.0


def test_infinite_hold_never_moves_on():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([Waypoint(0.0, 0.0, 0.0, hold_time_s=math.inf), (5.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    traj.update((0.0, 0.0, 0.0), 0.0)
    traj.update((0.0, 0.0, 0.0), 1e9)
    assert traj.holding and traj.waypoint_index == 0 and not traj.finished


def test_per_waypoint_acceptance_radius():
    traj = Trajectory(step_m=5.0, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([Waypoint(2.0, 0.0, 0.0, accept_radius_m=1.0), (2.0, 5.0, 0.0)], (0.0, 0.0, 0.0))
    traj.update((1.2, 0.0, 0.0), 0.0)  # 0.8 m short: inside its own 1 m, outside the default 0.2 m
    assert traj.reached == (0,)
    traj.update((2.0, 4.5, 0.0), 0.1)  # 0.5 m from the last one, which uses the default radius
    assert traj.reached == () and not traj.finished


def test_feed_forward_at_cruise_along_the_segment_and_speed_change_mid_flight():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=2.0, decel_m_s2=1.0)
    traj.start([(0.0, 30.0, -40.0)], (0.0, 0.0, 0.0))  # 50 m along (0, 0.6, -0.8)
    sp = traj.update((0.0, 0.0, 0.0), 0.0)
    assert (sp.vx_m_s, sp.vy_m_s, sp.vz_m_s) == pytest.approx((0.0, 1.2, -1.6))
    traj.set_cruise_speed(1.0)
    sp = traj.update((0.0, 0.0, 0.0), 0.1)
    assert _speed(sp) == pytest.approx(1.0)
    assert traj.cruise_speed_m_s == 1.0


def test_speed_tapers_before_the_final_point():
    traj = Trajectory(step_m=0.25, accept_radius_m=0.1, cruise_speed_m_s=3.0, decel_m_s2=1.0)
    traj.start([(10.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    sp = traj.update((9.5, 0.0, 0.0), 0.0)  # 0.5 m to go, targeting 9.75
    assert sp.x_m == pytest.approx(9.75)
    assert sp.vx_m_s == pytest.approx(math.sqrt(2.0 * 1.0 * 0.5))
    sp = traj.update((2.0, 0.0, 0.0), 0.1)
    assert sp.vx_m_s == pytest.approx(3.0)


def test_corner_speed_depends_on_the_turn():
    def speed_near_corner(second):
        traj = Trajectory(step_m=0.25, accept_radius_m=0.05, cruise_speed_m_s=2.0, decel_m_s2=1.0)
        traj.start([(10.0, 0.0, 0.0), second], (0.0, 0.0, 0.0))
        return traj.update((9.6, 0.0, 0.0), 0.0).vx_m_s

    assert speed_near_corner((20.0, 0.0, 0.0)) == pytest.approx(2.0)  # straight on: no slowing
    assert speed_near_corner((10.0, 10.0, 0.0)) == pytest.approx(math.sqrt(2.0 * 0.4))  # 90 degrees: stop
    v45 = math.sqrt((2.0 * math.cos(math.pi / 4)) ** 2 + 2.0 * 0.4)  # 45 degrees: keep cos of the speed
    assert speed_near_corner((20.0, 10.0, 0.0)) == pytest.approx(v45)
    assert v45 < 2.0


def test_a_corner_passed_wide_of_its_radius_is_flown_back_to_and_reached():
    """A vehicle whose position loop is slow next to the corner speed passes the corner outside its radius; the
    feed-forward along the leg must not then hold it beyond the waypoint (where kp x error balances it) for ever."""
    traj = Trajectory(step_m=0.5, accept_radius_m=0.3, cruise_speed_m_s=3.0, decel_m_s2=1.0)
    corner = [(20.0, 0.0, 0.0), (40.0, 20.0, 0.0)]  # a 45 degree turn: the corner is flown at 0.7 of the speed
    traj.start(corner, (0.0, 1.5, 0.0))  # a leg begun 1.5 m to the side of it
    stop_past = traj.update((20.5, 1.0, 0.0), 0.0)  # beyond the corner's plane, 1.1 m from the corner
    assert (stop_past.x_m, stop_past.y_m) == (20.0, 0.0)
    assert (stop_past.vx_m_s, stop_past.vy_m_s, stop_past.vz_m_s) == (0.0, 0.0, 0.0)
    traj.start(corner, (0.0, 1.5, 0.0))
    log = fly(traj, (0.0, 1.5, 0.0), 30.0, kp=0.3, v_max=3.0)
    reached = [i for _, _, _, r, _ in log for i in r]
    assert reached == [0, 1] and log[-1][4]


def test_per_waypoint_speed():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=2.0)
    traj.start([Waypoint(0.0, 0.0, -20.0, speed_m_s=0.5)], (0.0, 0.0, 0.0))
    assert traj.update((0.0, 0.0, 0.0), 0.0).vz_m_s == pytest.approx(-0.5)


def test_yaw_is_nan_unless_the_waypoint_gives_one():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.2, cruise_speed_m_s=1.0)
    traj.start([(1.0, 0.0, 0.0), Waypoint(2.0, 0.0, 0.0, yaw_rad=1.0)], (0.0, 0.0, 0.0))
    assert math.isnan(traj.update((0.0, 0.0, 0.0), 0.0).yaw_rad)
    traj.update((1.0, 0.0, 0.0), 0.1)
    assert traj.update((1.0, 0.0, 0.0), 0.2).yaw_rad == 1.0


def test_step_change_mid_segment_keeps_passed_points_passed():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.1, cruise_speed_m_s=1.0)
    traj.start([(10.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    traj.update((2.0, 0.0, 0.0), 0.0)  # passed 0.5 .. 2.0, targets 2.5
    assert traj.target[0] == pytest.approx(2.5)
    traj.set_config(step_m=1.0)
    assert traj.target[0] == pytest.approx(3.0)
    assert traj.point_count == 10


# --- refusals ------------------------------------------------------------------------------------------


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        Trajectory(step_m=0.0, accept_radius_m=0.3, cruise_speed_m_s=1.0)
    traj = Trajectory(step_m=0.5, accept_radius_m=0.3, cruise_speed_m_s=1.0)
    with pytest.raises(RuntimeError):
        traj.update((0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError):
        traj.start([], (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="waypoint 1: y_m"):
        traj.start([(1.0, 0.0, 0.0), (1.0, math.nan, 0.0)], (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="accept_radius_m"):
        traj.start([Waypoint(1.0, 0.0, 0.0, accept_radius_m=-1.0)], (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        traj.set_config(step_m=1.0, cruise_speed_m_s=-1.0)
    assert traj.step_m == 0.5  # a refused change changes nothing


def test_nan_position_makes_no_progress():
    traj = Trajectory(step_m=0.5, accept_radius_m=0.3, cruise_speed_m_s=1.0)
    traj.start([(0.0, 0.0, 0.0)], (0.0, 0.0, 0.0))
    sp = traj.update((math.nan, 0.0, 0.0), 0.0)
    assert not traj.finished and traj.reached == ()
    assert sp.x_m == 0.0
