"""End to end over UDP loopback: pymavlink's mavutil as the ground station, the vehicle's link sending
to it as PX4 SITL sends to QGroundControl, lockstep SIL stepped in the test thread.

Every wait is bounded twice: by simulated time (steps) and by wall time.
"""

from __future__ import annotations

import math
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.core.params import TABLE
from autopilot.mavlink import identity
from autopilot.mavlink.transport import Transport
from tests.mavlink.helpers import BytesGcs, UdpStation

M = mavlink
WALL_TIMEOUT_S = 10.0


class Station(UdpStation):
    """A pymavlink ground station on an ephemeral UDP port, and the SIL it watches."""

    def collect(self, name: str, n: int, sim_s: float = 5.0) -> list:
        found: list = []

        def enough(msgs):
            found.extend(m for m in msgs if m.get_type() == name)
            return len(found) >= n

        self.pump(enough, sim_s)
        return found


@pytest.fixture(scope="module")
def station():
    s = Station()
    yield s
    s.close()


def test_the_ground_station_sees_a_px4_quadrotor_in_hold(station):
    station.sil.step()  # the first tick sends the first heartbeat
    hb = station.gcs.wait_heartbeat(timeout=2.0)
    assert hb is not None and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert identity.from_px4(*identity.custom_mode_parts(hb.custom_mode)) is FlightMode.HOLD
    assert station.gcs.flightmode == "LOITER"  # pymavlink's own PX4 mode table agrees
    c = station.sil.vehicle.commander
    assert station.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)


def test_the_whole_parameter_list_downloads_consistently(station, capsys):
    values: dict[int, object] = {}

    def complete(msgs):
        for m in msgs:
            if m.get_type() == "PARAM_VALUE":
                values[m.param_index] = m
        return len(values) == len(TABLE)

    station.heard()
    station.drain()
    start = time.perf_counter()
    station.gcs.mav.param_request_list_send(1, 1)
    station.pump(complete, sim_s=2.0)
    elapsed = time.perf_counter() - start
    assert sorted(values) == list(range(len(TABLE)))
    assert all(v.param_count == len(TABLE) for v in values.values())
    assert [values[i].param_id for i in range(len(TABLE))] == [p.name for p in TABLE]
    with capsys.disabled():
        print(f"\n  full parameter download over UDP loopback: {len(TABLE)} values in {elapsed * 1000:.0f} ms")


def _param_value(station, name: str):
    def answer(msgs):
        return next((m for m in msgs if m.get_type() == "PARAM_VALUE" and m.param_id == name), None)

    return station.pump(answer, sim_s=1.0)


def test_set_a_parameter_and_read_it_back(station):
    station.gcs.mav.param_set_send(1, 1, b"MC_PITCHRATE_P", 0.18, M.MAV_PARAM_TYPE_REAL32)
    assert _param_value(station, "MC_PITCHRATE_P").param_value == pytest.approx(0.18, abs=1e-7)
    assert station.sil.params["MC_PITCHRATE_P"] == 0.18
    station.gcs.mav.param_request_read_send(1, 1, b"MC_PITCHRATE_P", -1)
    assert _param_value(station, "MC_PITCHRATE_P").param_value == pytest.approx(0.18, abs=1e-7)
    # (No auto-disarm on the ground while the tests below take their time between arming and take-off.)
    station.gcs.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", 0.0, M.MAV_PARAM_TYPE_REAL32)
    assert _param_value(station, "COM_DISARM_PRFLT").param_value == 0.0
    # An INT32 the way pymavlink's mavparm sends a typed value: bytewise.
    raw = struct.unpack("<f", struct.pack("<i", 0))[0]
    station.gcs.mav.param_set_send(1, 1, b"EST_USE_BARO", raw, M.MAV_PARAM_TYPE_INT32)
    pv = _param_value(station, "EST_USE_BARO")
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 0 and station.sil.params["EST_USE_BARO"] == 0
    station.gcs.mav.param_set_send(1, 1, b"EST_USE_BARO", struct.unpack("<f", struct.pack("<i", 1))[0], 6)
    _param_value(station, "EST_USE_BARO")
    assert station.sil.params["EST_USE_BARO"] == 1


def test_a_refused_set_returns_the_old_value_and_a_statustext(station):
    station.drain()
    station.gcs.mav.param_set_send(1, 1, b"MC_PITCHRATE_P", 9.0, M.MAV_PARAM_TYPE_REAL32)
    texts: list = []

    def both(msgs):
        texts.extend(m for m in msgs if m.get_type() == "STATUSTEXT")
        values = [m for m in station.seen[-200:] if m.get_type() == "PARAM_VALUE" and m.param_id == "MC_PITCHRATE_P"]
        return values[-1] if texts and values else None

    pv = station.pump(both, sim_s=1.0)
    assert pv.param_value == pytest.approx(0.18, abs=1e-7)
    assert station.sil.params["MC_PITCHRATE_P"] == 0.18
    assert "outside" in "".join(t.text for t in texts)


def _ack(station, command: int):
    def answer(msgs):
        return next((m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command), None)

    start = time.perf_counter()
    ack = station.pump(answer, sim_s=1.0)
    return ack, time.perf_counter() - start


def test_modes_by_pymavlinks_px4_names_and_arming_by_command(station, capsys):
    gcs, c = station.gcs, station.sil.vehicle.commander
    station.drain()
    gcs.set_mode("POSCTL")  # pymavlink's PX4 mode table: DO_SET_MODE with main 3
    ack, latency = _ack(station, M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_ACCEPTED and c.mode.name is FlightMode.POSITION
    station.pump(lambda msgs: any(m.get_type() == "HEARTBEAT" for m in msgs), sim_s=1.5)
    assert gcs.flightmode == "POSCTL"
    gcs.set_mode("LOITER")
    assert _ack(station, M.MAV_CMD_DO_SET_MODE)[0].result == M.MAV_RESULT_ACCEPTED
    gcs.arducopter_arm()  # COMMAND_LONG ARM_DISARM param1 = 1
    assert _ack(station, M.MAV_CMD_COMPONENT_ARM_DISARM)[0].result == M.MAV_RESULT_ACCEPTED and c.armed
    station.pump(lambda msgs: any(m.get_type() == "HEARTBEAT" for m in msgs), sim_s=1.5)
    assert gcs.motors_armed()
    with capsys.disabled():
        print(f"\n  DO_SET_MODE -> COMMAND_ACK over UDP loopback, lockstep at full speed: {latency * 1e3:.2f} ms")


def test_attitude_and_global_position_agree_with_the_sim_truth_in_flight(station):
    sil = station.sil
    c = sil.vehicle.commander
    assert c.armed  # by the previous test, over the wire
    home_amsl = sil.origin[2] - c.home[2]
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 6, home_amsl + 3.0)
    assert _ack(station, M.MAV_CMD_NAV_TAKEOFF)[0].result == M.MAV_RESULT_ACCEPTED
    assert sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=20)
    assert c.goto(4.0, -3.0, -3.0, math.radians(60)).ok
    sil.run_for(10.0)
    station.drain()
    hb = station.collect("HEARTBEAT", 1)[-1]
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE
    att = station.collect("ATTITUDE", 1)[-1]
    t = sil.truth
    assert math.degrees(abs(att.roll - t.roll_rad)) < 2.0 and math.degrees(abs(att.pitch - t.pitch_rad)) < 2.0
    assert math.degrees(abs(math.remainder(att.yaw - t.yaw_rad, 2 * math.pi))) < 3.0
    assert att.yaw == pytest.approx(math.radians(60), abs=math.radians(5))
    g = station.collect("GLOBAL_POSITION_INT", 1)[-1]
    t = sil.truth
    origin = station.server.origin
    north, east, down = origin.to_local_int(g.lat, g.lon, g.alt)
    assert math.hypot(north - t.x_m, east - t.y_m) < 0.15  # estimate vs truth, through the wire encoding
    assert abs(down - t.z_m) < 0.2
    assert (north, east) == pytest.approx((4.0, -3.0), abs=0.4)  # where it was sent
    # Independently of our conversion: JSBSim's own geodetic position.
    jsb_lat = math.degrees(sil.sim.get_property("position/lat-geod-rad"))
    jsb_lon = math.degrees(sil.sim.get_property("position/long-gc-rad"))
    assert abs(g.lat * 1e-7 - jsb_lat) * 111_200 < 0.15
    assert abs(g.lon * 1e-7 - jsb_lon) * 111_200 * math.cos(math.radians(jsb_lat)) < 0.15
    assert g.relative_alt == pytest.approx(3000, abs=200) and g.hdg == pytest.approx(6000, abs=500)


# --- the transport on its own ---------------------------------------------------------------------------


def test_a_tcpin_link_accepts_a_client_and_both_directions_carry_bytes():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    transport = Transport([f"tcpin:127.0.0.1:{port}"])
    client = socket.create_connection(("127.0.0.1", port), timeout=2.0)
    try:
        gcs = BytesGcs()
        packet = gcs.encode(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 0, 0, 0, 0, 3))
        client.sendall(packet)
        deadline = time.monotonic() + WALL_TIMEOUT_S
        got = b""
        while len(got) < len(packet):
            got += b"".join(data for _, data in transport.receive())
            assert time.monotonic() < deadline
        assert got == packet
        transport.send([b"\xfdvehicle"])
        assert client.recv(64) == b"\xfdvehicle"
    finally:
        client.close()
        transport.close()


def test_udpin_answers_whoever_wrote_to_it():
    transport = Transport(["udpin:127.0.0.1:0"])
    port = transport.links[0].conn.port.getsockname()[1]
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.settimeout(2.0)
    try:
        peer.sendto(b"hello", ("127.0.0.1", port))
        deadline = time.monotonic() + WALL_TIMEOUT_S
        chunks: list = []
        while not chunks:
            chunks = transport.receive()
            assert time.monotonic() < deadline
        assert chunks == [(0, b"hello")]
        transport.send([b"reply"])
        assert peer.recvfrom(64)[0] == b"reply"
    finally:
        peer.close()
        transport.close()
