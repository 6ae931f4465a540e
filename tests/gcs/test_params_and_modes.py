"""QGC .params files, the bytewise parameter encoding, and PX4 mode names, checked against independent
implementations: the vehicle side's own (autopilot) and pymavlink's."""

from __future__ import annotations

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as M

from autopilot.core.params import Params
from autopilot.mavlink import identity
from autopilot.mavlink.services.params import int_to_wire, wire_to_int
from mavlink_gcs import modes, params_file
from mavlink_gcs.errors import FileFormatError, UsageError
from mavlink_gcs.params_protocol import Param, decode, encode

INT32, REAL32 = M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_REAL32


def test_params_file_round_trip_keeps_values_types_and_order(tmp_path):
    params = [Param("MPC_XY_CRUISE", 0.2, REAL32), Param("NAV_DLL_ACT", 2, INT32), Param("X_NEG", -1e-7, REAL32),
              Param("BIG_INT", -2_000_000_000, INT32)]
    path = tmp_path / "p.params"
    params_file.write(path, params, system=3, component=1)
    text = path.read_text()
    assert "3\t1\tMPC_XY_CRUISE\t0.2\t9\n" in text  # the shortest decimal, not 0.200000003
    back = params_file.read(path)
    assert [(p.name, p.value, p.type) for p in back] == [(p.name, p.value, p.type) for p in params]
    assert {(p.system, p.component) for p in back} == {(3, 1)}
    assert not list(tmp_path.glob(".*.tmp"))


def test_the_vehicle_reads_our_params_file(tmp_path):
    """The autopilot's own QGC importer accepts what we write (an independent reader of the format)."""
    vehicle_params = Params()
    ours = [Param(name, vehicle_params[name], INT32 if vehicle_params.spec(name).type == "INT32" else REAL32)
            for name in vehicle_params.names()]
    ours = [p._replace(value=p.value + 1) if p.name == "MPC_XY_CRUISE" else p for p in ours]
    path = tmp_path / "p.params"
    params_file.write(path, ours)
    loaded = Params()
    loaded.load(path)
    assert loaded["MPC_XY_CRUISE"] == vehicle_params["MPC_XY_CRUISE"] + 1
    assert loaded.items() == [(p.name, p.value) for p in ours]


@pytest.mark.parametrize("line, message", [
    ("1\t1\tMPC_XY_CRUISE\t5.0", "expected 5 fields"),
    ("1\t1\tMPC_XY_CRUISE\tfast\t9", "value must be a number"),
    ("1\t1\tNAV_DLL_ACT\t1.5\t6", "must be an integer"),
    ("1\t1\tA_NAME_LONGER_THAN_16\t1\t6", "not a parameter name"),
    ("x\t1\tMPC_XY_CRUISE\t5\t9", "Vehicle-Id must be an integer"),
    ("1\t1\tMPC_XY_CRUISE\t5\t8", "unknown parameter type 8"),
    ("1\t1\tNAV_DLL_ACT\t1\t6", "NAV_DLL_ACT again (first on line 4)"),
])
def test_params_file_errors_name_file_and_line(tmp_path, line, message):
    path = tmp_path / "p.params"
    path.write_text(f"# header\n#\n\n1\t1\tNAV_DLL_ACT\t1\t6\n{line}\n")
    with pytest.raises(FileFormatError) as e:
        params_file.read(path)
    assert message in str(e.value)
    assert e.value.line == 5 and str(e.value).startswith(f"{path}:5: ")


@pytest.mark.parametrize("value", [0, 1, 3, -1, 21196, 2**31 - 1, -(2**31)])
def test_int32_is_sent_bytewise_as_px4_and_the_vehicle_do(value):
    wire = encode(value, INT32)
    assert wire_to_int(wire) == value  # the vehicle's decoder
    assert decode(int_to_wire(value), INT32) == value  # the vehicle's encoder
    assert decode(encode(0.25, REAL32), REAL32) == 0.25


def test_encode_refuses_what_does_not_fit_the_type():
    with pytest.raises(UsageError, match="not an integer"):
        encode(1.5, INT32)
    with pytest.raises(UsageError, match="does not fit UINT8"):
        encode(256, M.MAV_PARAM_TYPE_UINT8)


def test_mode_numbers_match_the_vehicles_identity_both_ways():
    expected_names = {"ACRO": "Acro", "STABILIZED": "Stabilized", "ALTITUDE": "Altitude", "POSITION": "Position",
                      "OFFBOARD": "Offboard", "HOLD": "Hold", "TAKEOFF": "Takeoff", "LAND": "Land", "RTL": "Return",
                      "MISSION": "Mission", "FOLLOW_TARGET": "Follow Me", "ORBIT": "Orbit"}
    for flight_mode, px4 in identity.TO_PX4.items():
        name = modes.name_of(px4.custom_mode)
        assert name == expected_names[flight_mode.name]
        assert modes.from_name(name).custom_mode == px4.custom_mode
        assert modes.from_name(flight_mode.name) == (px4.main, px4.sub)  # the autopilot's own names work too
        assert identity.from_px4(*modes.from_name(name)) is flight_mode


def test_mode_encoding_is_pxs_byte_layout():
    assert modes.encode(modes.AUTO, modes.LOITER) == 0x03040000
    assert modes.decode(0x04040000) == (modes.AUTO, modes.MISSION)
    assert modes.name_of(modes.encode(modes.STABILIZED, 9)) == "Stabilized"  # the sub byte means nothing here
    assert modes.name_of(modes.encode(42)) == "Unknown (42.0)"


def test_pymavlinks_px4_names_are_understood():
    """pymavlink (and MAVProxy) print PX4 modes by its own names (mavutil.px4_map: name -> base, main, sub):
    each means the same mode to us."""
    assert len(mavutil.px4_map) >= 12
    for name, (_, main, sub) in mavutil.px4_map.items():
        assert modes.from_name(name) == modes.flown(modes.encode(main, sub)), name


@pytest.mark.parametrize("alias, name", [("loiter", "Hold"), ("AUTO.LOITER", "Hold"), ("rtl", "Return"),
                                          ("return_to_launch", "Return"), ("posctl", "Position"),
                                          ("auto.mission", "Mission"), ("Precision Land", "Precision Land")])
def test_mode_aliases(alias, name):
    assert modes.same(alias, name)


def test_unknown_mode_is_a_usage_error_listing_the_names():
    with pytest.raises(UsageError, match="unknown flight mode 'Circle' .*Hold"):
        modes.from_name("Circle")


def test_real32_values_read_as_their_shortest_decimal():
    from mavlink_gcs.params_protocol import M as _M
    from mavlink_gcs.params_protocol import decode, float32

    wire = float32(0.15)
    assert wire != 0.15 and decode(wire, _M.MAV_PARAM_TYPE_REAL32) == 0.15
    assert decode(float32(1e-7), _M.MAV_PARAM_TYPE_REAL32) == 1e-7
    assert float32(decode(float32(1 / 3), _M.MAV_PARAM_TYPE_REAL32)) == float32(1 / 3)  # never a different float32
