"""Mission items, validation, and the runner walking them."""

from __future__ import annotations

import math

import pytest

from autopilot.navigation.mission import Action, Command, Mission, MissionError, MissionItem, MissionRunner
from autopilot.navigation.trajectory import Trajectory

C = Command


def _runner(cruise: float = 2.0) -> MissionRunner:
    return MissionRunner(Trajectory(step_m=0.5, accept_radius_m=0.3, cruise_speed_m_s=cruise), takeoff_speed_m_s=1.5)


class Sim:
    """A kinematic vehicle on the ground at the origin: follows the setpoint, descends when told to land."""

    def __init__(self, runner: MissionRunner, dt: float = 0.02) -> None:
        self.runner, self.dt = runner, dt
        self.t = 0.0
        self.pos = [0.0, 0.0, 0.0]
        self.landed = True
        self.log = []

    def step(self):
        st = self.runner.update(self.t, tuple(self.pos), self.landed)
        sp = st.setpoint
        if st.action is Action.LAND:
            target = [sp.x_m, sp.y_m, 0.0]
            ff = [0.0, 0.0, 0.7]
        elif st.action is Action.RTL:
            target, ff = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        else:
            target = [sp.x_m, sp.y_m, sp.z_m]
            ff = [0.0 if math.isnan(v) else v for v in (sp.vx_m_s, sp.vy_m_s, sp.vz_m_s)]
        v = [f + 2.0 * (a - p) for f, a, p in zip(ff, target, self.pos, strict=True)]
        n = math.sqrt(sum(c * c for c in v))
        v = [c * min(1.0, 3.0 / n) for c in v] if n > 0 else v
        self.pos = [p + c * self.dt for p, c in zip(self.pos, v, strict=True)]
        self.pos[2] = min(self.pos[2], 0.0)  # the ground
        self.landed = self.pos[2] > -0.02 and st.action in (Action.LAND, Action.RTL)
        if st.action is Action.TAKEOFF or self.pos[2] < -0.1:
            self.landed = False
        self.log.append((self.t, tuple(self.pos), st))
        self.t += self.dt
        return st

    def run(self, t_end_s: float):
        while self.t < t_end_s:
            self.step()
        return self.log


def _actions(log) -> list[Action]:
    out = []
    for _, _, st in log:
        if not out or out[-1] is not st.action:
            out.append(st.action)
    return out


def _reached(log) -> list[int]:
    return [s for _, _, st in log for s in st.reached]


# --- validation --------------------------------------------------------------------------------------


def test_items_are_immutable():
    item = MissionItem(0, C.WAYPOINT, 1.0, 2.0, -3.0)
    with pytest.raises(AttributeError):
        item.x_m = 5.0


@pytest.mark.parametrize(
    ("item", "words"),
    [
        (MissionItem(1, C.WAYPOINT, math.nan, 0.0, -2.0), ["item 1", "WAYPOINT", "x_m"]),
        (MissionItem(1, C.WAYPOINT, 1.0, math.inf, -2.0), ["item 1", "y_m"]),
        (MissionItem(1, C.WAYPOINT, 1.0, 0.0, -2.0, acceptance_radius_m=-0.5), ["item 1", "acceptance_radius_m"]),
        (MissionItem(1, C.WAYPOINT, 1.0, 0.0, -2.0, hold_time_s=-1.0), ["item 1", "hold_time_s"]),
        (MissionItem(1, C.WAYPOINT, 1.0, 0.0, -2.0, yaw_rad=math.inf), ["yaw_rad"]),
        (MissionItem(1, C.TAKEOFF), ["item 1", "TAKEOFF", "z_m"]),
        (MissionItem(1, C.LOITER_TIME, 1.0, math.nan, math.nan, hold_time_s=3.0), ["LOITER_TIME", "all"]),
        (MissionItem(1, C.LAND, 1.0), ["LAND", "x_m and y_m"]),
        (MissionItem(1, C.CHANGE_SPEED, speed_m_s=0.0), ["CHANGE_SPEED", "speed_m_s"]),
        (MissionItem(5, C.RETURN_TO_LAUNCH), ["item 1", "seq 5"]),
    ],
)
def test_validation_names_the_item_and_the_field(item, words):
    with pytest.raises(MissionError) as err:
        Mission([MissionItem(0, C.TAKEOFF, z_m=-2.0), item])
    for w in words:
        assert w in str(err.value)


def test_valid_mission_is_a_tuple_of_items():
    items = [
        MissionItem(0, C.TAKEOFF, z_m=-2.0),
        MissionItem(1, C.WAYPOINT, 1.0, 0.0, -2.0),
        MissionItem(2, C.LOITER_TIME, hold_time_s=2.0),  # here
        MissionItem(3, C.LAND),
    ]
    m = Mission(items)
    assert len(m) == 4 and m[1] is items[1] and m.items == tuple(items)
    assert isinstance(MissionError("x"), ValueError)


# --- the runner ------------------------------------------------------------------------------------


TAKEOFF_TWO_WAYPOINTS_LAND = Mission(
    [
        MissionItem(0, C.TAKEOFF, z_m=-2.0),
        MissionItem(1, C.WAYPOINT, 3.0, 0.0, -2.0),
        MissionItem(2, C.WAYPOINT, 3.0, 3.0, -2.0),
        MissionItem(3, C.LAND),
    ]
)


def test_takeoff_waypoints_land():
    runner = _runner()
    runner.load(TAKEOFF_TWO_WAYPOINTS_LAND)
    sim = Sim(runner)
    first = sim.step()
    assert first.action is Action.TAKEOFF and first.seq == 0
    assert (first.setpoint.x_m, first.setpoint.y_m) == (0.0, 0.0)  # climbs straight up
    assert first.setpoint.vz_m_s == pytest.approx(-1.5)  # at the take-off speed
    log = sim.run(30.0)
    assert _actions(log) == [Action.TAKEOFF, Action.FLY, Action.LAND]
    assert _reached(log) == [0, 1, 2, 3]
    seqs = [st.seq for _, _, st in log]
    assert seqs == sorted(seqs)  # walks forward only
    assert log[-1][2].finished and sim.landed
    assert log[-1][1][0] == pytest.approx(3.0, abs=0.3) and log[-1][1][1] == pytest.approx(3.0, abs=0.3)
    land = next(st for _, _, st in log if st.action is Action.LAND)
    assert math.isnan(land.setpoint.z_m) and land.seq == 3  # the commander's land mode owns the descent


def test_land_at_a_position_flies_there_first():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.TAKEOFF, z_m=-2.0), MissionItem(1, C.LAND, 2.0, -2.0)]))
    log = Sim(runner).run(20.0)
    assert _actions(log) == [Action.TAKEOFF, Action.FLY, Action.LAND]
    flying = [p for _, p, st in log if st.action is Action.FLY]
    assert all(p[2] < -1.7 for p in flying)  # the approach keeps its altitude
    land = next(st for _, _, st in log if st.action is Action.LAND)
    assert (land.setpoint.x_m, land.setpoint.y_m) == (2.0, -2.0)
    assert _reached(log) == [0, 1]


def test_rtl_with_items_after_it_is_an_action_until_landed():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.WAYPOINT, 1.0, 0.0, -2.0), MissionItem(1, C.RETURN_TO_LAUNCH),
                         MissionItem(2, C.TAKEOFF, z_m=-2.0)]))
    st = runner.update(0.0, (1.0, 0.0, -2.0), False)
    assert st.action is Action.RTL and st.seq == 1 and st.reached == (0,)
    assert math.isnan(st.setpoint.x_m)
    st = runner.update(1.0, (0.0, 0.0, -1.0), False)
    assert st.action is Action.RTL and not st.finished and st.reached == ()
    st = runner.update(2.0, (0.0, 0.0, 0.0), True)
    assert not st.finished and st.reached == (1,) and st.seq == 2


def test_a_last_rtl_finishes_the_mission_as_the_return_begins():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.WAYPOINT, 1.0, 0.0, -2.0), MissionItem(1, C.PAYLOAD),
                         MissionItem(2, C.RETURN_TO_LAUNCH)]))
    st = runner.update(0.0, (1.0, 0.0, -2.0), False)
    assert st.action is Action.RTL and st.finished and st.seq == 2 and st.reached == (0, 1, 2)
    st = runner.update(1.0, (0.0, 0.0, -1.0), False)
    assert st.action is Action.RTL and st.finished and st.reached == ()  # each reported once


def test_delay_holds_where_the_vehicle_is_and_payload_items_pass_in_order():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.WAYPOINT, 1.0, 0.0, -2.0), MissionItem(1, C.PAYLOAD),
                         MissionItem(2, C.DELAY, hold_time_s=2.0), MissionItem(3, C.PAYLOAD),
                         MissionItem(4, C.WAYPOINT, 3.0, 0.0, -2.0)]))
    st = runner.update(0.0, (1.0, 0.0, -2.0), False)
    assert st.reached[:2] == (0, 1)
    t, seen = 0.0, list(st.reached)
    holds = []
    while t < 3.0:
        t += 0.05
        st = runner.update(t, (1.0, 0.0, -2.0), False)
        seen += st.reached
        if st.seq == 2:
            holds.append((t, st.action, st.setpoint.x_m))
    assert seen[:4] == [0, 1, 2, 3]
    assert holds and holds[-1][0] >= 1.9  # held about its 2 s
    assert all(action is Action.HOLD and abs(x - 1.0) < 1e-6 for _, action, x in holds)  # where it was


def test_delay_and_payload_items_take_no_position():
    with pytest.raises(MissionError, match="must be NaN"):
        Mission([MissionItem(0, C.DELAY, 1.0, 0.0, -2.0, hold_time_s=1.0)])
    with pytest.raises(MissionError, match="hold_time_s"):
        Mission([MissionItem(0, C.DELAY, hold_time_s=-1.0)])


def test_loiter_time_holds_then_goes_on():
    runner = _runner()
    runner.load(
        Mission(
            [
                MissionItem(0, C.LOITER_TIME, 0.0, 0.0, -2.0, hold_time_s=3.0),
                MissionItem(1, C.WAYPOINT, 2.0, 0.0, -2.0),
            ]
        )
    )
    st = runner.update(10.0, (0.0, 0.0, -2.0), False)
    assert st.action is Action.HOLD and st.seq == 0 and st.reached == (0,)
    st = runner.update(12.9, (0.0, 0.0, -2.0), False)
    assert st.action is Action.HOLD and st.seq == 0
    st = runner.update(13.0, (0.0, 0.0, -2.0), False)
    assert st.action is Action.FLY and st.seq == 1


def test_loiter_unlimited_holds_forever_where_it_is():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.LOITER_UNLIM), MissionItem(1, C.WAYPOINT, 9.0, 0.0, -2.0)]))
    st = runner.update(0.0, (1.0, 2.0, -3.0), False)
    for t in (1.0, 1e6):
        st = runner.update(t, (1.1, 2.0, -3.0), False)
    assert st.action is Action.HOLD and st.seq == 0 and not st.finished
    assert (st.setpoint.x_m, st.setpoint.y_m, st.setpoint.z_m) == (1.0, 2.0, -3.0)


def test_change_speed_applies_after_the_waypoint_before_it():
    runner = _runner(cruise=2.0)
    runner.load(
        Mission(
            [
                MissionItem(0, C.WAYPOINT, 10.0, 0.0, -2.0),
                MissionItem(1, C.CHANGE_SPEED, speed_m_s=0.5),
                MissionItem(2, C.WAYPOINT, 10.0, 10.0, -2.0),
            ]
        )
    )
    st = runner.update(0.0, (0.0, 0.0, -2.0), False)
    assert st.setpoint.vx_m_s == pytest.approx(2.0) and st.seq == 0
    st = runner.update(1.0, (10.0, 0.0, -2.0), False)
    assert st.reached == (0, 1) and st.seq == 2
    st = runner.update(2.0, (10.0, 0.0, -2.0), False)
    assert st.setpoint.vy_m_s == pytest.approx(0.5)
    assert runner.trajectory.cruise_speed_m_s == 0.5


def test_set_current_jumps_from_where_the_vehicle_is():
    runner = _runner()
    runner.load(
        Mission(
            [
                MissionItem(0, C.WAYPOINT, 10.0, 0.0, -2.0),
                MissionItem(1, C.WAYPOINT, 10.0, 10.0, -2.0),
                MissionItem(2, C.WAYPOINT, 0.0, 10.0, -2.0),
            ]
        )
    )
    runner.update(0.0, (0.0, 0.0, -2.0), False)
    runner.set_current(2)
    st = runner.update(0.1, (1.0, 0.0, -2.0), False)
    assert st.seq == 2 and runner.current_seq == 2
    # The new leg starts at the vehicle: (1, 0) -> (0, 10), first point 0.5 m along it.
    d = math.hypot(st.setpoint.x_m - 1.0, st.setpoint.y_m)
    assert d == pytest.approx(0.5)
    assert st.setpoint.y_m > 0.4
    with pytest.raises(ValueError):
        runner.set_current(3)


def test_set_current_restarts_a_finished_mission():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.WAYPOINT, 0.0, 0.0, -2.0)]))
    st = runner.update(0.0, (0.0, 0.0, -2.0), False)
    assert st.finished and st.reached == (0,) and st.action is Action.HOLD
    runner.set_current(0)
    assert not runner.finished
    st = runner.update(1.0, (0.0, 0.0, -2.0), False)
    assert st.reached == (0,)


def test_takeoff_already_high_is_done_at_once():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.TAKEOFF, z_m=-2.0), MissionItem(1, C.WAYPOINT, 5.0, 0.0, -5.0)]))
    st = runner.update(0.0, (0.0, 0.0, -5.0), False)
    assert st.reached == (0,) and st.action is Action.FLY and st.seq == 1


def test_finished_mission_holds_the_last_point():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.WAYPOINT, 1.0, 0.0, -2.0, yaw_rad=0.5)]))
    runner.update(0.0, (1.0, 0.0, -2.0), False)
    st = runner.update(1.0, (1.4, 0.3, -2.2), False)
    assert st.finished and st.action is Action.HOLD and st.reached == ()
    assert (st.setpoint.x_m, st.setpoint.y_m, st.setpoint.z_m, st.setpoint.yaw_rad) == (1.0, 0.0, -2.0, 0.5)
    assert math.isnan(st.setpoint.vx_m_s)


def test_empty_mission_holds_where_it_is():
    runner = _runner()
    st = runner.update(0.0, (1.0, 2.0, -3.0), False)
    assert st.finished and st.seq == -1 and st.action is Action.HOLD
    assert (st.setpoint.x_m, st.setpoint.y_m, st.setpoint.z_m) == (1.0, 2.0, -3.0)


def test_progress_is_current_seq_count_and_finished_at_every_step():
    """``progress`` (the vehicle's MISSION_CURRENT key, read every tick) is the three properties in one call."""
    runner = _runner()
    assert runner.progress == (runner.current_seq, 0, runner.finished)
    runner.load(TAKEOFF_TWO_WAYPOINTS_LAND)
    sim = Sim(runner)
    seen = set()
    for _ in range(int(30.0 / sim.dt)):
        sim.step()
        assert runner.progress == (runner.current_seq, len(runner.mission), runner.finished)
        seen.add(runner.progress)
    assert {seq for seq, _, _ in seen} == {0, 1, 2, 3} and (3, 4, True) in seen  # it walked every item to the end
