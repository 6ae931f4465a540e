"""AUTOPILOT_VERSION: the capability bits claim exactly what the server's services handle, the software
version is ours in PX4's packing, the uid is stable; answered to REQUEST_MESSAGE (COMMAND_LONG and
COMMAND_INT) and to the old REQUEST_AUTOPILOT_CAPABILITIES, in bytes and over UDP."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import development as mavlink

import autopilot
from autopilot.core.messages import FlightMode
from autopilot.mavlink.endpoint import Endpoint
from autopilot.mavlink.services import version
from tests.mavlink.helpers import make_rig, of_type
from tests.mavlink.test_mavlink_commands import ack_of, long
from tests.mavlink.test_mavlink_udp_gcs import Station

M = mavlink
CAP = M.enums["MAV_PROTOCOL_CAPABILITY"]

# Each claimable bit and the messages that must be handled for it (the protocol the bit promises).
NEEDS = {
    M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT: {"COMMAND_INT"},
    M.MAV_PROTOCOL_CAPABILITY_MISSION_INT: {"MISSION_ITEM_INT", "MISSION_REQUEST_INT"},
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT: {"MISSION_ITEM", "MISSION_REQUEST"},
    M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE: {"PARAM_SET"},
    M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED: {"SET_POSITION_TARGET_LOCAL_NED"},
    M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT: {"SET_POSITION_TARGET_GLOBAL_INT"},
    M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET: {"SET_ATTITUDE_TARGET"},
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE: {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST",
                                              "MISSION_CLEAR_ALL"},
    M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY: {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST",
                                              "MISSION_CLEAR_ALL"},
    M.MAV_PROTOCOL_CAPABILITY_FTP: {"FILE_TRANSFER_PROTOCOL"},
}
NEVER = (M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
         M.MAV_PROTOCOL_CAPABILITY_TERRAIN,
         M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION,
         M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION)


def names(bits: int) -> set[str]:
    return {e.name for k, e in CAP.items() if k & bits and k != M.MAV_PROTOCOL_CAPABILITY_ENUM_END}


def test_the_server_claims_the_bits_its_services_earn_and_no_others(rig):
    (v,) = of_type(rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)), "AUTOPILOT_VERSION")
    handled = rig.server.endpoint.handled()
    for bit, needed in NEEDS.items():
        assert bool(v.capabilities & bit) == needed.issubset(handled), CAP[bit].name
    # What the issue asks for, all earned by the services this server runs:
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
                M.MAV_PROTOCOL_CAPABILITY_FTP):
        assert v.capabilities & bit, CAP[bit].name
    assert not any(v.capabilities & bit for bit in NEVER), names(v.capabilities)


def test_a_bit_comes_and_goes_with_the_service_behind_it():
    ep = Endpoint()
    av = version.AutopilotVersion(ep.handled)
    assert av.capabilities() == M.MAV_PROTOCOL_CAPABILITY_MAVLINK2  # nothing handled: only the wire itself

    class Attitudes:
        handles = ("SET_ATTITUDE_TARGET",)

        def handle(self, msg, now_s):
            pass

        def tick(self, now_s):
            pass

    ep.add(Attitudes())
    assert av.capabilities() == M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    # Half a protocol earns nothing: upload needs MISSION_ITEM_INT, download MISSION_REQUEST_INT.
    assert not version.capabilities({"MISSION_ITEM_INT"}) & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT


@pytest.mark.parametrize(("text", "packed"), [
    ("0.1.0", 0x00_01_00_00 | M.FIRMWARE_VERSION_TYPE_OFFICIAL),
    ("1.15.2", 0x01_0F_02_00 | M.FIRMWARE_VERSION_TYPE_OFFICIAL),
    ("1.15.0rc2", 0x01_0F_00_00 | M.FIRMWARE_VERSION_TYPE_RC),
    ("2.0b1", 0x02_00_00_00 | M.FIRMWARE_VERSION_TYPE_BETA),
    ("0.2.0a3", 0x00_02_00_00 | M.FIRMWARE_VERSION_TYPE_ALPHA),
    ("0.3.0.dev4", 0x00_03_00_00 | M.FIRMWARE_VERSION_TYPE_DEV),
])
def test_versions_are_packed_as_px4_packs_its_own(text, packed):
    assert version.pack_version(text) == packed


def test_a_version_that_is_not_one_is_refused():
    with pytest.raises(ValueError, match="not a version"):
        version.pack_version("latest")


def test_our_version_and_a_stable_uid(rig):
    (v,) = of_type(rig.send(long(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)), "AUTOPILOT_VERSION")
    assert v.middleware_sw_version == version.pack_version(autopilot.__version__)
    assert v.flight_sw_version == version.pack_version(version.PX4_INTERFACE)  # the PX4 we answer as
    assert v.flight_sw_version & 0xFF == M.FIRMWARE_VERSION_TYPE_DEV
    assert list(v.flight_custom_version[:3]) == [int(p) for p in autopilot.__version__.split(".")[:3]][::-1]
    major, minor, patch = (int(p) for p in autopilot.__version__.split(".")[:3])
    ours = v.middleware_sw_version
    assert (ours >> 24, ours >> 16 & 0xFF, ours >> 8 & 0xFF) == (major, minor, patch)
    again = make_rig()
    (w,) = of_type(again.send(long(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)), "AUTOPILOT_VERSION")
    assert v.uid == w.uid != 0  # the same vehicle after a restart
    assert version.stable_uid(2) != v.uid  # another system id, another vehicle


def test_answered_to_command_int_too(rig):
    msg = M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_REQUEST_MESSAGE, 0, 0,
                                        M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    answer = rig.send(msg)
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    assert len(of_type(answer, "AUTOPILOT_VERSION")) == 1


def test_udp_a_ground_stations_connect_requests_are_answered():
    """QGroundControl's first questions (its initial-connect sequence): the version, then the modes."""
    station = Station()
    try:
        station.sil.step()
        assert station.gcs.wait_heartbeat(timeout=2.0) is not None
        station.gcs.mav.command_long_send(1, 0, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                          0, 0, 0, 0, 0, 0)  # component 0: anyone on the vehicle
        v = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "AUTOPILOT_VERSION"), None), 1.0)
        assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AVAILABLE_MODES,
                                          0, 0, 0, 0, 0, 0)
        modes = station.collect("AVAILABLE_MODES", len(FlightMode), sim_s=1.0)
        assert sorted(m.mode_index for m in modes) == list(range(1, len(FlightMode) + 1))
        acks = [m for m in station.seen if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_ACCEPTED]
    finally:
        station.close()


def test_protocol_version_answers_request_message_and_the_old_command(rig):
    """QGroundControl asks for PROTOCOL_VERSION second; unanswered, it drops to MAVLink 1 for the session."""
    for msg in (M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 300, 0, 0, 0, 0, 0, 0),
                M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0)):
        answer = rig.send(msg)
        assert ack_of(answer, msg.command).result == M.MAV_RESULT_ACCEPTED
        (pv,) = of_type(answer, "PROTOCOL_VERSION")
        assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)


def test_protocol_version_bytes_follow_the_spec():
    """Message 300 as common.xml defines it: 3 x uint16 then 2 x uint8[8], CRC extra 217, MAVLink 2 framing."""
    mav = M.MAVLink(None, 1, 1)
    packet = version.protocol_version().pack(mav)
    assert packet[0] == 0xFD and int.from_bytes(packet[7:10], "little") == 300
    payload = packet[10:10 + packet[1]]
    assert payload.ljust(22, b"\0") == bytes([200, 0, 100, 0, 200, 0]) + bytes(16)  # MAVLink 2 drops trailing 0s
    crc = M.x25crc(packet[1:10 + packet[1]])
    crc.accumulate(bytes([217]))
    assert int.from_bytes(packet[-2:], "little") == crc.crc
