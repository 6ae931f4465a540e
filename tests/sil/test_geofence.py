"""The geofence and rally points flown in lockstep SIL, over several seeds, measured on the simulator's truth:
a vehicle driven at 5 m/s out of an inclusion polygon returns (GF_ACTION 3) and lands at home, how far past the
fence it got; GF_MAX_HOR_DIST with GF_ACTION 2 holds near the limit; an exclusion circle on a goto's path
lands it (GF_ACTION 5) at the circle's edge; a return with a rally point nearer than home lands on the rally
point (RTL_TYPE 0); the pre-arm check refuses arming outside the fence unless GF_ACTION is 0."""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import NAN, FlightMode, TrajectorySetpoint
from autopilot.core.topics import T_STATUS
from autopilot.navigation.geofence import Circle, Geofence, Polygon, RallyPoint
from autopilot.runtime.sil import Sil
from tests.sil.test_flight_modes import ALT_M, Stream, hovering, listened, paper, report, start_up

M = FlightMode
SEEDS = (0, 1, 2)
SPEED_M_S = 5.0


def status(sil):
    return sil.bus.latest(T_STATUS)


def home(sil):
    return sil.vehicle.commander.home


def square(half_m: float, cx: float = 0.0, cy: float = 0.0) -> Polygon:
    return Polygon(((cx - half_m, cy - half_m), (cx + half_m, cy - half_m), (cx + half_m, cy + half_m),
                    (cx - half_m, cy + half_m)))


def fly_at(sil, vx: float, vy: float) -> Stream:
    """Offboard velocity (altitude held): a companion driving the vehicle at a set speed."""
    z = sil.vehicle.local_position.z_m
    stream = Stream(sil, TrajectorySetpoint(sil.now_s, NAN, NAN, z, vx, vy, 0.0, 0.0))
    assert sil.commands.set_mode(M.OFFBOARD).ok
    return stream


class Track:
    """The largest of ``measure(truth)`` from now on, tick by tick."""

    def __init__(self, sil, measure) -> None:
        self.sil, self.measure, self.worst = sil, measure, -math.inf
        sil.services.append(self)

    def __call__(self, now_s: float) -> None:
        self.worst = max(self.worst, self.measure(self.sil.truth))


@pytest.mark.parametrize("seed", SEEDS)
def test_flying_out_of_an_inclusion_polygon_returns_and_lands_at_home(seed):
    sil = hovering(seed)
    sil.params.set("GF_ACTION", 3)
    sil.params.set("COM_FAIL_ACT_T", 0.0)  # act at the breach, as PX4's tests (the delay: below)
    hx, hy, _ = home(sil)
    fence = Geofence([square(15.0, hx, hy)])  # the edge 15 m north of home
    assert sil.commands.set_geofence(fence).ok
    past = Track(sil, lambda t: -fence.clearance_m(t.x_m, t.y_m))
    fly_at(sil, SPEED_M_S, 0.0)
    assert sil.run_until(lambda: status(sil).mode == M.RTL.value, 10.0)
    breach_said = [s for s in sil.said if s.startswith("Geofence exceeded")]
    assert len(breach_said) == 1 and breach_said[0].endswith(", RTL"), sil.said
    assert sil.run_until(lambda: not status(sil).armed, 60.0)
    landed_off = math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy)
    report("fence return", seed=seed, past_fence_m=past.worst, landed_from_home_m=landed_off)
    # It did cross (the test is real), and stopped within 3.5 m at 5 m/s: about 2.2 m of braking at the 30 deg
    # tilt limit, and the rest the tick the breach is seen and the cascade's lag (no breach prediction here).
    assert 0.0 < past.worst < 3.5
    assert landed_off < 1.0 and sil.truth.on_ground
    assert len([s for s in sil.said if s.startswith("Geofence exceeded")]) == 1  # once per breach


@pytest.mark.parametrize("seed", SEEDS)
def test_max_horizontal_distance_with_hold_stops_near_the_limit(seed):
    sil = hovering(seed)
    sil.params.set("GF_ACTION", 2)
    sil.params.set("GF_MAX_HOR_DIST", 12.0)
    hx, hy, _ = home(sil)
    farthest = Track(sil, lambda t: math.hypot(t.x_m - hx, t.y_m - hy))
    fly_at(sil, 0.0, SPEED_M_S)
    assert sil.run_until(lambda: status(sil).mode == M.HOLD.value, 10.0)
    assert any(s.startswith("Geofence exceeded max horizontal distance by") and s.endswith(", HOLD")
               for s in sil.said), sil.said
    sil.run_for(6.0)
    held = math.hypot(sil.truth.x_m - hx, sil.truth.y_m - hy)
    x0, y0 = sil.truth.x_m, sil.truth.y_m
    sil.run_for(3.0)
    drift = math.hypot(sil.truth.x_m - x0, sil.truth.y_m - y0)
    report("max distance hold", seed=seed, farthest_m=farthest.worst, held_m=held, drift_3s_m=drift)
    assert status(sil).mode == M.HOLD.value and status(sil).armed
    assert 12.0 < farthest.worst < 15.0
    assert 11.5 < held < 14.0 and drift < 0.3


@pytest.mark.parametrize("seed", SEEDS)
def test_an_exclusion_circle_on_the_path_lands_the_vehicle_at_its_edge(seed):
    sil = hovering(seed)
    sil.params.set("GF_ACTION", 5)
    sil.params.set("COM_FAIL_ACT_T", 0.0)  # act at the breach, as PX4's tests (the delay: below)
    hx, hy, hz = home(sil)
    zone = Circle(hx + 12.0, hy, 8.0, inclusion=False)  # its edge 4 m ahead of home
    fence = Geofence([zone])
    assert sil.commands.set_geofence(fence).ok
    depth = Track(sil, lambda t: -fence.clearance_m(t.x_m, t.y_m))
    fly_at(sil, SPEED_M_S, 0.0)  # straight at its centre
    assert sil.run_until(lambda: status(sil).mode == M.LAND.value, 10.0)
    assert any(s.startswith("Geofence exceeded") and "exclusion zone" in s and s.endswith(", LAND")
               for s in sil.said), sil.said
    assert sil.run_until(lambda: not status(sil).armed, 30.0)
    report("exclusion land", seed=seed, deepest_m=depth.worst, landed_x_m=sil.truth.x_m - hx)
    assert 0.0 < depth.worst < 3.5  # as far as from an inclusion: the braking distance at 5 m/s
    assert sil.truth.on_ground and -fence.clearance_m(sil.truth.x_m, sil.truth.y_m) < 3.5


@pytest.mark.parametrize("seed", SEEDS)
def test_a_return_lands_on_a_rally_point_nearer_than_home(seed):
    sil = hovering(seed)
    hx, hy, hz = home(sil)
    rally = RallyPoint(hx + 14.0, hy - 6.0, hz - 5.0)
    assert sil.commands.set_rally_points([RallyPoint(hx - 40.0, hy, hz), rally]).ok
    assert sil.commands.goto(hx + 20.0, hy - 6.0, sil.vehicle.local_position.z_m).ok
    assert sil.run_until(lambda: math.hypot(sil.truth.x_m - hx - 20.0, sil.truth.y_m - hy + 6.0) < 0.5, 30.0)
    assert sil.commands.set_mode(M.RTL).ok
    assert sil.run_until(lambda: not status(sil).armed, 60.0)
    off = math.hypot(sil.truth.x_m - rally.x_m, sil.truth.y_m - rally.y_m)
    report("rally return", seed=seed, landed_from_rally_m=off)
    assert off < 1.0 and sil.truth.on_ground


@pytest.mark.parametrize("rtl_type, lands_at", [(1, "rally"), (5, "rally"), (2, "home"), (4, "home"), (6, "home")])
def test_rtl_types_1_and_5_take_a_rally_point_even_if_home_is_closer_and_2_4_and_6_go_home(rtl_type, lands_at):
    sil = hovering(0)
    sil.params.set("RTL_TYPE", rtl_type)
    hx, hy, hz = home(sil)
    rally = RallyPoint(hx + 14.0, hy, hz)
    assert sil.commands.set_rally_points([rally]).ok
    assert sil.commands.goto(hx + 5.0, hy, sil.vehicle.local_position.z_m).ok  # home is nearer than the rally point
    assert sil.run_until(lambda: abs(sil.truth.x_m - hx - 5.0) < 0.3, 30.0)
    assert sil.commands.set_mode(M.RTL).ok
    assert sil.run_until(lambda: not status(sil).armed, 60.0)
    x, y = (rally.x_m, rally.y_m) if lands_at == "rally" else (hx, hy)
    assert math.hypot(sil.truth.x_m - x, sil.truth.y_m - y) < 1.0


def test_arming_outside_the_fence_is_refused_unless_gf_action_is_none():
    sil = start_up(0)
    here = sil.vehicle.local_position
    assert sil.commands.set_geofence(Geofence([Circle(here.x_m + 50.0, here.y_m, 10.0)])).ok
    result = sil.commands.arm()
    assert not result.ok and result.temporary and "outside geofence" in result.reason
    assert status(sil).prearm_reason == result.reason  # the ground station sees why before trying
    sil.params.set("GF_ACTION", 0)
    assert sil.commands.arm().ok
    assert sil.commands.disarm().ok
    sil.params.set("GF_ACTION", 2)
    assert sil.commands.set_geofence(Geofence([Circle(here.x_m, here.y_m, 10.0)])).ok  # inside: arms
    assert sil.commands.arm().ok


def test_no_fence_check_without_a_position_estimate():
    sil = hovering(0)
    sil.params.set("GF_ACTION", 3)
    sil.params.set("COM_FAIL_ACT_T", 0.0)  # act at the breach, as PX4's tests (the delay: below)
    hx, hy, _ = home(sil)
    sil.suite.position.sample = lambda truth: None  # mocap gone: the position failsafe lands it
    assert sil.run_until(lambda: not sil.vehicle.local_position.xy_valid, 2.0)
    # A fence the stale estimate would be far outside of: nothing may act on it.
    assert sil.commands.set_geofence(Geofence([Circle(hx + 100.0, hy, 5.0)])).ok
    sil.run_for(2.0)
    assert not any(s.startswith("Geofence") for s in sil.said)
    assert status(sil).mode == M.LAND.value


def test_the_breach_and_its_action_are_in_the_flight_log(tmp_path):
    from pyulog import ULog

    from autopilot.runtime.assemble import flight_logger
    from autopilot.runtime.sil import Sil
    from tests.sil.test_flight_modes import listened

    sil = listened(Sil(seed=0))
    logger = flight_logger(sil, tmp_path / "log", lambda: 1_700_000_000.0)
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 10.0)
    sil.params.set("GF_ACTION", 3)
    sil.params.set("COM_FAIL_ACT_T", 0.0)  # act at the breach, as PX4's tests (the delay: below)
    sil.params.set("GF_MAX_VER_DIST", 4.0)
    assert c.arm().ok and c.takeoff(6.0).ok  # the climb itself goes through the ceiling
    assert sil.run_until(lambda: status(sil).mode == M.RTL.value, 20.0)
    assert sil.run_until(lambda: not status(sil).armed, 60.0)
    sil.run_for(0.1)
    (path,) = logger.logs_written
    logged = [m.message for m in ULog(str(path)).logged_messages]
    breach = [t for t in logged if t.startswith("Geofence exceeded max vertical distance by")]
    assert len(breach) == 1 and breach[0].endswith(", RTL"), logged
    assert logged.index(breach[0]) < logged.index("Mode RTL")


def test_a_breach_while_landing_keeps_landing_and_a_warning_only_warns():
    sil = hovering(0)
    hx, hy, _ = home(sil)
    sil.params.set("GF_ACTION", 1)
    assert sil.commands.set_geofence(Geofence([Circle(hx + 100.0, hy, 5.0)])).ok  # far outside it now
    sil.run_for(1.0)
    assert status(sil).mode == M.HOLD.value
    assert [s for s in sil.said if s.startswith("Geofence")] == ["Geofence exceeded: 95.0 m outside the inclusion zone"]
    assert sil.commands.set_geofence(Geofence()).ok
    sil.run_for(0.1)  # back "inside": the next breach is news again
    sil.params.set("GF_ACTION", 3)
    sil.params.set("COM_FAIL_ACT_T", 0.0)  # act at the breach, as PX4's tests (the delay: below)
    assert sil.commands.land().ok
    assert sil.commands.set_geofence(Geofence([Circle(hx + 100.0, hy, 5.0)])).ok
    sil.run_for(1.0)
    assert status(sil).mode == M.LAND.value  # a return would climb away from the landing
    assert sil.said[-1] == "Geofence exceeded: 95.0 m outside the inclusion zone, LAND"
    assert sil.run_until(lambda: not status(sil).armed, 20.0)


@pytest.mark.parametrize("profile", ["gps", "mocap"])
def test_gf_source_1_checks_the_fence_on_the_gnss_receivers_own_fixes(profile):
    """PX4's GF_SOURCE 1: the fence judged on the receiver's fixes, not the estimate. On GPS the exclusion circle
    flown into lands the vehicle at its edge as with the estimate; with motion capture (no GNSS receiver) there is
    nothing to judge: the same flight into the same circle is never called a breach."""
    sil = listened(Sil(seed=0, position_profile=profile))
    paper._hover(sil, ALT_M, 3.0)
    sil.params.set("GF_SOURCE", 1)
    sil.params.set("GF_ACTION", 5)
    sil.params.set("COM_FAIL_ACT_T", 0.0)
    hx, hy, _ = home(sil)
    zone = Circle(hx + 12.0, hy, 8.0, inclusion=False)  # its edge 4 m ahead of home
    fence = Geofence([zone])
    assert sil.commands.set_geofence(fence).ok
    depth = Track(sil, lambda t: -fence.clearance_m(t.x_m, t.y_m))
    fly_at(sil, SPEED_M_S, 0.0)
    landed = sil.run_until(lambda: status(sil).mode == M.LAND.value, 6.0)
    if profile == "mocap":
        assert not landed and depth.worst > 5.0  # well inside it, nothing said
        assert not any(s.startswith("Geofence") for s in sil.said), sil.said
        return
    assert landed and any(s.startswith("Geofence exceeded") for s in sil.said), sil.said
    assert sil.run_until(lambda: not status(sil).armed, 30.0)
    assert 0.0 < depth.worst < 4.0  # the braking distance at 5 m/s, and the GNSS fix's 0.15 s delay on top
