"""How long a paced SIL may batch its ticks as far as the MAVLink server is concerned (``burst_limit_s``): half its
fastest stream's period, following SET_MESSAGE_INTERVAL, so a batch never puts two messages of one stream in one
burst. Through the core in bytes on lockstep SIL (no time), and wired by ``assemble`` as ``autopilot sil`` is."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as M

from autopilot.runtime.assemble import assemble
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import make_rig, of_type
from tests.processes import free_udp_port

ATT, QUAT = M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION


def _interval(rig, msg_id: int, interval_us: float) -> None:
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                                                     0, 0, 0, 0, 0))
    acks = [a for a in of_type(answer, "COMMAND_ACK") if a.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED]


def test_half_the_fastest_stream_and_it_follows_set_message_interval():
    rig = make_rig()
    limit = rig.server.burst_limit_s
    # PX4's ground-station streams: ATTITUDE and ATTITUDE_QUATERNION at 15 Hz are the fastest.
    assert limit() == pytest.approx(0.5 / 15.0)
    _interval(rig, ATT, 20_000)  # 50 Hz
    assert limit() == pytest.approx(0.010)
    _interval(rig, ATT, -1)  # stopped: the quaternion's 15 Hz is the fastest again
    assert limit() == pytest.approx(0.5 / 15.0)
    _interval(rig, M.MAVLINK_MSG_ID_HIGHRES_IMU, 4_000)  # every tick
    assert limit() == pytest.approx(0.002)
    _interval(rig, M.MAVLINK_MSG_ID_HIGHRES_IMU, 0)  # back to its default: on request only
    _interval(rig, ATT, 0)
    assert limit() == pytest.approx(0.5 / 15.0)


def test_a_server_that_streams_nothing_sets_no_limit():
    rig = make_rig()
    for msg_id, stream in rig.server.telemetry.streams.items():
        if stream.period_s > 0:
            _interval(rig, msg_id, -1)
    assert rig.server.burst_limit_s() == math.inf


def test_assemble_gives_a_sil_the_servers_limit(tmp_path):
    sil = Sil(seed=0)
    parts = assemble(sil, urls=[f"udpout:127.0.0.1:{free_udp_port()}"], origin=sil.origin, state_dir=tmp_path)
    try:
        assert parts.server is not None
        assert sil.burst_limits == [parts.server.burst_limit_s]
        assert [limit() for limit in sil.burst_limits] == [pytest.approx(0.5 / 15.0)]
    finally:
        parts.close()
