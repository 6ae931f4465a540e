"""MAV_SYS_ID is the vehicle's MAVLink system id: everything it sends says so, only what is addressed to it (or
broadcast) is acted on, and a PARAM_SET of it is stored for the next start, not applied under a ground station."""

from __future__ import annotations

from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.services.params import int_to_wire, wire_to_int
from autopilot.runtime.sil import profile_params
from tests.mavlink.helpers import make_rig, of_type

M = mavlink


def _rig(system_id: int):
    params = profile_params("mocap")
    params.set("MAV_SYS_ID", system_id)
    return make_rig(params=params)


def test_system_5_sends_as_5_and_answers_only_what_is_for_5():
    rig = _rig(5)
    sent = rig.run(1.5)
    assert of_type(sent, "HEARTBEAT") and {m.get_srcSystem() for m in sent} == {5}
    ping = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                          0, 0, 0, 0, 0, 0)
    assert of_type(rig.send(ping), "COMMAND_ACK") == []  # for system 1: not us
    ping.target_system = 5
    acks = of_type(rig.send(ping), "COMMAND_ACK")
    assert [(a.get_srcSystem(), a.result) for a in acks] == [(5, M.MAV_RESULT_ACCEPTED)]


def test_a_new_system_id_is_stored_and_applies_at_the_next_start():
    rig = _rig(5)
    rig.run(0.2)
    answer = of_type(rig.send(M.MAVLink_param_set_message(5, 1, b"MAV_SYS_ID", int_to_wire(6),
                                                          M.MAV_PARAM_TYPE_INT32)), "PARAM_VALUE")
    assert [(a.get_srcSystem(), wire_to_int(a.param_value)) for a in answer] == [(5, 6)]
    assert rig.sil.params["MAV_SYS_ID"] == 6
    assert {m.get_srcSystem() for m in rig.run(1.5)} == {5}  # the link keeps the identity it started with
    restarted = make_rig(params=rig.sil.params)
    assert {m.get_srcSystem() for m in restarted.run(1.5)} == {6}
