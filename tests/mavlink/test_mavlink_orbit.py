"""MAV_CMD_DO_ORBIT as PX4 answers it. Through the core in bytes: the refusals (on the ground, a zero radius, a bad
yaw behaviour, half a centre, a centre kilometres away), each one COMMAND_ACK and a STATUSTEXT, the mode unchanged.
Over UDP loopback with pymavlink's mavutil as the ground station, in lockstep SIL: a COMMAND_INT orbit accepted,
the HEARTBEAT's PX4 mode POSCTL with sub-mode ORBIT, ORBIT_EXECUTION_STATUS with the signed radius and the centre
in MAV_FRAME_GLOBAL, then a COMMAND_LONG change of direction keeping the centre."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import FlightMode
from autopilot.mavlink import identity
from tests.mavlink.helpers import UdpStation, make_rig, of_type
from tests.mavlink.test_mavlink_commands import ack_of, long
from tests.mavlink.test_mavlink_commands2 import flying, texts

M = mavlink
NAN = math.nan
ORBIT = M.MAV_CMD_DO_ORBIT


def test_orbit_on_the_ground_is_temporarily_rejected():
    rig = make_rig()
    rig.ready()
    answer = rig.send(long(ORBIT, 10.0, 2.0, 0, NAN, NAN, NAN, NAN))
    assert ack_of(answer, ORBIT).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "in the air" in texts(answer)
    assert rig.sil.vehicle.commander.mode.name is FlightMode.HOLD


@pytest.mark.parametrize(("params", "why"), [
    ((0.0, 2.0, 0, NAN, NAN, NAN, NAN), "must not be 0"),
    ((10.0, 2.0, 7, NAN, NAN, NAN, NAN), "yaw behaviour 7"),
    ((10.0, 2.0, 0, NAN, 47.4, NAN, NAN), "latitude and longitude together"),
    ((10.0, 2.0, 0, NAN, 95.0, 8.5, NAN), "is not a latitude"),
    ((10.0, 2.0, 0, NAN, 48.4, 8.5, NAN), "km from home"),  # 110 km north of Zurich
])
def test_bad_orbits_in_the_air_are_denied_and_change_nothing(params, why):
    rig = make_rig()
    c = flying(rig)
    answer = rig.send(long(ORBIT, *params))
    assert ack_of(answer, ORBIT).result == M.MAV_RESULT_DENIED
    assert why in texts(answer)
    assert c.mode.name is FlightMode.HOLD


def test_orbit_over_udp_reports_its_mode_and_execution_status():
    st = UdpStation()
    try:
        sil = st.sil
        c = sil.vehicle.commander
        st.heard()
        assert sil.run_until(lambda: c.prearm_check().ok, 20.0)
        assert c.arm().ok and c.takeoff(5.0).ok
        assert sil.run_until(lambda: c.mode.name is FlightMode.HOLD, 30.0)
        pos = sil.vehicle.local_position
        lat, lon, alt = GeoOrigin(*sil.origin).to_global(pos.x_m + 12.0, pos.y_m, pos.z_m)
        st.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, ORBIT, 0, 0, 8.0, 1.5, 0, NAN,
                                    round(lat * 1e7), round(lon * 1e7), alt)

        def acked(msgs):
            return next((m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == ORBIT), None)

        assert st.pump(acked, 2.0).result == M.MAV_RESULT_ACCEPTED
        hb = st.pump(lambda msgs: of_type(msgs, "HEARTBEAT"), 2.0)[-1]
        assert identity.custom_mode_parts(hb.custom_mode) == (3, 1)  # POSCTL, sub-mode ORBIT
        assert hb.base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED
        status = st.pump(lambda msgs: of_type(msgs, "ORBIT_EXECUTION_STATUS"), 2.0)[-1]
        assert status.radius == pytest.approx(8.0) and status.frame == M.MAV_FRAME_GLOBAL
        assert (status.x, status.y) == (round(lat * 1e7), round(lon * 1e7))
        assert status.z == pytest.approx(alt, abs=0.01)
        # The other way round, centre and altitude kept (NaN), as a COMMAND_LONG.
        st.gcs.mav.command_long_send(1, 1, ORBIT, 0, -8.0, NAN, NAN, NAN, NAN, NAN, NAN)
        assert st.pump(acked, 2.0).result == M.MAV_RESULT_ACCEPTED

        def turned(msgs):
            got = [m for m in of_type(msgs, "ORBIT_EXECUTION_STATUS") if m.radius < 0.0]
            return got[-1] if got else None

        status = st.pump(turned, 2.0)
        assert status.radius == pytest.approx(-8.0) and (status.x, status.y) == (round(lat * 1e7), round(lon * 1e7))
        assert c.mode.name is FlightMode.ORBIT
    finally:
        st.close()
