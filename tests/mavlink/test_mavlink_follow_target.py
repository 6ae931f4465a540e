"""PX4's Follow Target over UDP loopback: a pymavlink ground station switches to AUTO.FOLLOW_TARGET (custom mode
4.8) with SET_MODE, sets FLW_TGT_* with PARAM_SET and streams FOLLOW_TARGET; lockstep SIL flies it.

Every wait is bounded by simulated time (steps) and wall time (``UdpStation.pump``).
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.mavlink import identity
from tests.mavlink.helpers import UdpStation

M = mavlink
FOLLOW = identity.Px4Mode(identity.MAIN_AUTO, identity.SUB_AUTO_FOLLOW_TARGET).custom_mode
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
INT32_MIN = -(2**31)


@pytest.fixture(scope="module")
def station():
    s = UdpStation()
    yield s
    s.close()


def ack_for(command: int):
    def until(msgs):
        return next((m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command), None)
    return until


def texts_until(part: str):
    def until(msgs):
        return next((m.text for m in msgs if m.get_type() == "STATUSTEXT" and part in m.text), None)
    return until


def drained(station) -> None:
    """Read what piled up while the SIL ran without the station reading (a full socket drops what comes next)."""
    while station.drain():
        pass


def send_target(station, caps: int, lat_deg: float, lon_deg: float, alt_m: float, vel=(0.0, 0.0, 0.0)) -> None:
    lat = INT32_MIN if math.isnan(lat_deg) else round(lat_deg * 1e7)
    lon = INT32_MIN if math.isnan(lon_deg) else round(lon_deg * 1e7)
    station.gcs.mav.follow_target_send(round(station.sil.now_s * 1000), caps, lat, lon, alt_m, list(vel),
                                       [0.0] * 3, [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0)


def test_follow_target_is_refused_with_a_reason_without_a_position(station):
    sil = station.sil
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 20.0), c.prearm_check().reason
    # Motion capture (PX4's external vision) off: the estimator loses the horizontal position.
    sil.params.set("SYS_FAILURE_EN", 1)
    assert sil.failures.inject(M.FAILURE_UNIT_SENSOR_VIO, M.FAILURE_TYPE_OFF, 0).ok
    assert sil.run_until(lambda: not sil.vehicle.local_position.xy_valid, 10.0)
    drained(station)
    station.pump(lambda msgs: any(m.get_type() == "HEARTBEAT" for m in msgs), sim_s=1.5)  # the station knows us
    station.gcs.mav.set_mode_send(1, CUSTOM, FOLLOW)
    ack = station.pump(ack_for(M.MAV_CMD_DO_SET_MODE), sim_s=0.5)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "FOLLOW_TARGET: no valid position estimate" in " ".join(
        m.text for m in station.seen if m.get_type() == "STATUSTEXT")
    assert c.mode.name is FlightMode.HOLD
    assert sil.failures.inject(M.FAILURE_UNIT_SENSOR_VIO, M.FAILURE_TYPE_OK, 0).ok
    assert sil.run_until(lambda: sil.vehicle.local_position.xy_valid and c.prearm_check().ok, 20.0)


def test_flw_tgt_parameters_are_set_over_the_wire(station):
    station.gcs.mav.param_set_send(1, 1, b"FLW_TGT_DST", 6.0, M.MAV_PARAM_TYPE_REAL32)
    value = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "PARAM_VALUE"
                                            and m.param_id == "FLW_TGT_DST"), None), sim_s=1.0)
    assert value.param_value == pytest.approx(6.0)
    station.gcs.mav.param_set_send(1, 1, b"FLW_TGT_HT", 3.0, M.MAV_PARAM_TYPE_REAL32)  # below PX4's 8 m minimum
    value = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "PARAM_VALUE"
                                            and m.param_id == "FLW_TGT_HT"), None), sim_s=1.0)
    assert value.param_value == pytest.approx(8.0)  # refused: the old value
    assert station.sil.params["FLW_TGT_HT"] == 8.0


def test_set_mode_follow_target_and_a_streamed_target_is_followed_from_behind(station):
    sil = station.sil
    c, cmd = sil.vehicle.commander, sil.vehicle.commands
    assert sil.run_until(lambda: c.prearm_check().ok, 20.0), c.prearm_check().reason
    assert cmd.arm().ok and cmd.takeoff(8.0).ok
    assert sil.run_until(lambda: c.mode.name is FlightMode.HOLD, 30.0)
    origin = sil.origin
    pos = sil.vehicle.local_position
    x0, y0, t0 = pos.x_m + 15.0, pos.y_m, sil.now_s  # the target starts 15 m north, then drives east at 2 m/s

    def target_at(t):
        return x0, y0 + 2.0 * (t - t0)

    from autopilot.core.frames import GeoOrigin
    geo = GeoOrigin(*origin)
    sent = [-math.inf]

    def stream(msgs):
        now = sil.now_s
        if now - sent[0] >= 0.5:  # 2 Hz, position and velocity
            sent[0] = now
            lat, lon, alt = geo.to_global(*target_at(now), 0.0)
            send_target(station, 3, lat, lon, alt, (0.0, 2.0, 0.0))
        return sil.now_s - t0 > 30.0

    drained(station)
    send_target(station, 3, *geo.to_global(*target_at(sil.now_s), 0.0), (0.0, 2.0, 0.0))
    station.gcs.mav.set_mode_send(1, CUSTOM, FOLLOW)
    ack = station.pump(ack_for(M.MAV_CMD_DO_SET_MODE), sim_s=0.5)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert c.mode.name is FlightMode.FOLLOW_TARGET
    hb = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "HEARTBEAT"), None), sim_s=2.0)
    assert identity.custom_mode_parts(hb.custom_mode) == (4, 8)
    assert station.gcs.flightmode == "FOLLOWME"  # pymavlink's own PX4 table reads it as Follow Me
    station.pump(stream, sim_s=31.0)
    tr = sil.truth
    tx, ty = target_at(sil.now_s)
    distance = math.hypot(tr.x_m - tx, tr.y_m - ty)
    # From the target, clockwise from north: behind a target driving east (course 90) is 90 + FLW_TGT_FA 180 = -90.
    bearing = math.degrees(math.atan2(tr.y_m - ty, tr.x_m - tx))
    assert abs(distance - 6.0) < 1.0, distance
    assert abs(math.remainder(math.radians(bearing + 90.0), 2 * math.pi)) < math.radians(10.0), bearing
    assert abs(-(tr.z_m - c.home[2]) - 8.0) < 0.5
    assert c.mode.name is FlightMode.FOLLOW_TARGET


def test_follow_target_messages_without_valid_fields_are_dropped_with_a_statustext(station):
    service = station.server.follow_target
    before = service.dropped
    send_target(station, 0, 47.0, 8.0, 500.0)  # nothing claimed valid
    text = station.pump(texts_until("FOLLOW_TARGET dropped"), sim_s=0.5)
    assert "no valid field" in text
    send_target(station, 1, math.nan, math.nan, math.nan)  # a NaN latitude cast to an integer
    station.pump(lambda msgs: service.dropped >= before + 2, sim_s=0.5)
    assert service.received >= 2
