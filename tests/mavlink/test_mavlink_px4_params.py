"""The PX4 parameters PX4's integration tests and ground stations set, through the parameter protocol in bytes:
there, with PX4's defaults, types and ranges, settable to PX4's values and refused outside them."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.services.params import int_to_wire
from tests.mavlink.helpers import of_type
from tests.mavlink.test_mavlink_params import INT32, read_msg, set_msg, wire_value

M = mavlink

# EKF2_HGT_REF is left out: PX4's default is 1 (GNSS); ours is 0 (baro, issue 11), and a motion-capture vehicle
# (this rig) flies with 3 (vision), see test_the_height_reference_is_the_profiles below.
PX4_DEFAULTS = {"COM_RCL_EXCEPT": 0, "RTL_TYPE": 0, "SENS_BAR_AUTOCAL": 1, "MC_AIRMODE": 0,
                "CA_FAILURE_MODE": 0, "SIM_GPS_USED": 10, "RTL_APPR_FORCE": 0, "GF_CONT_ACTION": 2,
                "PWM_MAIN_FUNC5": 0, "PWM_MAIN_FUNC8": 0,
                # PX4's table says 0 (disabled); its quad-X airframes, as this vehicle, set Motor 1..4
                "PWM_MAIN_FUNC1": 101, "PWM_MAIN_FUNC2": 102, "PWM_MAIN_FUNC3": 103, "PWM_MAIN_FUNC4": 104}


@pytest.mark.parametrize("name, default", PX4_DEFAULTS.items())
def test_read_by_name_as_int32_with_px4s_default(rig, name, default):
    (pv,) = of_type(rig.send(read_msg(name)), "PARAM_VALUE")
    assert pv.param_id == name and pv.param_type == INT32 and wire_value(pv) == default


def test_the_height_reference_is_the_profiles(rig):
    (pv,) = of_type(rig.send(read_msg("EKF2_HGT_REF")), "PARAM_VALUE")
    assert pv.param_type == INT32 and wire_value(pv) == 3  # mocap: vision; the table's default is 0 (baro)


@pytest.mark.parametrize("name, value", [
    ("EKF2_HGT_REF", 0), ("EKF2_HGT_REF", 1), ("COM_RCL_EXCEPT", 4), ("COM_RCL_EXCEPT", 31), ("RTL_TYPE", 3),
    ("SENS_BAR_AUTOCAL", 0),
    ("MC_AIRMODE", 2), ("CA_FAILURE_MODE", 1), ("SIM_GPS_USED", 50), ("PWM_MAIN_FUNC1", 0),
    ("PWM_MAIN_FUNC2", 2000), ("PWM_MAIN_FUNC4", 201),
])
def test_px4s_values_are_accepted(rig, name, value):
    (pv,) = of_type(rig.send(set_msg(name, int_to_wire(value), INT32)), "PARAM_VALUE")
    assert wire_value(pv) == value and rig.sil.params[name] == value


@pytest.mark.parametrize("name, value, words", [
    ("EKF2_HGT_REF", 4, "outside 0..3"), ("EKF2_HGT_REF", 2, "no rangefinder"),
    ("COM_RCL_EXCEPT", 32, "outside 0..31"), ("RTL_TYPE", -1, "outside 0..6"),
    ("MC_AIRMODE", 3, "outside 0..2"), ("SIM_GPS_USED", 51, "outside 0..50"),
    ("PWM_MAIN_FUNC3", 150, "one of PX4's output functions"), ("PWM_MAIN_FUNC1", 3000, "outside 0..2070"),
    ("PWM_MAIN_FUNC7", 307, "one of PX4's output functions"), ("RTL_APPR_FORCE", 1, "no landing approaches"),
    ("GF_CONT_ACTION", 4, "does not terminate"),
])
def test_values_px4_would_not_take_are_refused(rig, name, value, words):
    before = rig.sil.params[name]
    answer = rig.send(set_msg(name, int_to_wire(value), INT32))
    (pv,) = of_type(answer, "PARAM_VALUE")
    assert wire_value(pv) == before and rig.sil.params[name] == before
    assert words in "".join(t.text for t in of_type(answer, "STATUSTEXT"))
