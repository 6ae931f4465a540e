"""What PX4's emergency and contingency geofence flights check (its test_multicopter_emergency_geofence.py and
test_multicopter_contingency_geofence.py), flown in lockstep SIL and measured on the simulator's truth:
COM_FAIL_ACT_T holds before a geofence Return or Land and a goto during that hold cancels it; the contingency
geofence (GF_CONT_H_MARGIN, GF_CONT_ACTION) holds a vehicle flying at 5 m/s before it reaches the fence or
GF_MAX_HOR_DIST, and its Return flies back out through the margin and lands at home; a goto outside the fence or
into the margin is refused, one inside is flown, also from outside (the recovery), and a second breach acts again.
"""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import FlightMode
from autopilot.navigation.geofence import Geofence, Polygon
from tests.sil.test_flight_modes import hovering, report
from tests.sil.test_geofence import SPEED_M_S, Track, fly_at, home, square, status

M = FlightMode
SEEDS = (0, 1, 2)
# Past a limit by the time the breach is seen, then braking at the tilt limit from 5 m/s (test_geofence.py: < 3.5 m).
OVERSHOOT_M = 3.5


def mode(sil) -> str:
    return status(sil).mode


def test_com_fail_act_t_holds_first_then_returns_and_lands_at_home():
    sil = hovering(0)
    sil.params.set("GF_ACTION", 3)
    assert sil.params["COM_FAIL_ACT_T"] == 5.0  # PX4's default
    hx, hy, _ = home(sil)
    assert sil.commands.set_geofence(Geofence([square(15.0, hx, hy)])).ok
    fly_at(sil, SPEED_M_S, 0.0)
    assert sil.run_until(lambda: mode(sil) != M.OFFBOARD.value, 10.0)
    breach_s = sil.now_s
    assert mode(sil) == M.HOLD.value
    assert any(s.startswith("Geofence exceeded") and s.endswith("HOLD for 5 s, then RTL") for s in sil.said), sil.said
    assert sil.run_until(lambda: mode(sil) != M.HOLD.value, 6.0)
    waited_s = sil.now_s - breach_s
    assert mode(sil) == M.RTL.value
    report("COM_FAIL_ACT_T", held_s=waited_s)
    assert 4.95 <= waited_s <= 5.05
    assert sil.run_until(lambda: not status(sil).armed, 60.0)
    assert math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy) < 1.0 and sil.truth.on_ground


def test_a_goto_during_the_failsafe_delay_cancels_the_land_and_is_flown():
    sil = hovering(0)
    sil.params.set("GF_ACTION", 5)
    sil.params.set("COM_FAIL_ACT_T", 3.0)
    hx, hy, hz = home(sil)
    assert sil.commands.set_geofence(Geofence([square(15.0, hx, hy)])).ok
    fly_at(sil, SPEED_M_S, 0.0)
    assert sil.run_until(lambda: mode(sil) == M.HOLD.value, 10.0)
    z = sil.vehicle.local_position.z_m
    assert sil.commands.goto(hx, hy, z).ok  # back inside, from outside: the recovery
    sil.run_for(8.0)
    assert mode(sil) == M.HOLD.value and status(sil).armed  # no Land came after the 3 s
    assert math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy) < 1.0
    assert not any(s.endswith(", LAND") for s in sil.said), sil.said


@pytest.mark.parametrize("seed", SEEDS)
def test_the_contingency_margin_holds_the_vehicle_before_the_fence(seed):
    sil = hovering(seed)
    margin_m = 10.0
    sil.params.set("GF_CONT_H_MARGIN", margin_m)
    assert sil.params["GF_CONT_ACTION"] == 2  # Hold, PX4's default
    hx, hy, _ = home(sil)
    fence = Geofence([square(30.0, hx, hy)])
    assert sil.commands.set_geofence(fence).ok
    closest = Track(sil, lambda t: -fence.clearance_m(t.x_m, t.y_m))  # largest of -clearance: the closest
    fly_at(sil, SPEED_M_S, 0.0)
    assert sil.run_until(lambda: mode(sil) == M.HOLD.value, 10.0)
    assert any(s.startswith("Contingency geofence") and s.endswith(", HOLD") for s in sil.said), sil.said
    sil.run_for(6.0)
    report("contingency hold", seed=seed, closest_to_fence_m=-closest.worst)
    assert mode(sil) == M.HOLD.value and status(sil).armed
    assert margin_m - OVERSHOOT_M < -closest.worst < margin_m  # held in the margin, never at the fence
    assert not any(s.startswith("Geofence exceeded") for s in sil.said)


def test_the_contingency_margin_applies_to_gf_max_hor_dist():
    sil = hovering(0)
    sil.params.set("GF_MAX_HOR_DIST", 30.0)
    sil.params.set("GF_CONT_H_MARGIN", 12.0)
    hx, hy, _ = home(sil)
    farthest = Track(sil, lambda t: math.hypot(t.x_m - hx, t.y_m - hy))
    fly_at(sil, 0.0, SPEED_M_S)
    assert sil.run_until(lambda: mode(sil) == M.HOLD.value, 10.0)
    sil.run_for(6.0)
    report("contingency max distance", farthest_m=farthest.worst)
    assert 18.0 < farthest.worst < 18.0 + OVERSHOOT_M
    assert not any(s.startswith("Geofence exceeded") for s in sil.said)


def test_a_contingency_return_flies_back_through_the_margin_and_lands_at_home():
    sil = hovering(0)
    sil.params.set("GF_CONT_ACTION", 3)
    sil.params.set("COM_FAIL_ACT_T", 0.0)
    sil.params.set("GF_CONT_H_MARGIN", 10.0)
    hx, hy, _ = home(sil)
    fence = Geofence([square(30.0, hx, hy)])
    assert sil.commands.set_geofence(fence).ok
    closest = Track(sil, lambda t: -fence.clearance_m(t.x_m, t.y_m))
    fly_at(sil, SPEED_M_S, 0.0)
    assert sil.run_until(lambda: mode(sil) == M.RTL.value, 10.0)
    assert sil.run_until(lambda: not status(sil).armed, 60.0)
    assert math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy) < 1.0 and sil.truth.on_ground
    assert 10.0 - OVERSHOOT_M < -closest.worst < 10.0
    assert len([s for s in sil.said if s.startswith("Contingency geofence")]) == 1  # once, not again on the way out


def test_a_goto_outside_the_fence_or_into_the_margin_is_refused_and_one_inside_is_flown():
    sil = hovering(0)
    sil.params.set("GF_CONT_H_MARGIN", 10.0)
    hx, hy, _ = home(sil)
    assert sil.commands.set_geofence(Geofence([square(30.0, hx, hy)])).ok
    z = sil.vehicle.local_position.z_m
    outside = sil.commands.goto(hx + 40.0, hy, z)
    assert not outside.ok and "outside geofence" in outside.reason
    margin = sil.commands.goto(hx + 25.0, hy, z)
    assert not margin.ok and "contingency" in margin.reason
    sil.params.set("GF_MAX_VER_DIST", 10.0)
    too_high = sil.commands.goto(hx, hy, z - 20.0)
    assert not too_high.ok and "vertical" in too_high.reason
    sil.run_for(2.0)
    assert math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy) < 0.5  # the refused ones moved nothing
    assert sil.commands.goto(hx + 15.0, hy, z).ok
    assert sil.run_until(lambda: abs(sil.truth.x_m - hx - 15.0) < 0.5, 20.0)


def test_a_goto_recovery_from_outside_is_flown_and_a_second_breach_holds_again():
    """PX4's emergency-geofence flight: out of the fence, Hold; a goto home brings it back (crossing back in does
    not replace the goto's target); flown out again, it holds again where it crossed."""
    sil = hovering(0)
    hx, hy, _ = home(sil)
    fence = Geofence([square(15.0, hx, hy)])
    assert sil.commands.set_geofence(fence).ok
    fly_at(sil, SPEED_M_S, 0.0)
    assert sil.run_until(lambda: mode(sil) == M.HOLD.value, 10.0)
    sil.run_for(2.0)
    assert fence.clearance_m(sil.truth.x_m, sil.truth.y_m) < 0.0  # held outside, past the edge
    z = sil.vehicle.local_position.z_m
    assert sil.commands.goto(hx, hy, z).ok
    assert sil.run_until(lambda: math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy) < 1.0, 30.0)
    assert mode(sil) == M.HOLD.value
    past = Track(sil, lambda t: -fence.clearance_m(t.x_m, t.y_m))
    fly_at(sil, 0.0, SPEED_M_S)  # out across the east edge this time
    assert sil.run_until(lambda: mode(sil) == M.HOLD.value, 10.0)
    sil.run_for(4.0)
    assert len([s for s in sil.said if s.startswith("Geofence exceeded")]) == 2
    assert 0.0 < past.worst < OVERSHOOT_M  # the second hold is where it crossed, not at the goto's target
    assert fence.clearance_m(sil.truth.x_m, sil.truth.y_m) < 0.0


@pytest.mark.parametrize("seed", (0, 1))
def test_a_return_goes_round_an_exclusion_in_its_way_and_lands_at_home(seed):
    """PX4's test_return_direct_with_geofence_obstruction: the straight way home crosses an exclusion zone; the
    return flies round it (its corners kept clear), never in it on the truth, and lands at home."""
    sil = hovering(seed)
    sil.params.set("GF_ACTION", 1)  # a breach only warns: it must not hide a return that flew through
    hx, hy, _ = home(sil)
    z = sil.vehicle.local_position.z_m
    assert sil.commands.goto(hx + 50.0, hy + 5.0, z).ok
    assert sil.run_until(lambda: math.hypot(sil.truth.x_m - hx - 50.0, sil.truth.y_m - hy - 5.0) < 1.0, 40.0)
    wall = Polygon(((hx + 20.0, hy - 20.0), (hx + 30.0, hy - 20.0), (hx + 30.0, hy + 30.0), (hx + 20.0, hy + 30.0)),
                   inclusion=False)
    fence = Geofence([wall])
    assert sil.commands.set_geofence(fence).ok
    deepest = Track(sil, lambda t: -fence.clearance_m(t.x_m, t.y_m))  # < 0 while clear of it
    assert sil.commands.set_mode(M.RTL).ok
    assert sil.run_until(lambda: not status(sil).armed, 120.0)
    rtl = sil.vehicle.commander.modes[M.RTL]
    report("return round a fence", seed=seed, corners=len(rtl.path) - 1, closest_to_zone_m=-deepest.worst)
    assert len(rtl.path) >= 2  # it did not fly straight
    assert -deepest.worst > 2.0  # never in the zone, with room to spare
    assert not any(s.startswith("Geofence exceeded") for s in sil.said)
    assert math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy) < 1.0 and sil.truth.on_ground
