"""Sensor grades (issue 11): ``legacy`` unchanged, ``datasheet`` with the MPU-6050's, the magnetometer's and the
barometer's specified errors, and the grade names the SIL, the CLI and the experiments accept."""

from __future__ import annotations

import math
import statistics

import pytest

from autopilot.core.frames import GRAVITY_M_S2, isa_altitude_m, isa_pressure_pa
from autopilot.core.messages import VehicleTruth
from autopilot.sim.sensors import (
    BARO_DATASHEET,
    MAG_DATASHEET,
    MPU6050_CALIBRATED,
    MPU6050_DATASHEET,
    ORIGIN_DECLINATION_DEG,
    ORIGIN_INCLINATION_DEG,
    SENSOR_GRADES,
    BaroModel,
    ImuModel,
    MagModel,
    sensor_grade,
)

G = GRAVITY_M_S2
MG = 1e-3 * G
REST = VehicleTruth(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    0.0, 0.0, 0.0, 0.0, 0.0, -G, True)


def at(truth: VehicleTruth, t: float) -> VehicleTruth:
    return truth._replace(timestamp_s=t)


def test_grade_names_and_an_unknown_one():
    assert set(SENSOR_GRADES) == {"ideal", "legacy", "datasheet", "calibrated"}
    assert sensor_grade("legacy").imu is MPU6050_CALIBRATED
    assert sensor_grade("calibrated").calibrate and not sensor_grade("datasheet").calibrate
    with pytest.raises(ValueError, match="sensor grade"):
        sensor_grade("perfect")


def test_datasheet_turn_on_errors_span_the_datasheet_limits_over_seeds():
    gyro, accel_xy, accel_z, cross = [], [], [], []
    for seed in range(40):
        m = ImuModel(MPU6050_DATASHEET, seed)
        gyro += [abs(b) for b in m.gyro_bias_rad_s]
        bx, by, bz = m.accel_bias_m_s2
        accel_xy += [abs(bx), abs(by)]
        accel_z.append(abs(bz))
        cross += [abs(c) for c in m._accel_cross]
    # Within the limits (+-20 deg/s, +-50 mg, +-80 mg, +-2 %), and using them: the old grade's 0.5 deg/s is far off.
    assert max(gyro) <= math.radians(20.0) + 1e-12 and max(gyro) > math.radians(12.0)
    assert statistics.median(gyro) > math.radians(4.0)
    assert max(accel_xy) <= 50 * MG + 1e-12 and max(accel_xy) > 35 * MG
    assert max(accel_z) <= 80 * MG + 1e-12 and max(accel_z) > 55 * MG
    assert max(cross) <= 0.02 + 1e-12 and max(cross) > 0.012


def test_datasheet_board_warms_and_the_biases_follow_the_temperature():
    m = ImuModel(MPU6050_DATASHEET, 3)
    first = [m.sample(at(REST, i / 250.0)) for i in range(250)]
    assert statistics.fmean(s.temperature_c for s in first) == pytest.approx(25.0, abs=0.1)
    later = [m.sample(at(REST, 600.0 + i / 250.0)) for i in range(250)]
    assert statistics.fmean(s.temperature_c for s in later) == pytest.approx(25.0 + 12.0 * (1 - math.exp(-2)), abs=0.1)
    b0, b1 = m.accel_bias_at(0.0), m.accel_bias_at(600.0)
    assert max(abs(a - b) for a, b in zip(b0, b1, strict=True)) > 1.0 * MG  # mg's worth over the warm-up
    # The samples carry it: the mean z reading moved as the model says (noise averaged over a second).
    z0 = statistics.fmean(s.accel_z for s in first[10:])
    z1 = statistics.fmean(s.accel_z for s in later)
    expect0 = m.accel_reading_at_rest(0.0, 0.0, -G, 0.5)[2]
    expect1 = m.accel_reading_at_rest(0.0, 0.0, -G, 601.0)[2]
    assert z0 == pytest.approx(expect0, abs=1.5 * MG) and z1 == pytest.approx(expect1, abs=1.5 * MG)
    assert (z1 - z0) == pytest.approx(expect1 - expect0, abs=1.5 * MG)


def test_datasheet_mag_has_the_origins_declination_inclination_hard_and_soft_iron():
    fn, fe, fd = MAG_DATASHEET.field_n_ga, MAG_DATASHEET.field_e_ga, MAG_DATASHEET.field_d_ga
    assert math.degrees(math.atan2(fe, fn)) == pytest.approx(ORIGIN_DECLINATION_DEG, abs=1e-9)
    assert math.degrees(math.atan2(fd, math.hypot(fn, fe))) == pytest.approx(ORIGIN_INCLINATION_DEG, abs=1e-9)
    m = MagModel(MAG_DATASHEET, 0)
    assert max(abs(h) for h in m.hard_iron_ga) > 0.03  # an uncalibrated airframe's, not a residual
    assert any(abs(s - 1.0) > 0.005 for s in m.soft_iron[:3]) and any(abs(s) > 0.005 for s in m.soft_iron[3:])
    # The reading's magnitude depends on the attitude (soft iron makes the sphere an ellipsoid).
    levels = []
    for yaw in (0.0, math.pi / 2, math.pi, -math.pi / 2):
        x, y, z = m.reading(math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        hx, hy, hz = m.hard_iron_ga
        levels.append(math.dist((x, y, z), (hx, hy, hz)))
    assert max(levels) - min(levels) > 0.005


def test_datasheet_baro_reads_prop_wash_in_flight_and_ground_effect_near_the_ground():
    def mean_alt(truth, n=200):
        b = BaroModel(BARO_DATASHEET._replace(noise_m=0.0, drift_m_rt_s=0.0, offset_pa=0.0), 0, origin_alt_m=400.0)
        return statistics.fmean(isa_altitude_m(b.sample(at(truth, i / 50.0)).pressure_pa) for i in range(n))

    parked = mean_alt(REST)
    high = mean_alt(REST._replace(z_m=-5.0, on_ground=False))  # hovering at 5 m: specific force -g
    low = mean_alt(REST._replace(z_m=-0.05, on_ground=False))  # just lifted off
    assert parked == pytest.approx(400.0, abs=1e-6)
    assert high - 405.0 == pytest.approx(0.3, abs=0.01)  # prop-wash: reads high
    assert low - 400.05 == pytest.approx(0.3 - 0.4 * math.exp(-0.1), abs=0.01)  # the cushion wins near the ground


def test_datasheet_baro_has_an_absolute_error_of_up_to_one_hectopascal():
    offsets = [BaroModel(BARO_DATASHEET, seed).offset_pa for seed in range(40)]
    assert max(abs(o) for o in offsets) <= 100.0 and max(abs(o) for o in offsets) > 60.0
    b = BaroModel(BARO_DATASHEET._replace(noise_m=0.0, drift_m_rt_s=0.0), 6, origin_alt_m=400.0)
    p = b.sample(REST).pressure_pa
    assert p - isa_pressure_pa(400.0) == pytest.approx(b.offset_pa, abs=1e-6)
