"""MAVLink 2 signing as a PX4 user meets it: a pymavlink ground station gives the key with SETUP_SIGNING on the
secure link, then flies on signed traffic while an unsigned station on the same link is ignored; the key and the
latest timestamp live in the state directory across restarts; the zero key turns signing off; a corrupt key file
boots unsigned, loudly.

The end-to-end tests run lockstep SIL stepped in the test thread against mavutil ground stations over UDP loopback
(127.0.0.1 only); every wait is bounded by simulated time and by wall time. The rest drive the server's core with
packets in memory.
"""

from __future__ import annotations

import json
import math
import os
import stat
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from autopilot.cli import main as cli
from autopilot.core.messages import SEVERITY_CRITICAL
from autopilot.core.topics import T_ANNOUNCEMENT
from autopilot.mavlink import signing as signing_mod
from autopilot.mavlink.server import MavlinkServer
from autopilot.mavlink.signing import FILE_NAME, SAVE_STEP, UNITS_PER_S, read_key_file, signing_time
from autopilot.mavlink.transport import mark_signing_setup, signing_links
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import BytesGcs, of_type

M = mavlink
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
ZERO_KEY = bytes(32)
WALL_TIMEOUT_S = 20.0
NAN = math.nan


def signed_flag(msg) -> bool:
    """The packet carried a signature (whether or not the receiver could check it)."""
    return bool(msg.get_header().incompat_flags & M.MAVLINK_IFLAG_SIGNED)


def signature_timestamp(msg) -> int:
    low, high = struct.unpack("<IH", bytes(msg.get_msgbuf()[-12:-6]))
    return low + (high << 32)


def statustexts(msgs) -> list[str]:
    texts, chunks = [], {}
    for m in msgs:
        text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
        if not m.id:
            texts.append(text)
        else:
            chunks.setdefault(m.id, []).append((m.chunk_seq, text))
    return texts + ["".join(t for _, t in sorted(parts)) for parts in chunks.values()]


# --- end to end over UDP loopback -----------------------------------------------------------------------------

class Station:
    """A pymavlink ground station (mavutil, as MAVProxy and scripts use it) and everything it has received."""

    def __init__(self, url: str, system: int = 255, component: int = 190) -> None:
        # The vehicle's dialect: pymavlink passes a message it cannot decode without checking its signature.
        self.conn = mavutil.mavlink_connection(url, source_system=system, source_component=component,
                                               dialect="development")
        self.system, self.component = system, component
        self.seen: list = []
        self.refused: list = []  # what its pymavlink refused (unsigned, or a signature that did not check)

    @property
    def port(self) -> int:
        return self.conn.port.getsockname()[1]

    def drain(self) -> list:
        got = []
        for _ in range(10_000):
            m = self.conn.recv_match(blocking=False)
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                if getattr(m, "reason", "") == "Invalid signature":
                    self.refused.append(m)
                continue
            got.append(m)
        self.seen.extend(got)
        return got

    def take(self) -> list:
        seen, self.seen = self.seen, []
        return seen

    def hello(self) -> None:
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(self, command: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.conn.mav.command_long_send(1, 1, command, 0, *p)

    def acks(self, command: int) -> list:
        return [m for m in self.seen if m.get_type() == "COMMAND_ACK" and m.command == command
                and m.target_system == self.system]

    def texts(self) -> list[str]:
        """STATUSTEXTs, a chunked one put together as a ground station does (same id, in chunk_seq order)."""
        return statustexts(m for m in self.seen if m.get_type() == "STATUSTEXT")

    def close(self) -> None:
        self.conn.close()


class Vehicle:
    """Lockstep SIL with its MAVLink server on real UDP links."""

    def __init__(self, urls, state_dir, unix_time_s=time.time) -> None:
        self.sil = Sil(seed=0)
        self.server = MavlinkServer(self.sil.bus, self.sil.commands, self.sil.params, self.sil.origin, urls=urls,
                                    state_dir=state_dir, unix_time_s=unix_time_s, raise_errors=True)
        self.sil.services.append(self.server.poll)
        self.said: list[tuple[int, str]] = []  # every announcement, as the console and the flight log hear them
        self.sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: self.said.append((a.severity, a.text)))

    def port(self, link: int) -> int:
        return self.server.transport.links[link].conn.port.getsockname()[1]

    def pump(self, stations, until, sim_s: float = 10.0) -> None:
        deadline = time.monotonic() + WALL_TIMEOUT_S
        for _ in range(round(sim_s * self.sil.loop_hz)):
            self.sil.step()
            for s in stations:
                s.drain()
            if until():
                return
            assert time.monotonic() < deadline, "wall-clock timeout"
        raise AssertionError(f"condition not met within {sim_s} s simulated")

    def ready(self) -> None:
        c = self.sil.vehicle.commander
        assert self.sil.run_until(lambda: c.prearm_check().ok, timeout_s=15)

    def close(self) -> None:
        self.server.close()


@pytest.fixture
def closing():
    things: list = []
    yield things.append
    for thing in reversed(things):
        thing.close()


def meet(vehicle: Vehicle, *stations: Station) -> None:
    """Each station says hello and hears the vehicle's heartbeat (its pymavlink then speaks MAVLink 2). The vehicle
    forwards each station's hello to the other links, as PX4 forwards heartbeats (MAV_HB_FORW_EN), and a pymavlink
    hello is MAVLink 1: a station the vehicle sends to first hears the vehicle before any such hello, so that its
    pymavlink picks MAVLink 2 from the first packet it hears, as it would from PX4."""
    vehicle.sil.step()
    for s in stations:
        s.drain()
    for s in stations:
        s.hello()
    vehicle.pump(stations, lambda: all(any(m.get_type() == "HEARTBEAT" for m in s.seen) for s in stations),
                 sim_s=3.0)
    for s in stations:
        assert s.conn.WIRE_PROTOCOL_VERSION == "2.0"
        s.take()


def give_key(vehicle: Vehicle, station: Station, key: bytes = KEY) -> None:
    """What a pymavlink ground station does: sign its own traffic with the key, then send it in SETUP_SIGNING."""
    station.conn.setup_signing(key, sign_outgoing=True, link_id=7)
    station.conn.mav.setup_signing_send(1, 1, list(key), station.conn.mav.signing.timestamp)


def test_a_signed_station_sets_the_key_and_flies_while_an_unsigned_one_is_ignored(tmp_path, closing):
    # Link 0 (the secure link: the first) listens; both stations write to it and hear everything on it.
    # Link 1 sends to a third station, as PX4 SITL sends to QGroundControl.
    third = Station("udpin:127.0.0.1:0", system=250)
    closing(third)
    vehicle = Vehicle(["udpin:127.0.0.1:0", f"udpout:127.0.0.1:{third.port}"], tmp_path)
    closing(vehicle)
    gcs = Station(f"udpout:127.0.0.1:{vehicle.port(0)}")
    intruder = Station(f"udpout:127.0.0.1:{vehicle.port(0)}", system=254)
    closing(gcs)
    closing(intruder)
    stations = (gcs, intruder, third)
    meet(vehicle, *stations)
    vehicle.ready()
    signing = vehicle.server.signing
    c = vehicle.sil.vehicle.commander

    # SETUP_SIGNING on link 1 is ignored, as PX4 ignores it off its secure link, and a STATUSTEXT says so.
    third.conn.mav.setup_signing_send(1, 1, list(OTHER_KEY), 1)
    vehicle.pump(stations, lambda: any("SETUP_SIGNING ignored" in t for t in gcs.texts()), sim_s=1.0)
    assert not signing.active and not (tmp_path / FILE_NAME).exists()
    assert any("only udpin:127.0.0.1:0 takes" in t for t in third.texts())

    # The key on the secure link: signing on, said in a signed STATUSTEXT the station can check.
    for s in stations:
        s.take()
    give_key(vehicle, gcs)
    vehicle.pump(stations, lambda: any("MAVLink signing on" in t for t in gcs.texts()), sim_s=1.0)
    assert signing.active and signing.key == KEY
    on = next(m for m in gcs.seen if m.get_type() == "STATUSTEXT" and "signing on" in m.text)
    assert on.get_signed() and on._link_id == 0
    path = tmp_path / FILE_NAME
    assert read_key_file(path)[0] == KEY
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600

    # The unsigned station on the same link: its arm command gets no COMMAND_ACK and changes nothing.
    for s in stations:
        s.take()
    intruder.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    intruder.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4.0, 6.0)  # PX4 AUTO.RTL
    vehicle.pump(stations, lambda: any("refused" in t for t in gcs.texts()), sim_s=2.0)
    vehicle.sil.run_for(1.2)  # time for any answer to arrive, and a heartbeat or two
    for s in stations:
        s.drain()
    assert intruder.acks(M.MAV_CMD_COMPONENT_ARM_DISARM) == [] and intruder.acks(M.MAV_CMD_DO_SET_MODE) == []
    assert not c.armed and c.mode.name.name == "HOLD"
    assert vehicle.server.endpoint.refused >= 2 and signing.refused[0] >= 2
    heard = [m for m in intruder.seen if m.get_type() == "HEARTBEAT"]
    assert heard and all(signed_flag(m) for m in heard)  # it hears us, signed, but cannot speak

    # SETUP_SIGNING signed with the right key, but on link 1: still ignored; the key stays.
    third.conn.setup_signing(KEY, sign_outgoing=True, link_id=9)
    third.conn.mav.setup_signing_send(1, 1, list(OTHER_KEY), third.conn.mav.signing.timestamp)
    vehicle.pump(stations, lambda: any("SETUP_SIGNING ignored" in t for t in gcs.texts()), sim_s=1.0)
    assert signing.key == KEY

    # The signed station flies: take-off, arm, climb, every packet it gets signed (its pymavlink, which refuses
    # anything unsigned, refused nothing after the key was in).
    gcs.take()
    gcs.refused.clear()
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, vehicle.sil.origin[2] + 2.0)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    vehicle.pump([gcs, intruder, third], lambda: bool(gcs.acks(M.MAV_CMD_COMPONENT_ARM_DISARM)), sim_s=2.0)
    assert gcs.acks(M.MAV_CMD_NAV_TAKEOFF)[0].result == M.MAV_RESULT_ACCEPTED
    assert gcs.acks(M.MAV_CMD_COMPONENT_ARM_DISARM)[0].result == M.MAV_RESULT_ACCEPTED and c.armed

    def climbed():
        return any(m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 1500 for m in gcs.seen)

    vehicle.pump([gcs, intruder, third], climbed, sim_s=15.0)
    flown = gcs.take()
    kinds = {m.get_type() for m in flown}
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "COMMAND_ACK"} <= kinds
    assert all(m.get_signed() for m in flown) and gcs.refused == []
    assert {m._link_id for m in flown} == {0}
    assert all(signed_flag(m) for m in third.take() if m.get_type() == "HEARTBEAT")  # link 1 is signed too
    stamps = [signature_timestamp(m) for m in flown]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # one stream, strictly increasing

    # PX4's armed guard: no key change in flight, even signed with the key.
    gcs.conn.mav.setup_signing_send(1, 1, list(ZERO_KEY), 0)
    vehicle.pump([gcs], lambda: any("disarm first" in t for t in gcs.texts()), sim_s=1.0)
    assert signing.active and path.exists()


def test_the_zero_key_turns_signing_off_and_deletes_the_key(tmp_path, closing):
    vehicle = Vehicle(["udpin:127.0.0.1:0"], tmp_path)
    closing(vehicle)
    gcs, other = Station(f"udpout:127.0.0.1:{vehicle.port(0)}"), Station(f"udpout:127.0.0.1:{vehicle.port(0)}", 254)
    closing(gcs)
    closing(other)
    meet(vehicle, gcs, other)
    give_key(vehicle, gcs)
    vehicle.pump([gcs, other], lambda: vehicle.server.signing.active and bool(gcs.texts()), sim_s=1.0)
    assert (tmp_path / FILE_NAME).exists()

    # An unsigned zero key is just refused (PX4: disabling takes a message signed with the current key).
    other.conn.mav.setup_signing_send(1, 1, list(ZERO_KEY), 0)
    vehicle.sil.run_for(0.2)
    assert vehicle.server.signing.active and (tmp_path / FILE_NAME).exists()

    gcs.take()
    gcs.conn.mav.setup_signing_send(1, 1, list(ZERO_KEY), 0)  # signed with the key
    vehicle.pump([gcs, other], lambda: any("signing off" in t for t in gcs.texts()), sim_s=1.0)
    off = next(m for m in gcs.seen if m.get_type() == "STATUSTEXT" and "signing off" in m.text)
    assert off.get_signed()  # the confirmation is still signed: the station can trust it
    assert not vehicle.server.signing.active and not (tmp_path / FILE_NAME).exists()

    # From now on all is unsigned, and the station without the key is obeyed again.
    other.take()
    other.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    vehicle.pump([gcs, other], lambda: bool(other.acks(M.MAV_CMD_REQUEST_MESSAGE)), sim_s=1.0)
    assert other.acks(M.MAV_CMD_REQUEST_MESSAGE)[0].result == M.MAV_RESULT_ACCEPTED
    assert not any(signed_flag(m) for m in other.take() if m.get_type() == "HEARTBEAT")


def test_a_restart_keeps_signing_on_and_its_timestamps_go_on_increasing(tmp_path, closing):
    # The vehicle's clock is an hour behind and stands still (a Pi without a real-time clock): only the stored
    # timestamp can keep the second run's signatures after the first's.
    frozen = time.time() - 3600.0
    gcs = Station("udpin:127.0.0.1:0")  # the vehicle sends to it, from a new port after the restart
    closing(gcs)
    urls = [f"udpout:127.0.0.1:{gcs.port}"]
    first = Vehicle(urls, tmp_path, unix_time_s=lambda: frozen)
    meet(first, gcs)
    give_key(first, gcs)
    first.pump([gcs], lambda: any("MAVLink signing on" in t for t in gcs.texts()), sim_s=1.0)
    for _ in range(round(2.0 * first.sil.loop_hz)):  # two seconds of signed traffic
        first.sil.step()
        gcs.drain()
    before = [m for m in gcs.take() if m.get_signed()]
    assert before and gcs.refused == []
    last = max(signature_timestamp(m) for m in before)
    stored_while_running = read_key_file(tmp_path / FILE_NAME)[1]
    assert stored_while_running < last  # not written on every packet
    first.close()
    assert read_key_file(tmp_path / FILE_NAME)[1] >= last  # but at close

    second = Vehicle(urls, tmp_path, unix_time_s=lambda: frozen)
    closing(second)
    assert second.server.signing.active  # the stored key turns it on, with no SETUP_SIGNING
    gcs.hello()  # signed: the station still has the key
    second.pump([gcs], lambda: any(m.get_type() == "HEARTBEAT" for m in gcs.seen), sim_s=2.0)
    gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    second.pump([gcs], lambda: bool(gcs.acks(M.MAV_CMD_REQUEST_MESSAGE)), sim_s=1.0)
    after = gcs.take()
    assert after and all(m.get_signed() for m in after)
    assert gcs.refused == []  # its pymavlink took none of ours for a replay
    assert min(signature_timestamp(m) for m in after) > last
    assert any("key from" in text for _, text in second.said)


def test_a_corrupt_key_file_boots_unsigned_and_says_so_loudly(tmp_path, closing):
    path = tmp_path / FILE_NAME
    path.write_text('{"format": "pyquad-mavlink-signing-key/1", "secret_key": "12ab", "timestamp": 5}\n')
    vehicle = Vehicle(["udpin:127.0.0.1:0"], tmp_path)
    closing(vehicle)
    gcs = Station(f"udpout:127.0.0.1:{vehicle.port(0)}")
    closing(gcs)
    vehicle.sil.step()  # the first poll says it, once everyone listens
    assert not vehicle.server.signing.active
    warning = [(sev, text) for sev, text in vehicle.said if "signing OFF" in text]
    assert warning and warning[0][0] == SEVERITY_CRITICAL and "corrupt" in warning[0][1] and str(path) in warning[0][1]
    meet(vehicle, gcs)
    gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    vehicle.pump([gcs], lambda: bool(gcs.acks(M.MAV_CMD_REQUEST_MESSAGE)), sim_s=1.0)
    assert not any(signed_flag(m) for m in gcs.take())
    assert "12ab" in path.read_text()  # left for the operator to look at


# --- the core, in memory ----------------------------------------------------------------------------------------

class LinkTransport:
    """Packets in memory, by link, as ``Transport`` routes them."""

    def __init__(self, n: int) -> None:
        self.inbox: list[tuple[int, bytes]] = []
        self.sent: dict[int, list[bytes]] = {i: [] for i in range(n)}

    def receive(self):
        chunks, self.inbox = self.inbox, []
        return chunks

    def send(self, packets, links=None) -> None:
        for i, out in self.sent.items():
            if links is None or i in links:
                out.extend(packets)

    def close(self) -> None:
        pass


class Core:
    def __init__(self, urls, state_dir=None, unix_time_s=lambda: 1_700_000_000.0) -> None:
        self.sil = Sil(seed=0)
        self.transport = LinkTransport(len(urls))
        self.server = MavlinkServer(self.sil.bus, self.sil.commands, self.sil.params, self.sil.origin, urls=urls,
                                    transport=self.transport, state_dir=state_dir, unix_time_s=unix_time_s,
                                    raise_errors=True)
        self.sil.services.append(self.server.poll)
        self.gcs = BytesGcs()

    def sign(self, key: bytes = KEY, link_id: int = 3) -> None:
        for mav in (self.gcs.mav, self.gcs._parser):
            mav.signing.secret_key, mav.signing.link_id = key, link_id
            mav.signing.timestamp = signing_time(1_700_000_000.0)
        self.gcs.mav.signing.sign_outgoing = True

    def send(self, msg, link: int = 0) -> bytes:
        packet = self.gcs.encode(msg)
        self.transport.inbox.append((link, packet))
        self.sil.step()
        return packet

    def out(self, link: int) -> list[bytes]:
        packets, self.transport.sent[link] = self.transport.sent[link], []
        return packets


def setup_signing(key: bytes, timestamp: int = 1):
    return M.MAVLink_setup_signing_message(1, 1, list(key), timestamp)


def long(command: int, *params: float):
    p = [*params, *[0.0] * (7 - len(params))]
    return M.MAVLink_command_long_message(1, 1, command, 0, *p)


def test_a_link_marked_signing_off_stays_unsigned_both_ways():
    core = Core(["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14560?signing=off"])
    core.sil.step()
    core.sign()
    core.send(setup_signing(KEY))
    assert core.server.signing.active and core.server.signing.signed_links == (0,)
    core.out(0), core.out(1)
    core.sil.run_for(1.0)
    signed, plain = core.out(0), core.out(1)
    assert signed and plain and all(p[2] & M.MAVLINK_IFLAG_SIGNED for p in signed)
    assert not any(p[2] & M.MAVLINK_IFLAG_SIGNED for p in plain)
    assert len(signed) == len(plain)  # the same messages, one copy each

    unsigned = BytesGcs(system=254)
    core.transport.inbox.append((1, unsigned.encode(long(M.MAV_CMD_REQUEST_MESSAGE, 148.0))))
    core.sil.step()
    acks = of_type(unsigned.decode(core.out(1)), "COMMAND_ACK")
    assert acks and acks[0].result == M.MAV_RESULT_ACCEPTED  # obeyed on the radio link
    core.transport.inbox.append((0, unsigned.encode(long(M.MAV_CMD_REQUEST_MESSAGE, 148.0))))
    core.sil.step()
    assert of_type(unsigned.decode(core.out(1)), "COMMAND_ACK") == []  # refused on the signed one
    assert core.server.endpoint.refused == 1


def test_only_pxfours_allow_list_passes_unsigned_once_signing_is_on():
    core = Core(["udpout:127.0.0.1:14550"])
    core.sil.step()
    core.sign()
    core.send(setup_signing(KEY))
    plain = BytesGcs(system=51, component=68)
    ep = core.server.endpoint
    allowed = [M.MAVLink_radio_status_message(200, 190, 50, 40, 30, 0, 0),
               M.MAVLink_adsb_vehicle_message(0xABCDEF, 0, 0, 0, 0, 0, 0, 0, b"TEST", 0, 1, 0, 0),
               M.MAVLink_collision_message(0, 1, 0, 0, 10.0, 100.0, 20.0)]
    for msg in allowed:
        core.transport.inbox.append((0, plain.encode(msg)))
    core.transport.inbox.append((0, plain.encode(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))))
    core.sil.step()
    assert all(ep.received[name] == 1 for name in ("RADIO_STATUS", "ADSB_VEHICLE", "COLLISION"))
    assert ep.received["HEARTBEAT"] == 0 and ep.refused == 1


def test_a_signed_packet_cannot_be_replayed_on_another_link():
    core = Core(["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14560"])
    core.sil.step()
    core.sign()
    core.send(setup_signing(KEY))
    packet = core.send(long(M.MAV_CMD_REQUEST_MESSAGE, 148.0))
    assert core.server.endpoint.refused == 0
    core.transport.inbox.append((1, packet))  # recorded on link 0, played back on link 1
    core.sil.step()
    assert core.server.endpoint.refused == 1  # one table of streams for every link


def test_wrongly_signed_and_unsigned_setup_signing_cannot_change_the_key(tmp_path):
    core = Core(["udpout:127.0.0.1:14550"], tmp_path)
    core.sil.step()
    core.sign()
    core.send(setup_signing(KEY))
    core.sign(OTHER_KEY, link_id=4)  # someone with another key
    core.send(setup_signing(OTHER_KEY))
    plain = BytesGcs(system=99)
    core.transport.inbox.append((0, plain.encode(setup_signing(ZERO_KEY, 0))))
    core.sil.step()
    assert core.server.signing.key == KEY and read_key_file(tmp_path / FILE_NAME)[0] == KEY
    assert core.server.endpoint.refused == 2


def test_the_timestamp_is_written_every_few_seconds_of_signing_time_not_every_packet(tmp_path, monkeypatch):
    clock = [1_700_000_000.0]
    writes: list[int] = []
    real = signing_mod.write_key_file

    def counted(path, key, timestamp):
        writes.append(timestamp)
        real(path, key, timestamp)

    monkeypatch.setattr(signing_mod, "write_key_file", counted)
    core = Core(["udpout:127.0.0.1:14550"], tmp_path, unix_time_s=lambda: clock[0])
    core.sil.step()
    core.sign()
    core.send(setup_signing(KEY))
    assert len(writes) == 1
    for _ in range(4):  # four seconds: no write
        clock[0] += 1.0
        core.sil.run_for(1.0)
    assert len(writes) == 1
    clock[0] += 1.5
    core.sil.step()
    assert len(writes) == 2 and writes[1] >= writes[0] + SAVE_STEP
    core.server.close()
    assert read_key_file(tmp_path / FILE_NAME)[1] == core.server.signing.timestamp


def test_a_stored_key_starts_past_the_stored_timestamp_even_with_no_clock(tmp_path):
    path = tmp_path / FILE_NAME
    stored = 300 * UNITS_PER_S * 86400
    signing_mod.write_key_file(path, KEY, stored)
    core = Core(["udpout:127.0.0.1:14550"], tmp_path, unix_time_s=lambda: 0.0)  # a clock at 1970: no clock
    assert core.server.signing.active and core.server.signing.timestamp >= stored + SAVE_STEP
    core.sil.step()
    first = core.gcs.decode(core.out(0))[0]
    assert signature_timestamp(first) > stored
    doc = json.loads(path.read_text())
    assert doc["format"] == "pyquad-mavlink-signing-key/1" and bytes.fromhex(doc["secret_key"]) == KEY


def test_without_a_state_dir_the_key_lives_in_memory_and_says_so():
    core = Core(["udpout:127.0.0.1:14550"])
    core.sil.step()
    core.sign()
    core.send(setup_signing(KEY))
    texts = statustexts(of_type(core.gcs.decode(core.out(0)), "STATUSTEXT"))
    assert any("memory only" in t for t in texts)


# --- options ------------------------------------------------------------------------------------------------------

def test_link_options_mark_the_setup_link_and_the_unsigned_ones():
    assert signing_links(["udpin:0.0.0.0:14550", "/dev/ttyAMA0,57600?signing=off"]) == (None, frozenset({1}))
    assert signing_links(["udpout:a:1", "udpout:b:2?signing=setup"]) == (1, frozenset())
    with pytest.raises(ValueError, match="only one"):
        signing_links(["udpout:a:1?signing=setup", "udpout:b:2?signing=setup"])
    assert mark_signing_setup(["udpout:a:1", "udpout:b:2"], "udpout:b:2") == ("udpout:a:1", "udpout:b:2?signing=setup")
    with pytest.raises(ValueError, match="not one of the MAVLink links"):
        mark_signing_setup(["udpout:a:1"], "udpout:c:3")
    with pytest.raises(ValueError, match="must be signed"):
        mark_signing_setup(["udpout:a:1?signing=off"], "udpout:a:1")


@pytest.fixture
def opened(monkeypatch):
    urls: list[list[str]] = []

    class Recording:
        def __init__(self, given):
            urls.append(list(given))

        def receive(self):
            return []

        def send(self, packets, links=None):
            pass

        def close(self):
            pass

    monkeypatch.setattr("autopilot.mavlink.server.Transport", Recording)
    return urls


def test_the_cli_passes_the_setup_link_and_the_unsigned_links_to_the_server(opened, tmp_path):
    base = ["sil", "--speed", "max", "--duration", "0.1", "--quiet", "--state-dir", str(tmp_path)]
    assert cli.main([*base, "--mavlink", "udpin:127.0.0.1:14551", "--mavlink", "/dev/ttyAMA0,57600?signing=off",
                     "--signing-setup-link", "udpin:127.0.0.1:14551"]) == 0
    assert opened == [["udpin:127.0.0.1:14551?signing=setup", "/dev/ttyAMA0,57600?signing=off"]]
    assert cli.main([*base, "--signing-setup-link", "udpout:127.0.0.1:14540"]) == 0  # one of PX4 SITL's links
    assert opened[-1] == ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540?signing=setup", "udpin:127.0.0.1:14280"]


@pytest.mark.parametrize("extra, says", [
    (["--signing-setup-link", "udpin:0.0.0.0:14999"], "not one of the MAVLink links"),
    (["--mavlink", "udpin:0.0.0.0:1?signing=off", "--signing-setup-link", "udpin:0.0.0.0:1"], "must be signed"),
    (["--mavlink", "udpin:0.0.0.0:1?signing=maybe"], "?signing=setup or ?signing=off"),
    (["--no-mavlink", "--signing-setup-link", "udpin:0.0.0.0:1"], "not one of the MAVLink links (none)"),
])
def test_a_setup_link_that_is_not_a_signed_link_is_a_usage_error(extra, says, opened, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["sil", "--speed", "max", "--duration", "0.1", "--state-dir", str(tmp_path), *extra])
    assert e.value.code == 2 and says in capsys.readouterr().err
    assert opened == []  # refused before anything was built
