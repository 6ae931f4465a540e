"""SCALED_IMU and RAW_IMU on request: a pymavlink ground station over UDP on 127.0.0.1 asks with
MAV_CMD_SET_MESSAGE_INTERVAL (and REQUEST_MESSAGE), gets them at the asked rate in simulated time, in the spec's
units (mG, mrad/s, mGauss, centi-degrees), and none before it asks."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import GRAVITY_M_S2
from autopilot.core.topics import T_IMU
from tests.mavlink.helpers import UdpStation

M = mavlink


@pytest.fixture
def station():
    s = UdpStation()
    c = s.sil.vehicle.commander
    assert s.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    s.heard()
    yield s
    s.close()


def _ack(station, command: int, sim_s: float = 1.0):
    return station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "COMMAND_ACK"
                                           and m.command == command), None), sim_s)


def _collect(station, kind: str, sim_s: float) -> list:
    got = []
    deadline_ticks = round(sim_s * station.sil.loop_hz)
    for _ in range(deadline_ticks):
        station.sil.step()
        got.extend(m for m in station.drain() if m.get_type() == kind)
    return got


@pytest.mark.parametrize("kind,msg_id", [("SCALED_IMU", M.MAVLINK_MSG_ID_SCALED_IMU),
                                         ("RAW_IMU", M.MAVLINK_MSG_ID_RAW_IMU)])
def test_an_imu_message_streams_at_the_interval_asked_and_not_before(station, kind, msg_id):
    assert _collect(station, kind, 2.0) == []  # not streamed unasked (PX4's GCS link)
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 20_000, 0, 0, 0, 0, 0)
    assert _ack(station, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    got = _collect(station, kind, 4.0)
    assert 190 <= len(got) <= 210  # 50 Hz for 4 s of simulated time
    last = got[-1]
    # At rest, level: about -1 g on z, rates near 0, the field of Zurich (~0.2 G north, ~0.43 G down).
    assert last.zacc == pytest.approx(-1000, abs=30) and abs(last.xacc) < 30 and abs(last.yacc) < 30
    assert max(abs(last.xgyro), abs(last.ygyro), abs(last.zgyro)) < 60
    assert 150 < math.hypot(last.xmag, last.ymag) < 300 and 350 < last.zmag < 500
    imu = station.sil.bus.latest(T_IMU)
    if kind == "RAW_IMU":
        assert last.time_usec == pytest.approx(1e6 * imu.timestamp_s, abs=25_000) and last.id == 0
    else:
        assert last.time_boot_ms == pytest.approx(1000 * imu.timestamp_s, abs=25)
    assert last.zacc == pytest.approx(1000 * imu.accel_z / GRAVITY_M_S2, abs=30)
    assert last.temperature != 0  # the IMU has a temperature (0 would mean none)
    # Off again: interval -1.
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, -1, 0, 0, 0, 0, 0)
    assert _ack(station, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    station.sil.run_for(0.1)
    station.drain()
    assert _collect(station, kind, 1.0) == []


def test_scaled_imu_removes_the_gyro_bias_raw_imu_does_not(station):
    station.sil.run_for(2.0)
    est = station.sil.vehicle.gyro_cal.bias
    for msg_id in (M.MAVLINK_MSG_ID_SCALED_IMU, M.MAVLINK_MSG_ID_RAW_IMU):
        station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0)
        assert _ack(station, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    station.sil.run_for(0.1)
    station.drain()
    scaled = [m for m in station.seen if m.get_type() == "SCALED_IMU"][-1]
    raw = [m for m in station.seen if m.get_type() == "RAW_IMU"][-1]
    # The legacy-grade gyro's turn-on bias is a few mrad/s per axis: the difference between the two is it.
    diffs = (raw.xgyro - scaled.xgyro, raw.ygyro - scaled.ygyro, raw.zgyro - scaled.zgyro)
    assert max(abs(1000 * b) for b in est) > 3
    for d, b in zip(diffs, est, strict=True):
        assert d == pytest.approx(1000 * b, abs=8)  # the two were sampled up to a few ms apart (noise)
