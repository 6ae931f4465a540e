"""MAV_CMD_INJECT_FAILURE end to end over UDP loopback: pymavlink's mavutil as the ground station (what MAVSDK's
failure plugin sends), the vehicle assembled as the CLI's SIL is (``assemble``: the server gets ``Sil.failures``),
lockstep SIL stepped in the test thread. Every wait is bounded by simulated time and by wall time.

PX4's own test (test/mavsdk_tests/test_multicopter_failure_injection.cpp) checks that with SYS_FAILURE_EN 0 an
injection is refused before arming and mid-air, and that the vehicle then returns and disarms as usual; MAVSDK
reads SYS_FAILURE_EN (an INT32) first and maps DENIED and UNSUPPORTED to its results.
"""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import failures as F
from autopilot.core.topics import T_IMU, T_STATUS
from autopilot.runtime.assemble import assemble
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import UdpStation

M = mavlink


class Station(UdpStation):
    """The ground station, and the SIL assembled with its MAVLink server as ``autopilot sil`` builds it."""

    def __init__(self) -> None:
        from pymavlink import mavutil

        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        port = self.gcs.port.getsockname()[1]
        self.sil = Sil(seed=0)
        self.assembly = assemble(self.sil, urls=[f"udpout:127.0.0.1:{port}"], origin=self.sil.origin)
        self.server = self.assembly.server
        self.seen: list = []

    def close(self) -> None:
        self.assembly.close()
        self.gcs.close()


@pytest.fixture
def station():
    s = Station()
    c = s.sil.vehicle.commander
    assert s.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    s.drain()
    yield s
    s.close()


def command(station: UdpStation, cmd: int, *params: float, sim_s: float = 2.0):
    """Send a COMMAND_LONG; its COMMAND_ACK and the STATUSTEXTs said meanwhile."""
    p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
    texts: list[str] = []

    def ack(msgs):
        texts.extend(m.text for m in msgs if m.get_type() == "STATUSTEXT")
        return next((m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == cmd), None)

    station.drain()
    station.gcs.mav.command_long_send(1, 1, cmd, 0, *p)
    got = station.pump(ack, sim_s)
    station.pump(lambda msgs: texts.extend(m.text for m in msgs if m.get_type() == "STATUSTEXT") or True, 0.1)
    return got.result, texts


def inject(station, unit: int, kind: int, instance: int = 0):
    return command(station, M.MAV_CMD_INJECT_FAILURE, unit, kind, instance)


def param(station, name: str):
    def value(msgs):
        return next((m for m in msgs if m.get_type() == "PARAM_VALUE" and m.param_id == name), None)

    station.drain()
    station.gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
    return station.pump(value, 2.0)


def enable(station) -> None:
    """As MAVSDK's failure plugin expects it: SYS_FAILURE_EN is an INT32, sent bytewise."""
    station.drain()
    station.gcs.mav.param_set_send(1, 1, b"SYS_FAILURE_EN", struct.unpack("<f", struct.pack("<i", 1))[0],
                                   M.MAV_PARAM_TYPE_INT32)
    station.pump(lambda msgs: any(m.get_type() == "PARAM_VALUE" and m.param_id == "SYS_FAILURE_EN" for m in msgs),
                 2.0)
    assert station.sil.params["SYS_FAILURE_EN"] == 1


def take_off(station, alt_m: float = 5.0) -> None:
    assert command(station, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == M.MAV_RESULT_ACCEPTED
    amsl = station.sil.origin[2] + alt_m  # COMMAND_LONG's take-off altitude is AMSL, home at the origin
    assert command(station, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, amsl)[0] == \
        M.MAV_RESULT_ACCEPTED
    station.pump(lambda msgs: station.sil.bus.latest(T_STATUS).mode == "HOLD", 20.0)  # the climb is done
    station.sil.run_for(2.0)
    assert -station.sil.truth.z_m == pytest.approx(alt_m, abs=0.3)


def armed(station) -> bool:
    return station.sil.bus.latest(T_STATUS).armed


# --- disabled: PX4's two test cases ---------------------------------------------------------------------


def test_sys_failure_en_is_px4s_int32_parameter_and_0_by_default(station):
    pv = param(station, "SYS_FAILURE_EN")
    assert pv.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 0


def test_refused_before_arming_when_disabled(station):
    injected = []
    station.sil.bus.subscribe(F.T_FAILURE, injected.append)
    result, texts = inject(station, F.UNIT_MOTOR, F.OFF, 1)
    assert result == M.MAV_RESULT_DENIED
    assert any("SYS_FAILURE_EN" in t for t in texts)
    assert injected == [] and not station.sil.faults.motors.active


def test_refused_mid_air_when_disabled_and_the_vehicle_returns_and_disarms(station):
    take_off(station)
    x0, y0, z0 = station.sil.truth.x_m, station.sil.truth.y_m, station.sil.truth.z_m
    result, _ = inject(station, F.UNIT_MOTOR, F.OFF, 1)
    assert result == M.MAV_RESULT_DENIED
    station.sil.run_for(1.0)
    assert math.dist((station.sil.truth.x_m, station.sil.truth.y_m, station.sil.truth.z_m), (x0, y0, z0)) < 0.2
    assert command(station, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[0] == M.MAV_RESULT_ACCEPTED
    station.pump(lambda msgs: not armed(station), 180.0)  # PX4's test waits up to 180 s
    assert station.sil.truth.on_ground


# --- enabled -------------------------------------------------------------------------------------------


def test_gyro_off_is_accepted_said_and_seen_then_ok_restores_it(station):
    enable(station)
    imu = []
    station.sil.bus.subscribe(T_IMU, imu.append)
    result, texts = inject(station, F.UNIT_GYRO, F.OFF, 0)
    assert result == M.MAV_RESULT_ACCEPTED
    assert "Failure injection: gyro off" in texts

    def gyro_health(healthy: bool):
        def check(msgs):
            return any(m.get_type() == "SYS_STATUS" and bool(m.onboard_control_sensors_health
                                                             & M.MAV_SYS_STATUS_SENSOR_3D_GYRO) is healthy
                       for m in msgs)
        return check

    station.pump(gyro_health(False), 3.0)  # SYS_STATUS: the ground station sees the gyro go unhealthy
    n = len(imu)
    station.sil.run_for(0.5)
    assert len(imu) == n  # no sample reaches the flight stack
    result, texts = inject(station, F.UNIT_GYRO, F.OK, 0)
    assert result == M.MAV_RESULT_ACCEPTED and "Failure injection: gyro ok" in texts
    station.pump(gyro_health(True), 3.0)
    assert len(imu) > n


def test_unsupported_pairs_and_missing_instances(station):
    enable(station)
    assert inject(station, F.UNIT_OPTICAL_FLOW, F.OFF)[0] == M.MAV_RESULT_UNSUPPORTED
    assert inject(station, F.UNIT_GPS, F.OFF)[0] == M.MAV_RESULT_UNSUPPORTED  # this SIL flies motion capture
    assert inject(station, F.UNIT_VIO, F.GARBAGE)[0] == M.MAV_RESULT_UNSUPPORTED
    assert inject(station, F.UNIT_MOTOR, F.INTERMITTENT, 1)[0] == M.MAV_RESULT_UNSUPPORTED
    result, texts = inject(station, F.UNIT_MOTOR, F.OFF, 5)
    assert result == M.MAV_RESULT_DENIED and any("no motor 5" in t for t in texts)
    assert command(station, M.MAV_CMD_INJECT_FAILURE, F.UNIT_GYRO, math.nan, 0)[0] == M.MAV_RESULT_DENIED
    assert not station.sil.faults.motors.active and not station.sil.faults.sensors.active


def hear_failsafe_and_land(station, prefix: str, sim_s: float, told: list[tuple[int, str, float]]) -> None:
    """Pump until a STATUSTEXT starting ``prefix`` was heard and the vehicle's last HEARTBEAT says LAND; ``told``
    gets every STATUSTEXT as (severity, text, simulated time heard)."""
    from autopilot.core.messages import FlightMode
    from autopilot.mavlink.identity import custom_mode_parts, from_px4

    modes = []

    def heard(msgs):
        told.extend((m.severity, m.text, station.sil.now_s) for m in msgs if m.get_type() == "STATUSTEXT")
        modes.extend(from_px4(*custom_mode_parts(m.custom_mode)) for m in msgs if m.get_type() == "HEARTBEAT"
                     and m.get_srcSystem() == 1 and m.get_srcComponent() == 1)
        return any(t.startswith(prefix) for _, t, _ in told) and modes and modes[-1] is FlightMode.LAND

    station.pump(heard, sim_s)


def test_motor_off_mid_air_is_told_and_flown_down_on_the_rotors_left(station):
    # Issue 10: a motor failure on a quad ends in a controlled descent. The station hears the failsafe (CRITICAL)
    # within a few telemetry ticks and a HEARTBEAT in LAND; the vehicle comes down level near where it was, and the
    # failed rotor stays stopped. Two rotors carry 0.82 of this quad's weight, so from 2.5 m it touches down at ~3-4
    # m/s (tests/sil/test_motor_off.py holds the figures).
    enable(station)
    take_off(station, 2.5)
    x0, y0, t0 = station.sil.truth.x_m, station.sil.truth.y_m, station.sil.now_s
    result, texts = inject(station, F.UNIT_MOTOR, F.OFF, 1)
    assert result == M.MAV_RESULT_ACCEPTED and "Failure injection: motor 1 off" in texts
    told: list[tuple[int, str, float]] = []
    hear_failsafe_and_land(station, "Failsafe: motor 1 off", 2.0, told)
    said = [(sev, t, when) for sev, t, when in told if t.startswith("Failsafe: motor 1 off")]
    assert said[0][0] == M.MAV_SEVERITY_CRITICAL and said[0][2] - t0 < 0.3, told
    tilt = [0.0]

    def down(msgs):
        t = station.sil.truth
        if not t.on_ground:
            cos_tilt = max(-1.0, min(1.0, math.cos(t.roll_rad) * math.cos(t.pitch_rad)))
            tilt[0] = max(tilt[0], math.degrees(math.acos(cos_tilt)))
        return not armed(station)

    station.pump(down, 10.0)
    assert station.sil.truth.on_ground and tilt[0] < 40.0, tilt  # came down level, not tumbling
    assert math.hypot(station.sil.truth.x_m - x0, station.sil.truth.y_m - y0) < 5.0
    assert not any(t.startswith("Failsafe: attitude failure") for _, t, _ in told), told  # never cut in the air
    assert station.sil.sim.rotor_speeds_rad_s[1] < 5.0  # PX4's motor 1 is the front-right rotor: still stopped


def test_a_vehicle_without_a_simulated_world_answers_unsupported():
    s = UdpStation()  # a MavlinkServer given no failure injector, as on hardware (and HIL, for now)
    try:
        s.pump(lambda msgs: any(m.get_type() == "HEARTBEAT" for m in msgs), 2.0)  # the station hears the vehicle
        s.sil.params.set("SYS_FAILURE_EN", 1)
        result, texts = inject(s, F.UNIT_GYRO, F.OFF)
        assert result == M.MAV_RESULT_UNSUPPORTED
        s.sil.params.set("SYS_FAILURE_EN", 0)
        assert inject(s, F.UNIT_GYRO, F.OFF)[0] == M.MAV_RESULT_DENIED  # as PX4's receiver: disabled first
    finally:
        s.close()


def test_a_stuck_position_sensor_mid_air_is_told_as_statustext_and_the_vehicle_lands(station):
    # The estimator's consistency checks (issue 10, item 6): a frozen mocap is declared failed, not believed.
    enable(station)
    take_off(station, 2.5)
    x0, y0 = station.sil.truth.x_m, station.sil.truth.y_m
    result, _ = inject(station, F.UNIT_VIO, F.STUCK, 0)
    assert result == M.MAV_RESULT_ACCEPTED
    texts: list[tuple[int, str]] = []

    def told(msgs):
        texts.extend((m.severity, m.text) for m in msgs if m.get_type() == "STATUSTEXT")
        return any(t.startswith("Failsafe: position lost") for _, t in texts)

    station.pump(told, 3.0)
    stuck = [(s, t) for s, t in texts if t.startswith("Inflight: vision position stuck")]
    assert stuck and stuck[0][0] == M.MAV_SEVERITY_CRITICAL, texts
    station.pump(lambda msgs: not armed(station), 30.0)
    assert not armed(station) and station.sil.truth.on_ground
    assert math.hypot(station.sil.truth.x_m - x0, station.sil.truth.y_m - y0) < 5.0


def test_a_slow_imu_mid_air_is_told_as_statustext_and_the_heartbeat_shows_land(station):
    # The IMU at a tenth of its rate (issue 10): the rate fault within 0.2 s, told, LAND, landed where it was.
    enable(station)
    take_off(station, 2.5)
    x0, y0 = station.sil.truth.x_m, station.sil.truth.y_m
    t0 = station.sil.now_s
    result, texts = inject(station, F.UNIT_GYRO, F.SLOW, 0)
    assert result == M.MAV_RESULT_ACCEPTED
    told: list[tuple[int, str, float]] = [(M.MAV_SEVERITY_INFO, t, math.nan) for t in texts]
    hear_failsafe_and_land(station, "Failsafe: IMU rate", 3.0, told)
    said = [(s, t, when) for s, t, when in told if t.startswith("Failsafe: IMU rate")]
    assert said and said[0][1] == "Failsafe: IMU rate 25 Hz, expected 250 Hz, LAND", told
    assert said[0][0] == M.MAV_SEVERITY_CRITICAL
    assert said[0][2] - t0 < 0.5  # judged in 0.2 s; heard within a few telemetry ticks
    station.pump(lambda msgs: not armed(station), 20.0)
    assert station.sil.truth.on_ground
    assert math.hypot(station.sil.truth.x_m - x0, station.sil.truth.y_m - y0) < 1.0
