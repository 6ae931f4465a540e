"""Failure injection in lockstep SIL (MAV_CMD_INJECT_FAILURE's units and kinds, ``Sil.failures``): each failure
acts in the simulated world and is checked where the flight stack meets it, on the bus (the samples the vehicle
published, its estimate), or, for the motors, in the simulator's truth.

The magnitudes are ``autopilot.sim.failures.FaultConfig``'s. The motor-failure figures beside the bounds were
measured with seeds 0-3 and every motor (5 m hover, HOLD, motion capture).
"""

from __future__ import annotations

import math
import statistics

import pytest
from pyulog import ULog

from autopilot.core import failures as F
from autopilot.core.frames import isa_altitude_m
from autopilot.core.messages import FlightMode
from autopilot.core.topics import (
    T_ANNOUNCEMENT,
    T_BARO,
    T_BATTERY,
    T_IMU,
    T_LOCAL_POSITION,
    T_MAG,
    T_MOTORS,
    T_POSITION_FIX,
    T_STATUS,
    T_TRUTH,
)
from autopilot.runtime.assemble import flight_logger
from autopilot.runtime.sil import Sil
from autopilot.sim.failures import FAULTS
from tools.experiments import paper

GYRO_FIELDS = ("gyro_x", "gyro_y", "gyro_z")
ACCEL_FIELDS = ("accel_x", "accel_y", "accel_z")
# unit -> (topic, the fields its failures change, its rate in Hz)
SENSORS = {
    F.UNIT_GYRO: (T_IMU, GYRO_FIELDS, 250),
    F.UNIT_ACCEL: (T_IMU, ACCEL_FIELDS, 250),
    F.UNIT_MAG: (T_MAG, ("x_ga", "y_ga", "z_ga"), 100),
    F.UNIT_BARO: (T_BARO, ("pressure_pa", "alt_m"), 50),
    F.UNIT_VIO: (T_POSITION_FIX, ("x_m", "y_m", "z_m"), 100),  # motion capture is PX4's external vision
}
DELAYS = {F.UNIT_GYRO: FAULTS.imu_delay_s, F.UNIT_ACCEL: FAULTS.imu_delay_s, F.UNIT_MAG: FAULTS.mag_delay_s,
          F.UNIT_BARO: FAULTS.baro_delay_s, F.UNIT_VIO: FAULTS.position_delay_s}
# PX4 motor (instance) -> the JSBSim rotor it drives: PX4 quad-X 0 front-right, 1 rear-left, 2 front-left, 3 rear-right.
ROTORS = {1: "fr", 2: "rl", 3: "fl", 4: "rr"}
ROTOR_INDEX = {"fl": 0, "fr": 1, "rr": 2, "rl": 3}  # JSBSimQuad.rotor_speeds_rad_s, the paper's order


def rig(seed: int = 0, **kwargs) -> Sil:
    """SIL with failure injection enabled, its estimator running (on the ground, disarmed)."""
    sil = Sil(seed=seed, **kwargs)
    sil.params.set("SYS_FAILURE_EN", 1)
    sil.run_for(1.5)
    return sil


class Tap:
    """Every message of a topic as the flight stack published it, with the tick it arrived in."""

    def __init__(self, sil: Sil, topic: str) -> None:
        self.got: list[tuple[float, object]] = []
        sil.bus.subscribe(topic, lambda m: self.got.append((sil.now_s, m)))

    def since(self, t_s: float) -> list:
        return [m for now, m in self.got if now >= t_s - 1e-9]

    def arrivals(self, t_s: float) -> list[tuple[float, object]]:
        return [(now, m) for now, m in self.got if now >= t_s - 1e-9]


def inject(sil: Sil, unit: int, kind: int, instance: int = 0) -> float:
    result = sil.failures.inject(unit, kind, instance)
    assert result.ok, result.reason
    return sil.now_s


def values(msgs, fields) -> list[tuple[float, ...]]:
    return [tuple(getattr(m, f) for f in fields) for m in msgs]


def mean(msgs, field: str) -> float:
    return statistics.fmean(getattr(m, field) for m in msgs)


def hovering(seed: int = 0, alt_m: float = 5.0) -> Sil:
    sil = Sil(seed=seed)
    paper._hover(sil, alt_m, 2.0)
    sil.params.set("SYS_FAILURE_EN", 1)
    return sil


# --- the switch and the answers -----------------------------------------------------------------------


def test_failure_injection_is_disabled_by_default_and_a_refusal_changes_nothing():
    sil = Sil(seed=0)
    assert sil.params["SYS_FAILURE_EN"] == 0  # PX4's default
    imu, injected = Tap(sil, T_IMU), Tap(sil, F.T_FAILURE)
    sil.run_for(0.5)
    result = sil.failures.inject(F.UNIT_GYRO, F.OFF, 0)
    assert not result.ok and "SYS_FAILURE_EN" in result.reason
    t0 = sil.now_s
    sil.run_for(0.5)
    assert len(imu.since(t0)) == 125 and injected.got == []


def test_what_is_modelled_and_what_is_not():
    sil = Sil(seed=0)
    f = sil.failures
    every = (F.OFF, F.STUCK, F.GARBAGE, F.WRONG, F.SLOW, F.DELAYED, F.INTERMITTENT, F.OK)
    for unit in (F.UNIT_GYRO, F.UNIT_ACCEL, F.UNIT_MAG, F.UNIT_BARO):
        assert all(f.supports(unit, k) for k in every)
    assert all(f.supports(F.UNIT_VIO, k) for k in every if k != F.GARBAGE)
    assert not f.supports(F.UNIT_VIO, F.GARBAGE)  # a fix's checksum drops garbage: that is a lost fix
    assert not any(f.supports(F.UNIT_GPS, k) for k in every)  # this world flies motion capture, not GPS
    assert [k for k in every if f.supports(F.UNIT_MOTOR, k)] == [F.OFF, F.STUCK, F.WRONG, F.SLOW, F.OK]
    assert [k for k in every if f.supports(F.UNIT_BATTERY, k)] == [F.OFF, F.STUCK, F.WRONG, F.OK]
    for unit in (F.UNIT_RC_SIGNAL, F.UNIT_MAVLINK_SIGNAL):  # the links: there or not (PX4's SITL: off and ok)
        assert [k for k in every if f.supports(unit, k)] == [F.OFF, F.OK]
    for unit in (F.UNIT_OPTICAL_FLOW, F.UNIT_DISTANCE_SENSOR, F.UNIT_AIRSPEED, F.UNIT_SERVO, F.UNIT_AVOIDANCE, 42):
        assert not any(f.supports(unit, k) for k in every)
    assert not f.supports(F.UNIT_GYRO, 8)  # not a FAILURE_TYPE
    gps = Sil(seed=0, position_profile="gps").failures
    assert all(gps.supports(F.UNIT_GPS, k) for k in every if k != F.GARBAGE)
    assert not any(gps.supports(F.UNIT_VIO, k) for k in every)


def test_an_unsupported_pair_or_a_missing_instance_is_refused_and_changes_nothing():
    sil = rig()
    imu, injected = Tap(sil, T_IMU), Tap(sil, F.T_FAILURE)
    for unit, kind, instance in ((F.UNIT_OPTICAL_FLOW, F.OFF, 0), (F.UNIT_GPS, F.OFF, 0), (F.UNIT_GYRO, F.OFF, 2),
                                 (F.UNIT_MOTOR, F.OFF, 5), (F.UNIT_MOTOR, F.GARBAGE, 1), (F.UNIT_BATTERY, F.OFF, 2)):
        result = sil.failures.inject(unit, kind, instance)
        assert not result.ok and result.reason.startswith("Failure injection: "), (unit, kind, instance)
    t0 = sil.now_s
    sil.run_for(0.2)
    assert len(imu.since(t0)) == 50 and injected.got == []


def test_an_injection_is_on_the_bus_and_announced_in_px4s_words():
    sil = rig()
    injected, said = Tap(sil, F.T_FAILURE), Tap(sil, T_ANNOUNCEMENT)
    t0 = inject(sil, F.UNIT_GYRO, F.OFF, 0)
    inject(sil, F.UNIT_MOTOR, F.OFF, 3)
    inject(sil, F.UNIT_GYRO, F.OK, 0)
    assert [m for _, m in injected.got] == [F.FailureInjected(t0, F.UNIT_GYRO, F.OFF, 0),
                                            F.FailureInjected(t0, F.UNIT_MOTOR, F.OFF, 3),
                                            F.FailureInjected(t0, F.UNIT_GYRO, F.OK, 0)]
    assert [(a.text, a.severity) for _, a in said.got] == [("Failure injection: gyro off", 4),
                                                           ("Failure injection: motor 3 off", 4),
                                                           ("Failure injection: gyro ok", 6)]


# --- sensors: as the flight stack meets them ------------------------------------------------------------


@pytest.mark.parametrize("unit", list(SENSORS), ids=[F.UNIT_NAMES[u] for u in SENSORS])
def test_off_stops_the_samples_and_ok_brings_them_back(unit):
    sil = rig()
    topic, _, rate_hz = SENSORS[unit]
    tap = Tap(sil, topic)
    t0 = inject(sil, unit, F.OFF, 1)
    sil.run_for(1.0)
    assert tap.since(t0) == []
    t1 = inject(sil, unit, F.OK, 1)
    sil.run_for(1.0)
    assert abs(len(tap.since(t1)) - rate_hz) <= 1
    assert all(m.timestamp_s >= t1 - 1e-9 for m in tap.since(t1))  # fresh samples, nothing stale held back


@pytest.mark.parametrize("unit", list(SENSORS), ids=[F.UNIT_NAMES[u] for u in SENSORS])
def test_stuck_repeats_the_last_value_with_fresh_timestamps(unit):
    sil = rig()
    topic, fields, rate_hz = SENSORS[unit]
    tap = Tap(sil, topic)
    sil.run_for(0.1)
    last = tap.got[-1][1]
    t0 = inject(sil, unit, F.STUCK, 0)
    sil.run_for(1.0)
    stuck = tap.since(t0)
    assert abs(len(stuck) - rate_hz) <= 1  # the sensor goes on reporting...
    assert set(values(stuck, fields)) == {tuple(getattr(last, f) for f in fields)}  # ...the same value
    stamps = [m.timestamp_s for m in stuck]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False)) and stamps[0] > last.timestamp_s
    if unit in (F.UNIT_GYRO, F.UNIT_ACCEL):  # one chip, two sensors: the other one still moves
        other = ACCEL_FIELDS if unit == F.UNIT_GYRO else GYRO_FIELDS
        assert len(set(values(stuck, other))) > rate_hz // 2
    t1 = inject(sil, unit, F.OK, 0)
    sil.run_for(0.5)
    assert len(set(values(tap.since(t1), fields))) > 0.8 * rate_hz / 2  # the noise is back


@pytest.mark.parametrize("unit, lo, hi", [(F.UNIT_GYRO, -math.radians(500), math.radians(500)),
                                          (F.UNIT_ACCEL, -4 * 9.80665, 4 * 9.80665), (F.UNIT_MAG, -1.3, 1.3)],
                         ids=["gyro", "accel", "mag"])
def test_garbage_is_random_over_the_sensors_range(unit, lo, hi):
    sil = rig()
    topic, fields, _ = SENSORS[unit]
    tap = Tap(sil, topic)
    t0 = inject(sil, unit, F.GARBAGE, 0)
    sil.run_for(1.0)
    got = [v for row in values(tap.since(t0), fields) for v in row]
    assert all(lo <= v <= hi for v in got)
    assert statistics.pstdev(got) > 0.25 * (hi - lo)  # uniform: (hi - lo) / sqrt(12) = 0.29 of the range


def test_baro_garbage_is_a_random_pressure_and_the_altitude_it_implies():
    sil = rig()
    tap = Tap(sil, T_BARO)
    t0 = inject(sil, F.UNIT_BARO, F.GARBAGE, 0)
    sil.run_for(1.0)
    got = tap.since(t0)
    assert all(30_000 <= b.pressure_pa <= 110_000 and b.alt_m == pytest.approx(isa_altitude_m(b.pressure_pa))
               for b in got)
    assert statistics.pstdev(b.alt_m for b in got) > 1000.0


@pytest.mark.parametrize("unit, field, offset", [
    (F.UNIT_GYRO, "gyro_x", FAULTS.gyro_offset_rad_s), (F.UNIT_GYRO, "gyro_z", FAULTS.gyro_offset_rad_s),
    (F.UNIT_ACCEL, "accel_y", FAULTS.accel_offset_m_s2), (F.UNIT_MAG, "x_ga", FAULTS.mag_offset_ga),
    (F.UNIT_BARO, "alt_m", FAULTS.baro_offset_m), (F.UNIT_VIO, "x_m", FAULTS.vio_offset_m),
    (F.UNIT_VIO, "y_m", FAULTS.vio_offset_m), (F.UNIT_VIO, "z_m", 0.0),
], ids=lambda v: str(v) if isinstance(v, str) else None)
def test_wrong_offsets_the_values(unit, field, offset):
    sil = rig()
    topic = SENSORS[unit][0]
    tap = Tap(sil, topic)
    sil.run_for(1.0)
    before = mean(tap.since(sil.now_s - 1.0), field)
    t0 = inject(sil, unit, F.WRONG, 1)
    sil.run_for(1.0)
    tolerance = 0.1 if unit == F.UNIT_BARO else 0.02 if unit == F.UNIT_VIO else 0.01 * max(1.0, abs(offset))
    assert mean(tap.since(t0), field) - before == pytest.approx(offset, abs=tolerance)


@pytest.mark.parametrize("unit", list(SENSORS), ids=[F.UNIT_NAMES[u] for u in SENSORS])
def test_slow_passes_one_sample_in_ten(unit):
    sil = rig()
    topic, _, rate_hz = SENSORS[unit]
    tap = Tap(sil, topic)
    t0 = inject(sil, unit, F.SLOW, 0)
    sil.run_for(2.0)
    assert len(tap.since(t0)) == pytest.approx(2 * rate_hz / FAULTS.slow_divider, abs=1)


@pytest.mark.parametrize("unit", list(SENSORS), ids=[F.UNIT_NAMES[u] for u in SENSORS])
def test_delayed_samples_arrive_late_stamped_with_the_time_they_describe(unit):
    sil = rig()
    topic, _, rate_hz = SENSORS[unit]
    tap = Tap(sil, topic)
    t0 = inject(sil, unit, F.DELAYED, 0)
    sil.run_for(1.0)
    late = tap.arrivals(t0)
    delay = DELAYS[unit]
    assert len(late) == pytest.approx(rate_hz * (1.0 - delay), abs=2)
    lags = [now - m.timestamp_s for now, m in late]
    assert min(lags) >= delay - 1e-6 and max(lags) <= delay + 1.0 / rate_hz + 0.004 + 1e-6


@pytest.mark.parametrize("unit", list(SENSORS), ids=[F.UNIT_NAMES[u] for u in SENSORS])
def test_intermittent_loses_about_half_the_samples(unit):
    sil = rig()
    topic, _, rate_hz = SENSORS[unit]
    tap = Tap(sil, topic)
    t0 = inject(sil, unit, F.INTERMITTENT, 0)
    sil.run_for(4.0)
    n = 4 * rate_hz
    got = len(tap.since(t0))
    sigma = math.sqrt(n * FAULTS.drop_probability * (1 - FAULTS.drop_probability))
    assert abs(got - n * (1 - FAULTS.drop_probability)) < 4 * sigma


def test_mocap_off_invalidates_the_horizontal_estimate_after_its_timeout():
    sil = rig()
    est = sil.vehicle.position_estimator
    assert sil.bus.latest(T_LOCAL_POSITION).xy_valid
    inject(sil, F.UNIT_VIO, F.OFF, 0)
    sil.run_for(0.9 * est.timeout_s)
    assert sil.bus.latest(T_LOCAL_POSITION).xy_valid
    sil.run_for(0.2 * est.timeout_s + 0.01)
    assert not sil.bus.latest(T_LOCAL_POSITION).xy_valid
    inject(sil, F.UNIT_VIO, F.OK, 0)
    sil.run_for(0.1)
    assert sil.bus.latest(T_LOCAL_POSITION).xy_valid


# --- GPS -------------------------------------------------------------------------------------------------


def gps_rig() -> Sil:
    sil = rig(position_profile="gps")
    assert sil.run_until(lambda: sil.bus.latest(T_LOCAL_POSITION).xy_valid, 10.0)
    return sil


def test_gps_off_stops_the_fixes_and_the_estimate_loses_xy_after_its_timeout():
    sil = gps_rig()
    fixes = Tap(sil, T_POSITION_FIX)
    est = sil.vehicle.position_estimator
    t0 = inject(sil, F.UNIT_GPS, F.OFF, 0)
    sil.run_for(0.8 * est.timeout_s)
    assert sil.bus.latest(T_LOCAL_POSITION).xy_valid
    sil.run_for(0.4 * est.timeout_s + 0.1)  # the last fix arrived up to a GPS period (0.1 s) before
    assert not sil.bus.latest(T_LOCAL_POSITION).xy_valid
    assert fixes.since(t0) == []
    inject(sil, F.UNIT_GPS, F.OK, 0)
    assert sil.run_until(lambda: sil.bus.latest(T_LOCAL_POSITION).xy_valid, 1.0)


def test_gps_wrong_is_px4s_one_degree_and_hundred_metres():
    sil = gps_rig()
    fixes = Tap(sil, T_POSITION_FIX)
    sil.run_for(1.0)
    before = fixes.since(sil.now_s - 1.0)
    t0 = inject(sil, F.UNIT_GPS, F.WRONG, 0)
    sil.run_for(1.0)
    wrong = fixes.since(t0)
    lat0 = math.radians(sil.origin[0])
    # 1 deg of latitude and of longitude at PX4's SITL home (47.4 N): ~111.2 km north, ~75.4 km east.
    for field, offset, tol in (("x_m", 111_200, 300), ("y_m", 111_320 * math.cos(lat0), 300), ("z_m", -100.0, 3.0),
                               ("vx_m_s", 5.0, 0.3), ("vy_m_s", -8.0, 0.3), ("vz_m_s", 2.0, 0.3)):
        assert mean(wrong, field) - mean(before, field) == pytest.approx(offset, abs=tol), field


def test_losing_gps_in_hold_is_met_by_the_flight_stacks_failsafe():
    sil = Sil(seed=0, position_profile="gps")
    paper._hover(sil, 2.5, 2.0)
    sil.params.set("SYS_FAILURE_EN", 1)
    said = Tap(sil, T_ANNOUNCEMENT)
    inject(sil, F.UNIT_GPS, F.OFF, 0)
    assert sil.run_until(lambda: sil.bus.latest(T_STATUS).mode == FlightMode.LAND.value, 2.0)
    assert any(a.text.startswith("Failsafe: position lost") for _, a in said.got)


# --- battery: the power module's reading ----------------------------------------------------------------


def test_battery_failures_act_on_its_reading():
    sil = rig()
    tap = Tap(sil, T_BATTERY)
    sil.run_for(0.1)
    healthy = tap.got[-1][1]
    t0 = inject(sil, F.UNIT_BATTERY, F.OFF, 0)
    sil.run_for(0.1)
    empty = tap.since(t0)[-1]
    assert empty.remaining == 0.0 and empty.voltage_v == pytest.approx(4 * 3.30)  # PX4's "battery empty"
    t1 = inject(sil, F.UNIT_BATTERY, F.WRONG, 1)
    sil.run_for(0.1)
    assert tap.since(t1)[-1].voltage_v == pytest.approx(healthy.voltage_v + 4 * FAULTS.battery_wrong_v_per_cell,
                                                       abs=0.01)
    inject(sil, F.UNIT_BATTERY, F.OK, 0)
    sil.run_for(0.1)
    t2 = inject(sil, F.UNIT_BATTERY, F.STUCK, 0)
    held = tap.got[-1][1]
    sil.run_for(0.5)
    stuck = tap.since(t2)
    assert {m[1:] for m in stuck} == {held[1:]} and stuck[-1].timestamp_s > held.timestamp_s
    assert sil.battery.consumed_mah > held.consumed_mah  # the pack itself drains on
    t3 = inject(sil, F.UNIT_BATTERY, F.OK, 0)
    sil.run_for(0.1)
    assert tap.since(t3)[-1].consumed_mah == pytest.approx(sil.battery.consumed_mah)


# --- motors: between the vehicle's outputs and JSBSim -----------------------------------------------------


class Farthest:
    """The largest horizontal distance of the truth from (x0, y0), every tick from now on."""

    def __init__(self, sil: Sil, x0: float, y0: float) -> None:
        self.m = 0.0
        sil.bus.subscribe(T_TRUTH, lambda t: setattr(self, "m", max(self.m, math.hypot(t.x_m - x0, t.y_m - y0))))


def rotor_cmd(sil: Sil, rotor: str) -> float:
    return sil.sim.get_property(f"rotors/{rotor}/cmd-norm")


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_motor_off_in_a_5_m_hover_stops_that_rotor_and_the_quad_falls_close_to_where_it_was(motor):
    # The failure as the physics meets it, with the motor-off detection off (FD_ACT_EN 0; with it, the default, the
    # rotors left fly it down: tests/sil/test_motor_off.py).
    sil = hovering()
    sil.params.set("FD_ACT_EN", 0)
    x0, y0 = sil.truth.x_m, sil.truth.y_m
    asked = Tap(sil, T_MOTORS)
    t0 = inject(sil, F.UNIT_MOTOR, F.OFF, motor)
    rotor = ROTORS[motor]
    sil.run_for(0.3)
    assert rotor_cmd(sil, rotor) == 0.0
    assert sil.sim.rotor_speeds_rad_s[ROTOR_INDEX[rotor]] < 5.0  # from ~680 rad/s
    last = asked.got[-1][1]
    assert getattr(last, f"m_{rotor}") > 0.5  # the flight stack still asks it for thrust...
    assert all(rotor_cmd(sil, r) == getattr(last, f"m_{r}") for r in ROTORS.values() if r != rotor)  # ...and gets
    farthest = Farthest(sil, x0, y0)
    assert sil.run_until(lambda: sil.truth.on_ground, 2.0)  # one motor out, no quad holds its attitude: it falls
    fall_s, speed = sil.now_s - t0, math.hypot(sil.truth.vx_m_s, sil.truth.vy_m_s, sil.truth.vz_m_s)
    sil.run_for(3.0)  # tumbling on the ground
    print(f"motor {motor} off at 5 m: down after {fall_s:.2f} s at {speed:.1f} m/s, at most {farthest.m:.2f} m away")
    assert fall_s < 1.6  # 1.28-1.34 s, at 7.3-9.0 m/s: all but free fall (1.01 s, 9.9 m/s)
    assert farthest.m < 4.0  # 1.50-2.13 m (seeds 0-3, every motor; no farther 30 s on)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_after_a_motor_failure_the_failure_detector_cuts_the_motors(seed, motor):
    # PX4's FD_FAIL_R / FD_FAIL_P: the attitude lost for 0.3 s is a failure; the motors are cut, in the air or just
    # down. Before: they ran on upside down on the ground for 4.8-9.9 s, and for good in 2 of 16 flights. It is
    # what is left with the motor-off detection turned off (FD_ACT_EN 0), or when the vehicle tips over anyway.
    sil = hovering(seed)
    sil.params.set("FD_ACT_EN", 0)
    said = []
    sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: said.append(a.text))
    t0 = sil.now_s
    inject(sil, F.UNIT_MOTOR, F.OFF, motor)
    assert sil.run_until(lambda: not sil.bus.latest(T_STATUS).armed, 3.0)
    assert sil.now_s - t0 < 2.0  # 1.0-1.7 s: the fall from 5 m takes 1.3 s
    assert any(s.startswith("Failsafe: attitude failure") for s in said), said


def test_motor_stuck_freezes_its_command_and_ok_gives_it_back():
    sil = hovering()
    sil.run_for(0.2)
    held = rotor_cmd(sil, "fl")
    asked = Tap(sil, T_MOTORS)
    inject(sil, F.UNIT_MOTOR, F.STUCK, 3)  # PX4's motor 3: front-left
    commanded = []
    for _ in range(100):
        sil.step()
        commanded.append((rotor_cmd(sil, "fl"), asked.got[-1][1].m_fl, rotor_cmd(sil, "fr"), asked.got[-1][1].m_fr))
    assert {c[0] for c in commanded} == {held}
    assert len({c[1] for c in commanded}) > 50  # the flight stack's command moves on...
    assert all(c[2] == c[3] for c in commanded)  # ...and the other motors get theirs
    inject(sil, F.UNIT_MOTOR, F.OK, 0)
    sil.step()
    assert rotor_cmd(sil, "fl") == asked.got[-1][1].m_fl


@pytest.mark.parametrize("kind, scale", [(F.WRONG, math.sqrt(FAULTS.motor_wrong_thrust)),
                                         (F.SLOW, FAULTS.motor_slow_speed)], ids=["wrong", "slow"])
def test_motor_wrong_and_slow_scale_the_thrust_and_a_quad_flies_on(kind, scale):
    sil = hovering()
    x0, y0, z0 = sil.truth.x_m, sil.truth.y_m, sil.truth.z_m
    asked = Tap(sil, T_MOTORS)
    inject(sil, F.UNIT_MOTOR, kind, 2)  # rear-left
    for _ in range(50):
        sil.step()
        m = asked.got[-1][1]
        assert rotor_cmd(sil, "rl") == pytest.approx(m.m_rl * scale)
        assert rotor_cmd(sil, "fr") == m.m_fr
    sil.run_for(5.0)
    assert math.dist((sil.truth.x_m, sil.truth.y_m, sil.truth.z_m), (x0, y0, z0)) < 0.5  # 0.05-0.16 m


def test_every_motor_off_cuts_all_thrust():
    sil = hovering(alt_m=2.5)
    inject(sil, F.UNIT_MOTOR, F.OFF, 0)
    sil.run_for(0.3)
    assert all(rotor_cmd(sil, r) == 0.0 for r in ROTORS.values()) and max(sil.sim.rotor_speeds_rad_s) < 5.0
    assert sil.truth.vz_m_s > 2.0  # falling


# --- the flight log and repeatability ---------------------------------------------------------------------


def test_the_flight_log_records_each_injection(tmp_path):
    sil = rig()
    logger = flight_logger(sil, tmp_path / "log", lambda: 1_700_000_000.0)
    assert sil.commands.arm().ok
    sil.run_for(0.1)
    assert logger.active
    t0 = inject(sil, F.UNIT_BARO, F.STUCK, 1)
    sil.run_for(0.1)
    t1 = inject(sil, F.UNIT_BARO, F.OK, 1)
    sil.run_for(0.1)
    path = logger.path
    assert sil.commands.disarm().ok
    sil.run_for(0.1)
    logger.close()
    log = ULog(str(path))
    data = log.get_dataset(F.T_FAILURE).data
    assert list(data["timestamp"]) == [round(t0 * 1e6), round(t1 * 1e6)]
    assert list(zip(data["unit"], data["kind"], data["instance"], strict=True)) == [(3, 2, 1), (3, 0, 1)]
    assert any(m.message == "Failure injection: baro 1 stuck" for m in log.logged_messages)


def test_a_run_with_failures_is_as_repeatable_as_one_without():
    runs = []
    for _ in range(2):
        sil = rig(seed=3)
        imu, baro = Tap(sil, T_IMU), Tap(sil, T_BARO)
        inject(sil, F.UNIT_GYRO, F.INTERMITTENT, 0)
        inject(sil, F.UNIT_BARO, F.GARBAGE, 0)
        sil.run_for(0.5)
        runs.append(([m for _, m in imu.got], [m for _, m in baro.got]))
    assert runs[0] == runs[1]


def test_the_imu_lost_in_flight_cuts_the_motors_at_once_and_says_why():
    """Gyro OFF (the IMU gone) at 5 m: the estimate freezes, so only the IMU's silence can tell; within IMU_LOST_S
    plus a tick the motors are cut and the ground station told, and it falls where it was (sqrt(2 g h): ~10 m/s)."""
    from autopilot.commander import IMU_LOST_S

    sil = hovering(0)
    said = Tap(sil, T_ANNOUNCEMENT)
    x0, y0 = sil.truth.x_m, sil.truth.y_m
    t0 = inject(sil, F.UNIT_GYRO, F.OFF, 0)
    assert sil.run_until(lambda: not sil.vehicle.commander.armed, 2.0)
    assert sil.now_s - t0 <= IMU_LOST_S + 2.0 / sil.vehicle.loop_hz
    texts = [a.text for _, a in said.got]
    assert any(t.startswith("Failsafe: IMU lost") and t.endswith("motors cut") for t in texts), texts
    assert sil.run_until(lambda: sil.truth.on_ground, 5.0)
    assert math.hypot(sil.truth.x_m - x0, sil.truth.y_m - y0) < 2.0
