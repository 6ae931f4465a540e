"""HIL_STATE_QUATERNION on request (MAVSDK's ``telemetry.set_rate_ground_truth``): the simulator's truth from
the bus, in the MAVLink spec's units, through a pymavlink ground station; refused without a simulator."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import GRAVITY_M_S2, GeoOrigin
from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_TRUTH
from autopilot.mavlink.server import MavlinkServer
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import BytesGcs, MemoryTransport, Rig, UdpStation, of_type

M = mavlink
HSQ = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION


def long(command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(1, 1, command, 0, *p)


def ack(msgs, command: int) -> int:
    acks = [a for a in of_type(msgs, "COMMAND_ACK") if a.command == command]
    assert len(acks) == 1, acks
    return acks[0].result


def test_request_message_answers_the_truth_in_the_specs_units(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(5.0).ok
    assert rig.sil.run_until(lambda: rig.sil.truth.z_m < -1.5, timeout_s=10)  # climbing: velocities not zero
    truth = rig.sil.bus.latest(T_TRUTH)  # what the server reads in the next tick, before the vehicle steps
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, HSQ))
    assert ack(answer, M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_ACCEPTED
    (hsq,) = of_type(answer, "HIL_STATE_QUATERNION")
    assert hsq.time_usec == round(truth.timestamp_s * 1e6)
    assert all(math.isclose(a, b, abs_tol=1e-6)
               for a, b in zip(hsq.attitude_quaternion, (truth.qw, truth.qx, truth.qy, truth.qz), strict=True))
    assert math.isclose(hsq.rollspeed, truth.p_rad_s, abs_tol=1e-6)
    assert math.isclose(hsq.yawspeed, truth.r_rad_s, abs_tol=1e-6)
    lat, lon, alt_mm = GeoOrigin(*rig.sil.origin).to_global_int(truth.x_m, truth.y_m, truth.z_m)
    assert (hsq.lat, hsq.lon, hsq.alt) == (lat, lon, alt_mm)
    assert hsq.alt > rig.sil.origin[2] * 1000 + 1500  # mm AMSL, above the ground
    assert hsq.vz == round(truth.vz_m_s * 100) and hsq.vz < -20  # cm/s, NED: climbing is negative
    speed = math.sqrt(truth.vx_m_s ** 2 + truth.vy_m_s ** 2 + truth.vz_m_s ** 2)
    assert hsq.true_airspeed == hsq.ind_airspeed == round(speed * 100)
    assert hsq.zacc == round(truth.az_m_s2 * 1000 / GRAVITY_M_S2) and hsq.zacc < -900  # mG: thrust holds it up


def test_set_message_interval_streams_it_and_stops(rig):
    rig.ready()
    assert of_type(rig.run(1.0), "HIL_STATE_QUATERNION") == []  # not streamed unless asked
    answer = rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, HSQ, 20_000))  # 50 Hz
    assert ack(answer, M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_ACCEPTED
    got = of_type(rig.run(2.0), "HIL_STATE_QUATERNION")
    assert 95 <= len(got) <= 105
    assert all(abs(m.zacc + 1000) < 30 for m in got)  # on the ground: -1 g along body z, in mG
    assert all(abs(m.alt - rig.sil.origin[2] * 1000) < 500 for m in got)
    answer = rig.send(long(M.MAV_CMD_GET_MESSAGE_INTERVAL, HSQ))
    (interval,) = of_type(answer, "MESSAGE_INTERVAL")
    assert interval.interval_us == 20_000
    rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, HSQ, -1))
    assert of_type(rig.run(1.0), "HIL_STATE_QUATERNION") == []


class NoTruth:
    """The vehicle's bus as on hardware: no simulator, nothing on T_TRUTH."""

    def __init__(self, bus) -> None:
        self._bus = bus

    def latest(self, topic: str, default=None):
        return default if topic == T_TRUTH else self._bus.latest(topic, default)

    def __getattr__(self, name: str):
        return getattr(self._bus, name)


def test_without_a_simulator_it_is_refused_as_before():
    sil = Sil(seed=0)
    transport = MemoryTransport()
    server = MavlinkServer(NoTruth(sil.bus), sil.commands, sil.params, sil.origin, transport=transport,
                           raise_errors=True)
    sil.services.append(server.poll)
    rig = Rig(sil=sil, server=server, transport=transport, gcs=BytesGcs(), echoed=[])
    rig.run(0.5)
    assert ack(rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, HSQ, 20_000)),
               M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_FAILED
    assert ack(rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, HSQ)), M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_DENIED
    (interval,) = of_type(rig.send(long(M.MAV_CMD_GET_MESSAGE_INTERVAL, HSQ)), "MESSAGE_INTERVAL")
    assert interval.interval_us == 0  # "not available"
    assert of_type(rig.run(1.0), "HIL_STATE_QUATERNION") == []
    server.close()


def test_over_udp_as_mavsdk_asks():
    station = UdpStation()
    try:
        station.pump(lambda msgs: of_type(msgs, "HEARTBEAT"), sim_s=3.0)
        station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, HSQ, 100_000, 0, 0, 0, 0, 0)
        station.pump(lambda msgs: [a for a in of_type(msgs, "COMMAND_ACK")
                                   if a.command == M.MAV_CMD_SET_MESSAGE_INTERVAL
                                   and a.result == M.MAV_RESULT_ACCEPTED], sim_s=1.0)
        got = []
        station.pump(lambda msgs: got.extend(of_type(msgs, "HIL_STATE_QUATERNION")) or len(got) >= 5, sim_s=2.0)
        assert all(abs(math.sqrt(sum(v * v for v in m.attitude_quaternion)) - 1.0) < 1e-5 for m in got)
        assert station.sil.vehicle.commander.mode.name is FlightMode.HOLD
    finally:
        station.close()


def test_in_hil_it_is_the_simulators_own_hil_state_quaternion_sent_back():
    from tests.hil.helpers import LoopbackPair

    pair = LoopbackPair("tcp")
    transport = MemoryTransport()
    server = MavlinkServer(pair.bus, pair.commands, pair.params, pair.runner.origin, transport=transport,
                           raise_errors=True)
    pair.services.append(server.poll)
    gcs = BytesGcs()
    try:
        for _ in range(50):
            pair.step()
        transport.sent.clear()
        transport.inbox.append((0, gcs.encode(long(M.MAV_CMD_REQUEST_MESSAGE, HSQ))))
        truth = pair.bus.latest(T_TRUTH)  # decoded from the simulator's HIL_STATE_QUATERNION
        pair.step()
        msgs = gcs.decode(transport.sent)
        assert ack(msgs, M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_ACCEPTED
        (hsq,) = of_type(msgs, "HIL_STATE_QUATERNION")
        lat, lon, alt = GeoOrigin(*pair.runner.origin).to_global_int(truth.x_m, truth.y_m, truth.z_m)
        assert abs(hsq.lat - lat) <= 1 and abs(hsq.lon - lon) <= 1 and abs(hsq.alt - alt) <= 1
        assert abs(hsq.zacc + 1000) < 30  # standing: -1 g along body z, as the simulator sent it
        assert hsq.time_usec == round(truth.timestamp_s * 1e6)
    finally:
        server.close()
        pair.close()
