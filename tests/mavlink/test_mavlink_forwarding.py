"""Forwarding between links, as PX4's MAVLink router forwards between its instances: two pymavlink peers on two
UDP loopback links (a ground station we send to, a companion that writes to the port we listen on, as PX4 SITL's
payload link on 14280), the lockstep SIL stepped here. What a companion's battery (component 180) says reaches
the ground station unchanged (system, component, battery id, even its signature); what is addressed only to the
autopilot stays here; nothing goes back on the link it came from; a target is forwarded only where it was heard."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.server import MavlinkServer
from autopilot.mavlink.transport import DEFAULT_URLS
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import BytesGcs, of_type
from tests.processes import free_udp_port

M = mavlink
BATTERY = M.MAV_COMP_ID_BATTERY  # 180
WALL_TIMEOUT_S = 10.0


class Rig:
    def __init__(self) -> None:
        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        gcs_port = self.gcs.port.getsockname()[1]
        self.payload_port = free_udp_port()
        self.sil = Sil(seed=0)
        self.server = MavlinkServer(self.sil.bus, self.sil.commands, self.sil.params, self.sil.origin,
                                    urls=[f"udpout:127.0.0.1:{gcs_port}", f"udpin:127.0.0.1:{self.payload_port}"],
                                    raise_errors=True)
        self.sil.services.append(self.server.poll)
        # The companion: our system id, the battery's component, writing to the vehicle's payload port.
        self.companion = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.payload_port}", source_system=1,
                                                    source_component=BATTERY)
        self.got: dict[str, list] = {"gcs": [], "companion": []}

    def close(self) -> None:
        self.server.close()
        self.gcs.close()
        self.companion.close()

    def drain(self) -> None:
        for name, conn in (("gcs", self.gcs), ("companion", self.companion)):
            for _ in range(10_000):
                m = conn.recv_match(blocking=False)
                if m is None:
                    break
                if m.get_type() != "BAD_DATA":
                    self.got[name].append(m)

    def pump(self, until, sim_s: float = 2.0):
        deadline = time.monotonic() + WALL_TIMEOUT_S
        for _ in range(round(sim_s * self.sil.loop_hz)):
            self.sil.step()
            self.drain()
            if until():
                return True
            assert time.monotonic() < deadline, "wall-clock timeout"
        return False

    def seen(self, who: str, kind: str, src=None) -> list:
        return [m for m in self.got[who] if m.get_type() == kind
                and (src is None or (m.get_srcSystem(), m.get_srcComponent()) == src)]


@pytest.fixture
def rig():
    r = Rig()
    r.sil.step()
    assert r.gcs.wait_heartbeat(timeout=2.0) is not None  # the ground station knows where to answer
    r.companion.mav.heartbeat_send(M.MAV_TYPE_BATTERY, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert r.pump(lambda: r.seen("companion", "HEARTBEAT", (1, 1)))  # the vehicle answers the companion's port
    yield r
    r.close()


def battery(conn, battery_id: int, temperature_cdeg: int) -> None:
    conn.mav.battery_status_send(battery_id, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, temperature_cdeg,
                                 [4000] * 4 + [65535] * 6, -1, -1, -1, 80)


def test_a_companions_battery_reaches_the_ground_station_with_its_ids_and_not_back(rig):
    for battery_id, temperature in ((120, 2600), (121, 32767)):
        battery(rig.companion, battery_id, temperature)
    assert rig.pump(lambda: len(rig.seen("gcs", "BATTERY_STATUS", (1, BATTERY))) == 2)
    got = {m.id: m.temperature for m in rig.seen("gcs", "BATTERY_STATUS", (1, BATTERY))}
    assert got == {120: 2600, 121: 32767}
    assert rig.seen("gcs", "HEARTBEAT", (1, BATTERY))  # the companion's heartbeat too: a broadcast
    rig.gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert rig.pump(lambda: rig.seen("companion", "HEARTBEAT", (255, 190)))  # a broadcast the other way
    assert not rig.seen("companion", "BATTERY_STATUS", (1, BATTERY))  # never back on the link it came from
    assert not rig.seen("gcs", "HEARTBEAT", (255, 190))
    assert rig.server.endpoint.forwarded >= 4


def test_a_command_for_the_companion_is_forwarded_one_for_the_autopilot_is_not(rig):
    gcs = rig.gcs.mav
    gcs.command_long_send(1, BATTERY, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_BATTERY_STATUS, 0, 0, 0, 0, 0, 0)
    gcs.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    assert rig.pump(lambda: rig.seen("companion", "COMMAND_LONG"))
    assert rig.pump(lambda: any(a.command == M.MAV_CMD_REQUEST_MESSAGE for a in rig.seen("gcs", "COMMAND_ACK")))
    rig.pump(lambda: False, sim_s=0.3)
    forwarded = rig.seen("companion", "COMMAND_LONG")
    assert [(c.target_component, c.param1) for c in forwarded] == [(BATTERY, M.MAVLINK_MSG_ID_BATTERY_STATUS)]
    assert (forwarded[0].get_srcSystem(), forwarded[0].get_srcComponent()) == (255, 190)  # unchanged sender
    assert rig.seen("gcs", "AUTOPILOT_VERSION", (1, 1))  # the autopilot's own, answered here


def test_a_message_for_another_system_goes_only_where_that_system_was_heard(rig):
    gcs = rig.gcs.mav
    gcs.param_request_list_send(7, 1)  # nobody is system 7 yet: forwarded nowhere
    rig.pump(lambda: False, sim_s=0.3)
    assert not rig.seen("companion", "PARAM_REQUEST_LIST")
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{rig.payload_port}", source_system=7, source_component=1)
    try:
        other.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0)
        assert rig.pump(lambda: rig.seen("gcs", "HEARTBEAT", (7, 1)))
        gcs.param_request_list_send(7, 1)
        got = []

        def other_got():
            m = other.recv_match(type="PARAM_REQUEST_LIST", blocking=False)
            if m is not None:
                got.append(m)
            return got

        assert rig.pump(other_got)
        assert (got[0].target_system, got[0].get_srcSystem()) == (7, 255)
    finally:
        other.close()


def test_a_signed_packet_is_forwarded_byte_for_byte(rig):
    """A companion signing its own traffic (with a key the vehicle does not have, and does not check without one):
    the signature travels on untouched, for the ground station to check."""
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.settimeout(0.0)
    server = MavlinkServer(rig.sil.bus, rig.sil.commands, rig.sil.params, rig.sil.origin,
                           urls=[f"udpout:127.0.0.1:{raw.getsockname()[1]}", f"udpin:127.0.0.1:{free_udp_port()}"],
                           raise_errors=True)
    try:
        class Out:
            data = b""

            def write(self, d):
                Out.data = bytes(d)

        enc = M.MAVLink(Out(), srcSystem=1, srcComponent=BATTERY)
        enc.signing.secret_key, enc.signing.link_id = bytes(range(32)), 3
        enc.signing.sign_outgoing, enc.signing.timestamp = True, 1_000_000
        enc.battery_status_send(122, M.MAV_BATTERY_FUNCTION_PAYLOAD, M.MAV_BATTERY_TYPE_LIPO, 2600,
                                [4000] * 4 + [65535] * 6, -1, -1, -1, 0)
        signed = Out.data
        assert len(signed) > 13 and signed[2] & M.MAVLINK_IFLAG_SIGNED
        server.endpoint.receive(signed, 0.0, 1)
        server.poll(0.0)
        deadline = time.monotonic() + 2.0
        received = []
        while time.monotonic() < deadline:
            try:
                received.append(raw.recv(2048))
            except BlockingIOError:
                if any(r == signed for r in received):
                    break
                time.sleep(0.01)
        assert signed in received
    finally:
        server.close()
        raw.close()


def test_forwarding_off_routes_nothing(rig):
    rig.server.endpoint.forward = False
    battery(rig.companion, 120, 2600)
    rig.pump(lambda: False, sim_s=0.5)
    assert not rig.seen("gcs", "BATTERY_STATUS", (1, BATTERY))


def test_the_default_links_include_px4_sitls_payload_link_on_loopback():
    assert "udpin:127.0.0.1:14280" in DEFAULT_URLS
    assert all("127.0.0.1:" in url for url in DEFAULT_URLS)


def test_a_companions_batteries_are_reported_as_the_autopilots_too_keeping_ids_but_not_a_payloads(rig):
    """PX4's test_mavlink_batteries_keep_ids_and_instances: BATTERY_STATUS from component 180 becomes one of the
    autopilot's battery instances, with its id and temperature; a payload battery is not the vehicle's."""
    rig.companion.mav.battery_status_send(122, M.MAV_BATTERY_FUNCTION_PAYLOAD, M.MAV_BATTERY_TYPE_LIPO, 2600,
                                          [4000] * 4 + [65535] * 6, -1, -1, -1, 0)
    battery(rig.companion, 120, 2600)
    battery(rig.companion, 121, 32767)

    def ours():
        return {m.id: m for m in rig.seen("gcs", "BATTERY_STATUS", (1, 1))}

    rig.got["gcs"].clear()
    assert rig.pump(lambda: {0, 120, 121} <= set(ours()), sim_s=5.0)
    rig.pump(lambda: False, sim_s=2.5)  # another round of the 0.5 Hz stream
    got = ours()
    assert set(got) == {0, 120, 121}  # 122, the payload's, only forwarded (component 180), never ours
    assert (got[120].temperature, got[121].temperature) == (2600, 32767)
    assert list(got[120].voltages[:5]) == [4000] * 4 + [65535] and got[120].battery_remaining == 80
    assert {m.id for m in rig.seen("gcs", "BATTERY_STATUS", (1, BATTERY))} == {120, 121, 122}


def test_external_batteries_fill_three_slots_others_systems_are_not_ours_and_silent_ones_expire(rig):
    for battery_id in (130, 131, 132, 133):  # the fourth finds every slot taken
        battery(rig.companion, battery_id, 2000)
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{rig.payload_port}", source_system=7, source_component=180)
    try:
        battery(other, 140, 2000)  # another vehicle's battery is not ours
        rig.pump(lambda: False, sim_s=0.5)
    finally:
        other.close()
    external = rig.server.external_batteries
    assert [m.id for m in external.messages()] == [130, 131, 132]
    rig.sil.run_for(31.0)  # nobody reports them again
    assert external.messages() == []


def test_with_signing_on_a_refused_packet_is_not_forwarded_a_signed_one_is_unchanged():
    """Signing on link 0 (the ground station's), link 1 outside it (a companion without the key, ?signing=off)."""
    from tests.mavlink.test_mavlink_signing import KEY, Core, setup_signing

    core = Core(["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14560?signing=off"])
    core.sil.step()
    companion = BytesGcs(system=1, component=BATTERY)
    core.transport.inbox.append((1, companion.encode(M.MAVLink_heartbeat_message(
        M.MAV_TYPE_BATTERY, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))))  # link 1 heard: the companion is there
    core.sil.step()
    core.sign(KEY)
    core.send(setup_signing(KEY))
    assert core.server.signing.active
    core.out(0), core.out(1)
    ep = core.server.endpoint
    forwarded = ep.forwarded

    intruder = BytesGcs(system=254)
    core.transport.inbox.append((0, intruder.encode(M.MAVLink_command_long_message(
        1, BATTERY, M.MAV_CMD_REQUEST_MESSAGE, 0, 147.0, 0, 0, 0, 0, 0, 0))))
    core.sil.step()
    assert ep.refused == 1 and ep.forwarded == forwarded  # refused on the signed link: nobody gets it
    assert of_type(companion.decode(core.out(1)), "COMMAND_LONG") == []

    signed = core.send(M.MAVLink_command_long_message(1, BATTERY, M.MAV_CMD_REQUEST_MESSAGE, 0, 147.0, 0, 0, 0,
                                                      0, 0, 0))
    assert signed[2] & M.MAVLINK_IFLAG_SIGNED
    assert signed in core.out(1)  # byte for byte, signature and all, on to the companion
    assert ep.forwarded == forwarded + 1
