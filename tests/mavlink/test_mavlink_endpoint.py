"""The core alone, fed bytes: decoding, routing by type and target, per-link parsing, encoding."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.endpoint import Endpoint
from tests.mavlink.helpers import BytesGcs


class Recorder:
    def __init__(self, *handles: str) -> None:
        self.handles = handles
        self.got: list = []
        self.ticks: list[float] = []

    def handle(self, msg, now_s: float) -> None:
        self.got.append((msg.get_type(), now_s))

    def tick(self, now_s: float) -> None:
        self.ticks.append(now_s)


def param_set(target_system: int, target_component: int) -> mavlink.MAVLink_param_set_message:
    return mavlink.MAVLink_param_set_message(target_system, target_component, b"MC_ROLL_P", 1.0,
                                             mavlink.MAV_PARAM_TYPE_REAL32)


def heartbeat(kind: int = mavlink.MAV_TYPE_GCS) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(kind, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_messages_go_to_the_services_that_handle_their_type():
    ep, gcs = Endpoint(), BytesGcs()
    params, beats = ep.add(Recorder("PARAM_SET")), ep.add(Recorder("HEARTBEAT"))
    ep.receive(gcs.encode(param_set(1, 1)) + gcs.encode(heartbeat()), now_s=2.5)
    assert params.got == [("PARAM_SET", 2.5)]
    assert beats.got == [("HEARTBEAT", 2.5)]
    ep.tick(3.0)
    assert params.ticks == beats.ticks == [3.0]


def test_messages_for_another_system_or_component_are_ignored_broadcast_is_not():
    ep, gcs = Endpoint(), BytesGcs()
    rec = ep.add(Recorder("PARAM_SET", "MANUAL_CONTROL"))
    for target in ((2, 1), (1, 2), (2, 0)):
        ep.receive(gcs.encode(param_set(*target)), 0.0)
    assert rec.got == [] and ep.ignored == 3
    for target in ((1, 1), (0, 0), (1, 0)):
        ep.receive(gcs.encode(param_set(*target)), 0.0)
    assert len(rec.got) == 3
    # MANUAL_CONTROL names its target system in a field called "target".
    ep.receive(gcs.encode(mavlink.MAVLink_manual_control_message(7, 0, 0, 500, 0, 0)), 0.0)
    ep.receive(gcs.encode(mavlink.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0)), 0.0)
    assert [g[0] for g in rec.got].count("MANUAL_CONTROL") == 1 and ep.ignored == 4


def test_garbage_and_corrupt_packets_are_counted_and_do_not_hide_the_next_good_packet():
    ep, gcs = Endpoint(), BytesGcs()
    rec = ep.add(Recorder("HEARTBEAT"))
    ep.receive(bytes(range(0x10, 0x60)), 0.0)  # noise without a start byte
    good = gcs.encode(heartbeat())
    corrupt = bytearray(gcs.encode(heartbeat()))
    corrupt[-1] ^= 0xFF  # CRC no longer matches
    ep.receive(bytes(corrupt), 0.0)
    ep.receive(good, 0.0)
    assert ep.bad >= 1
    assert rec.got == [("HEARTBEAT", 0.0)]


def test_each_link_has_its_own_parser_so_split_packets_do_not_mix():
    ep, gcs = Endpoint(), BytesGcs()
    rec = ep.add(Recorder("HEARTBEAT", "PARAM_SET"))
    a, b = gcs.encode(heartbeat()), gcs.encode(param_set(1, 1))
    ep.receive(a[:7], 0.0, link="tcp")
    ep.receive(b, 0.0, link="udp")  # a whole packet on another link in between
    ep.receive(a[7:], 0.0, link="tcp")
    assert [g[0] for g in rec.got] == ["PARAM_SET", "HEARTBEAT"]
    assert ep.bad == 0


def test_sent_messages_carry_our_ids_and_a_running_sequence():
    ep, gcs = Endpoint(), BytesGcs()
    for _ in range(3):
        ep.send(heartbeat(mavlink.MAV_TYPE_QUADROTOR))
    packets = ep.drain()
    assert len(packets) == 3 and ep.drain() == []
    msgs = gcs.decode(packets)
    assert [(m.get_srcSystem(), m.get_srcComponent()) for m in msgs] == [(1, mavlink.MAV_COMP_ID_AUTOPILOT1)] * 3
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    assert all(p[0] == 0xFD for p in packets)  # MAVLink 2


class Broken(Recorder):
    def handle(self, msg, now_s: float) -> None:
        raise RuntimeError("boom")


def test_a_failing_service_is_recorded_and_the_others_still_run_unless_errors_are_raised():
    gcs = BytesGcs()
    ep = Endpoint()
    ep.add(Broken("HEARTBEAT"))
    after = ep.add(Recorder("HEARTBEAT"))
    ep.receive(gcs.encode(heartbeat()), 0.0)
    assert after.got == [("HEARTBEAT", 0.0)] and list(ep.errors) == ["RuntimeError: boom"]
    strict = Endpoint(raise_errors=True)
    strict.add(Broken("HEARTBEAT"))
    with pytest.raises(RuntimeError):
        strict.receive(gcs.encode(heartbeat()), 0.0)


def test_a_service_that_needs_no_tick_still_gets_its_messages_but_is_not_ticked():
    class MessagesOnly(Recorder):
        needs_tick = False

    ep, gcs = Endpoint(), BytesGcs()
    quiet, ticked = ep.add(MessagesOnly("HEARTBEAT")), ep.add(Recorder("HEARTBEAT"))
    ep.receive(gcs.encode(heartbeat()), now_s=1.0)
    ep.tick(1.0)
    assert quiet.got == ticked.got == [("HEARTBEAT", 1.0)]
    assert quiet.ticks == [] and ticked.ticks == [1.0]


def test_a_tick_that_raises_is_counted_and_the_others_still_run():
    class Broken(Recorder):
        def tick(self, now_s: float) -> None:
            raise RuntimeError("boom")

    ep = Endpoint()
    ep.add(Broken())
    after = ep.add(Recorder())
    ep.tick(2.0)
    assert list(ep.errors) == ["RuntimeError: boom"] and after.ticks == [2.0]
    strict = Endpoint(raise_errors=True)
    strict.add(Broken())
    with pytest.raises(RuntimeError, match="boom"):
        strict.tick(2.0)
