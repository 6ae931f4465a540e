"""The parameter protocol through the core, in bytes: list, read by name and index, set, refusals."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.params import TABLE, Params
from autopilot.mavlink.server import MavlinkServer
from autopilot.mavlink.services.params import float32, int_to_wire, shortest_decimal, wire_to_int
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import BytesGcs, MemoryTransport, of_type

M = mavlink
REAL32, INT32 = M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32
N = len(TABLE)


def wire_value(pv) -> float:
    """Decode PARAM_VALUE as QGroundControl does: the float's bytes reinterpreted for INT32."""
    return float(wire_to_int(pv.param_value)) if pv.param_type == INT32 else pv.param_value


def param_values(msgs):
    return of_type(msgs, "PARAM_VALUE")


def set_msg(name: str, value: float, kind: int = REAL32, system: int = 1):
    return M.MAVLink_param_set_message(system, 1, name.encode(), value, kind)


def read_msg(name: str = "", index: int = -1):
    return M.MAVLink_param_request_read_message(1, 1, name.encode(), index)


def test_the_whole_list_in_table_order_with_consistent_count_and_index(rig):
    first = param_values(rig.send(M.MAVLink_param_request_list_message(1, 1)))
    assert len(first) == 20  # a burst per tick, not the whole table at once
    values = first + param_values(rig.step(math.ceil(N / 20) - 1))  # 20 a tick: the rest in as many ticks
    assert len(values) == N
    assert [v.param_index for v in values] == list(range(N))
    assert {v.param_count for v in values} == {N}
    assert [v.param_id for v in values] == [p.name for p in TABLE]
    for v, p in zip(values, TABLE, strict=True):
        assert v.param_type == (INT32 if p.type == "INT32" else REAL32), p.name
        # The table's defaults, but for the height reference the rig's motion capture brings (vision).
        expected = 3.0 if p.name == "EKF2_HGT_REF" else float32(p.default)
        assert wire_value(v) == expected, p.name


def test_int32_travels_bytewise_as_px4_and_qgroundcontrol_expect(rig):
    v = param_values(rig.send(read_msg("LOOP_HZ")))[0]
    raw = struct.pack("<f", v.param_value)
    assert struct.unpack("<i", raw)[0] == 250  # the float field's bytes are the integer
    assert v.param_value != 250.0


def test_read_by_name_and_by_index(rig):
    by_name = param_values(rig.send(read_msg("MC_PITCH_P")))
    assert len(by_name) == 1 and by_name[0].param_id == "MC_PITCH_P"
    index = by_name[0].param_index
    assert index == [p.name for p in TABLE].index("MC_PITCH_P")
    by_index = param_values(rig.send(read_msg("ignored when an index is given", index)))
    assert by_index[0].param_id == "MC_PITCH_P" and by_index[0].param_value == pytest.approx(6.5)


def test_unknown_names_and_indices_answer_param_error(rig):
    for msg, index in ((read_msg("NO_SUCH_PARAM"), -1), (read_msg(index=N), N)):
        answer = rig.send(msg)
        assert param_values(answer) == []
        err = of_type(answer, "PARAM_ERROR")[0]
        assert err.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST and err.param_index == index
        assert (err.target_system, err.target_component) == (255, 190)  # back to whoever asked


def test_set_a_real32_value_applies_it_to_the_controller_at_once(rig):
    rate = rig.sil.vehicle.rate_control
    answer = param_values(rig.send(set_msg("MC_ROLLRATE_P", 0.2)))
    assert len(answer) == 1  # exactly one acknowledgement
    assert answer[0].param_id == "MC_ROLLRATE_P" and answer[0].param_value == float32(0.2)
    assert rig.sil.params["MC_ROLLRATE_P"] == 0.2  # the decimal meant, not float32's 0.200000003
    assert rate.roll.kp == 0.2
    again = param_values(rig.send(read_msg("MC_ROLLRATE_P")))[0]
    assert again.param_value == float32(0.2)


def test_set_an_int32_value_bytewise(rig):
    answer = param_values(rig.send(set_msg("ATT_USE_MAG", int_to_wire(0), INT32)))
    assert wire_value(answer[0]) == 0.0 and rig.sil.params["ATT_USE_MAG"] == 0
    assert rig.sil.vehicle.attitude_filter.use_mag is False


def test_a_value_at_the_range_edge_is_not_refused_for_float32_rounding(rig):
    # float32(0.8) is 0.800000011920929, above MPC_THR_HOVER's maximum of 0.8 if taken literally.
    answer = param_values(rig.send(set_msg("MPC_THR_HOVER", 0.8)))
    assert rig.sil.params["MPC_THR_HOVER"] == 0.8 and answer[0].param_value == float32(0.8)
    assert of_type(rig.take(), "STATUSTEXT") == []


@pytest.mark.parametrize(
    "name, value, kind, words",
    [
        ("MC_ROLLRATE_P", 5.0, REAL32, ["MC_ROLLRATE_P", "outside 0..2"]),
        ("MC_ROLLRATE_P", float("nan"), REAL32, ["not finite"]),
        ("ATT_USE_MAG", 0.5, REAL32, ["not a whole number"]),
        ("LOOP_HZ", 250.0, INT32, ["outside 50..1000", "bytewise"]),  # a float where the int's bytes belong
        ("MC_ROLLRATE_P", 1.0, M.MAV_PARAM_TYPE_UINT8, ["type 1 not supported"]),
        # In range, but below the hover thrust: the set would leave the altitude controller inconsistent.
        ("MPC_THR_MAX", 0.5, REAL32, ["MPC_THR_MAX", "MPC_THR_MIN <= MPC_THR_HOVER <= MPC_THR_MAX"]),
        ("POS_LOOP_HZ", int_to_wire(100), INT32, ["LOOP_HZ to be POS_LOOP_HZ times a whole number"]),
    ],
)
def test_a_refused_set_answers_the_unchanged_value_and_says_why(rig, name, value, kind, words):
    before = rig.sil.params[name]
    answer = rig.send(set_msg(name, value, kind))
    pv = param_values(answer)
    assert len(pv) == 1 and wire_value(pv[0]) == float32(before)
    assert rig.sil.params[name] == before
    text = "".join(t.text for t in of_type(answer, "STATUSTEXT"))  # chunks of one text
    assert all(w in text for w in words), text
    assert of_type(answer, "STATUSTEXT")[0].severity == M.MAV_SEVERITY_WARNING


def test_setting_an_unknown_parameter_answers_param_error(rig):
    answer = rig.send(set_msg("NO_SUCH_PARAM", 1.0))
    assert param_values(answer) == []
    assert of_type(answer, "PARAM_ERROR")[0].error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_a_set_for_another_system_changes_nothing_and_gets_no_answer(rig):
    answer = rig.send(set_msg("MC_ROLLRATE_P", 0.3, system=2))
    assert param_values(answer) == [] and rig.sil.params["MC_ROLLRATE_P"] == 0.15
    assert rig.server.endpoint.ignored == 1


def test_a_change_made_elsewhere_is_announced(rig):
    rig.sil.params.set("MC_YAW_P", 3.0)  # a scenario line or a Python script
    pv = param_values(rig.step())
    assert [(v.param_id, v.param_value) for v in pv] == [("MC_YAW_P", 3.0)]


def test_a_set_is_persisted(tmp_path):
    path = tmp_path / "params.params"
    sil = Sil(Params(path), seed=0)
    transport, gcs = MemoryTransport(), BytesGcs()
    server = MavlinkServer(sil.bus, sil.commands, sil.params, sil.origin, transport=transport, raise_errors=True)
    transport.inbox.append((0, gcs.encode(set_msg("MC_PITCH_P", 7.25))))
    server.poll(0.0)
    assert Params(path)["MC_PITCH_P"] == 7.25  # a fresh load from the file


def test_shortest_decimal():
    assert shortest_decimal(float32(0.2)) == 0.2
    assert shortest_decimal(float32(6.5)) == 6.5
    assert shortest_decimal(float32(0.015)) == 0.015
    assert float32(shortest_decimal(float32(1 / 3))) == float32(1 / 3)
