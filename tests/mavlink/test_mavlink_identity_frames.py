"""PX4's encodings (identity) and the unit/frame conversions at the edge (frames), checked against the
numbers PX4 uses and against the simulator's own geodetic position."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import units
from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import FlightMode
from autopilot.mavlink import identity
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN, JSBSimQuad

# px4_custom_mode.h: main MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7;
# AUTO subs TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6. custom_mode = main << 16 | sub << 24.
PX4_NUMBERS = {
    FlightMode.ACRO: (5, 0),
    FlightMode.STABILIZED: (7, 0),
    FlightMode.ALTITUDE: (2, 0),
    FlightMode.POSITION: (3, 0),
    FlightMode.OFFBOARD: (6, 0),
    FlightMode.HOLD: (4, 3),
    FlightMode.TAKEOFF: (4, 2),
    FlightMode.LAND: (4, 6),
    FlightMode.RTL: (4, 5),
    FlightMode.MISSION: (4, 4),
    FlightMode.FOLLOW_TARGET: (4, 8),
    FlightMode.ORBIT: (3, 1),  # POSCTL, sub-mode ORBIT: PX4's Orbit
}


@pytest.mark.parametrize("mode", list(FlightMode))
def test_every_flight_mode_has_pxs_custom_mode_and_decodes_back(mode):
    main, sub = PX4_NUMBERS[mode]
    px4 = identity.TO_PX4[mode]
    assert px4.custom_mode == main * 65536 + sub * 16777216
    assert identity.custom_mode_parts(px4.custom_mode) == (main, sub)
    assert identity.from_px4(main, sub) is mode


PYMAVLINK_NAMES = {
    FlightMode.ACRO: "ACRO", FlightMode.STABILIZED: "STABILIZED", FlightMode.ALTITUDE: "ALTCTL",
    FlightMode.POSITION: "POSCTL", FlightMode.OFFBOARD: "OFFBOARD", FlightMode.HOLD: "LOITER",
    FlightMode.TAKEOFF: "TAKEOFF", FlightMode.LAND: "LAND", FlightMode.RTL: "RTL", FlightMode.MISSION: "MISSION",
    FlightMode.FOLLOW_TARGET: "FOLLOWME",
    FlightMode.ORBIT: "POSCTL",  # pymavlink's table has no orbit: it reads PX4's Orbit as POSCTL too
}


@pytest.mark.parametrize("mode", list(FlightMode))
def test_pymavlinks_independent_px4_table_names_every_mode_as_we_mean_it(mode):
    """pymavlink (and so MAVProxy) decodes PX4 modes with its own table: it must read ours right."""
    px4 = identity.TO_PX4[mode]
    assert mavutil.interpret_px4_mode(identity.base_mode(mode, False), px4.custom_mode) == PYMAVLINK_NAMES[mode]
    flags, main, sub = mavutil.px4_map[PYMAVLINK_NAMES[mode]]  # what `set_mode(name)` sends
    # Orbit has no name there: MAVProxy cannot ask for it by name (DO_ORBIT starts it), with PX4 neither.
    assert identity.from_px4(main, sub) is (FlightMode.POSITION if mode is FlightMode.ORBIT else mode)


def test_decoding_follows_pxs_commander_for_aliases_and_refuses_unknown_modes():
    assert identity.from_px4(1) is FlightMode.STABILIZED  # MANUAL on a multicopter is stabilised
    assert identity.from_px4(4, 0) is FlightMode.MISSION  # AUTO without a sub-mode: mission
    assert identity.from_px4(3, 1) is FlightMode.ORBIT  # POSCTL's sub-mode ORBIT: PX4's Orbit
    assert identity.from_px4(3, 2) is FlightMode.POSITION  # another POSCTL sub-mode (PX4's slow) is position
    for main, sub in ((4, 1), (4, 7), (4, 9), (8, 0), (0, 0), (9, 0)):
        assert identity.from_px4(main, sub) is None


F = mavlink


@pytest.mark.parametrize(
    "mode, flags",
    [
        (FlightMode.ACRO, F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED),
        (FlightMode.STABILIZED, F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED),
        (FlightMode.ALTITUDE, F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED),
        (FlightMode.POSITION, F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED),
        (FlightMode.OFFBOARD, F.MAV_MODE_FLAG_STABILIZE_ENABLED),
        *[(m, F.MAV_MODE_FLAG_AUTO_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED | F.MAV_MODE_FLAG_GUIDED_ENABLED)
          for m in (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL, FlightMode.MISSION,
                    FlightMode.FOLLOW_TARGET)],
    ],
)
def test_base_mode_flags_are_pxs_for_each_mode(mode, flags):
    custom = F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert identity.base_mode(mode, armed=False) == custom | flags
    assert identity.base_mode(mode, armed=True) == custom | flags | F.MAV_MODE_FLAG_SAFETY_ARMED


def test_offboard_on_body_rates_drops_the_stabilize_flag_as_px4():
    assert not identity.base_mode(FlightMode.OFFBOARD, False, rates_only=True) & F.MAV_MODE_FLAG_STABILIZE_ENABLED
    # Only offboard: the other modes' flags do not depend on the setpoint kind.
    assert identity.base_mode(FlightMode.HOLD, False, rates_only=True) == identity.base_mode(FlightMode.HOLD, False)


def test_system_status_by_state():
    assert identity.system_status(armed=True, calibrating=False, estimating=True) == F.MAV_STATE_ACTIVE
    assert identity.system_status(armed=False, calibrating=False, estimating=True) == F.MAV_STATE_STANDBY
    assert identity.system_status(armed=False, calibrating=True, estimating=False) == F.MAV_STATE_CALIBRATING
    assert identity.system_status(armed=False, calibrating=False, estimating=False) == F.MAV_STATE_BOOT


# --- frames ---------------------------------------------------------------------------------------------


def test_global_positions_agree_with_jsbsims_own_latitude_and_longitude():
    """The vehicle placed 30 m north, 40 m west of the origin: our conversion of its local position gives
    the latitude and longitude JSBSim itself integrates, to a millimetre."""
    sim = JSBSimQuad(origin=PX4_SITL_ORIGIN, start_xy_m=(30.0, -40.0), start_height_m=5.0)
    truth = sim.truth()
    origin = GeoOrigin(*PX4_SITL_ORIGIN)
    lat, lon, alt = origin.to_global(truth.x_m, truth.y_m, truth.z_m)
    jsb_lat = math.degrees(sim.get_property("position/lat-geod-rad"))
    jsb_lon = math.degrees(sim.get_property("position/long-gc-rad"))
    jsb_alt = sim.get_property("position/geod-alt-ft") * 0.3048
    m_per_deg = 111_000.0
    assert abs(lat - jsb_lat) * m_per_deg < 1e-3
    assert abs(lon - jsb_lon) * m_per_deg * math.cos(math.radians(lat)) < 1e-3
    assert alt == pytest.approx(jsb_alt, abs=1e-6)
    assert (truth.x_m, truth.y_m) == pytest.approx((30.0, -40.0), abs=1e-6)


def test_local_global_round_trip_and_scale():
    o = GeoOrigin(47.397742, 8.545594, 488.0)
    lat, lon, alt = o.to_global(100.0, -50.0, -10.0)
    assert (lat - o.lat_deg) * 111_200 == pytest.approx(100.0, rel=0.01)  # ~111.2 km per degree of latitude
    assert lon < o.lon_deg and alt == pytest.approx(498.0)
    assert o.to_local(lat, lon, alt) == pytest.approx((100.0, -50.0, -10.0), abs=1e-9)
    lat_e7, lon_e7, alt_mm = o.to_global_int(100.0, -50.0, -10.0)
    assert (lat_e7, lon_e7, alt_mm) == (round(lat * 1e7), round(lon * 1e7), 498000)
    assert o.to_local_int(lat_e7, lon_e7, alt_mm) == pytest.approx((100.0, -50.0, -10.0), abs=0.01)  # 1e-7 deg ~ 1 cm


def test_origin_out_of_range_is_refused():
    for bad in ((91.0, 0.0, 0.0), (0.0, 181.0, 0.0), (0.0, 0.0, math.nan)):
        with pytest.raises(ValueError):
            GeoOrigin(*bad)


def test_unit_helpers():
    assert units.heading_cdeg(0.0) == 0
    assert units.heading_cdeg(-math.pi / 2) == 27000  # west
    assert units.heading_cdeg(math.radians(359.999)) == 0  # rounds onto north, never 36000
    assert units.heading_cdeg(math.nan) == 65535  # unknown
    assert units.heading_deg(-0.0) == 0.0 and units.heading_deg(2 * math.pi + 0.1) == pytest.approx(5.7296, 1e-4)
    assert units.cm_s(1.234) == 123 and units.cm_s(-1e6) == -32767
    assert units.mm(-0.0015) == -2 and units.mm(1e9) == 2**31 - 1

