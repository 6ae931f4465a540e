"""DO_JUMP and COMPONENT_ARM_DISARM items in the runner (navigation.mission), flown by the kinematic vehicle of
test_mission: jumps resolved and counted as PX4's navigator does, never current nor reached themselves."""

from __future__ import annotations

import pytest

from autopilot.navigation.mission import Command, Mission, MissionError, MissionItem
from tests.unit.test_mission import Sim, _runner

C = Command
ALT = -3.0


def _jump_mission(repeats: int, target: int = 1) -> Mission:
    """PX4's test_multicopter_mission_do_jump shape, 4 m legs: take-off, two corners, the jump, one corner, land."""
    return Mission([
        MissionItem(0, C.TAKEOFF, z_m=ALT),
        MissionItem(1, C.WAYPOINT, 4.0, 0.0, ALT),
        MissionItem(2, C.WAYPOINT, 4.0, 4.0, ALT),
        MissionItem(3, C.JUMP, jump_seq=target, repeat_count=repeats),
        MissionItem(4, C.WAYPOINT, 0.0, 4.0, ALT),
        MissionItem(5, C.LAND),
    ])


def _fly(runner, t_end_s: float = 120.0):
    sim = Sim(runner)
    reached, current = [], []
    while sim.t < t_end_s and not runner.finished:
        st = sim.step()
        reached += st.reached
        if not current or current[-1] != st.seq:
            current.append(st.seq)
    return sim, reached, current


@pytest.mark.parametrize("repeats", [0, 1, 2])
def test_a_jump_repeats_its_loop_the_given_number_of_times(repeats):
    runner = _runner()
    runner.load(_jump_mission(repeats))
    sim, reached, current = _fly(runner)
    assert runner.finished
    assert reached == [0] + [1, 2] * (repeats + 1) + [4, 5]
    assert 3 not in current  # the jump is never the current item (MISSION_CURRENT shows where it goes)
    assert runner.jumps_made(3) == repeats
    assert abs(sim.pos[0]) < 0.3 and abs(sim.pos[1] - 4.0) < 0.3 and sim.landed  # landed at item 4's corner


def test_counts_start_again_with_a_new_load_or_a_restart_after_the_end():
    runner = _runner()
    mission = _jump_mission(1)
    runner.load(mission)
    _fly(runner)
    assert runner.jumps_made(3) == 1
    runner.reset()  # what the mission mode does when entered after the mission finished
    assert runner.jumps_made(3) == 0
    _, reached, _ = _fly(runner)
    assert reached == [0, 1, 2, 1, 2, 4, 5]


def test_set_current_onto_a_jump_resolves_it_now_and_counts_it():
    runner = _runner()
    runner.load(_jump_mission(1))
    runner.set_current(3)
    assert runner.current_seq == 1 and runner.jumps_made(3) == 1  # resolved to the target, the jump used up
    runner.set_current(3)
    assert runner.current_seq == 4 and runner.jumps_made(3) == 1  # exhausted: the item after it


def test_set_current_onto_an_exhausted_last_jump_finishes_showing_the_last_item_not_the_jump():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.TAKEOFF, z_m=ALT), MissionItem(1, C.WAYPOINT, 2.0, 0.0, ALT),
                         MissionItem(2, C.JUMP, jump_seq=1, repeat_count=0)]))
    runner.set_current(2)
    assert runner.finished and runner.current_seq == 1


def test_an_exhausted_jump_as_the_last_item_finishes_the_mission():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.TAKEOFF, z_m=ALT), MissionItem(1, C.WAYPOINT, 2.0, 0.0, ALT),
                         MissionItem(2, C.JUMP, jump_seq=1, repeat_count=1)]))
    _, reached, current = _fly(runner, 60.0)
    assert runner.finished and reached == [0, 1, 1]
    assert current[-1] == 1  # the last item flown, not the jump


def test_a_jump_onto_a_jump_is_followed_and_both_are_counted():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.TAKEOFF, z_m=ALT), MissionItem(1, C.WAYPOINT, 2.0, 0.0, ALT),
                         MissionItem(2, C.JUMP, jump_seq=3, repeat_count=1),
                         MissionItem(3, C.JUMP, jump_seq=1, repeat_count=1),
                         MissionItem(4, C.WAYPOINT, 0.0, 0.0, ALT)]))
    _, reached, _ = _fly(runner, 60.0)
    # 1, then 2 -> 3 -> 1 (both count), 1 again, then 2 and 3 exhausted -> 4.
    assert reached == [0, 1, 1, 4]


@pytest.mark.parametrize("item, words", [
    (MissionItem(1, C.JUMP, jump_seq=2, repeat_count=1), "jump_seq 2 is not an item of this 2-item mission"),
    (MissionItem(1, C.JUMP, jump_seq=-1, repeat_count=1), "jump_seq -1"),
    (MissionItem(1, C.JUMP, jump_seq=0, repeat_count=-1), "repeat_count must be an integer >= 0"),
    (MissionItem(1, C.JUMP, 1.0, 0.0, 0.0, jump_seq=0), "must be NaN"),
    (MissionItem(1, C.ARM_DISARM, 1.0, 0.0, 0.0), "must be NaN"),
])
def test_bad_jump_and_arm_items_are_refused(item, words):
    with pytest.raises(MissionError, match=words):
        Mission([MissionItem(0, C.WAYPOINT, 0.0, 0.0, ALT), item])


def test_arm_disarm_items_pass_through_and_a_disarm_is_asked_for_when_reached():
    runner = _runner()
    runner.load(Mission([MissionItem(0, C.TAKEOFF, z_m=ALT), MissionItem(1, C.ARM_DISARM, arm=True),
                         MissionItem(2, C.WAYPOINT, 2.0, 0.0, ALT), MissionItem(3, C.ARM_DISARM, arm=False),
                         MissionItem(4, C.LAND)]))
    sim = Sim(runner)
    asked = []  # (seq reached in the same update, ...) whenever the runner asks to disarm
    reached = []
    while sim.t < 60.0 and not runner.finished:
        st = sim.step()
        reached += st.reached
        if st.disarm:
            asked.append(st.reached)
    assert reached == [0, 1, 2, 3, 4]
    assert asked == [(2, 3)]  # once, as the disarm item is passed (after the waypoint before it)
