"""Arming waits for an attitude that is right: with a datasheet MPU-6050's turn-on gyro bias (up to 20 deg/s) the
estimate the pre-arm check lets through is within half a degree of the truth (issue 11, item 3), on seeds 0-9.

The signal pre-arm waits on: the gyro calibration's still window closed (CAL_GYRO_TIME) and Madgwick initialised.
Until the bias is known the filter runs on the accelerometer (and mag) alone, so when the window closes the tilt has
settled on gravity and the gyro it integrates from then on is bias-corrected (0.16-0.37 deg on seeds 0-9)."""

from __future__ import annotations

import math

import pytest

from autopilot.core.topics import T_ATTITUDE, T_STATUS
from autopilot.runtime.sil import Sil
from autopilot.sim.sensors import MAG_SIL, MPU6050_CALIBRATED, SensorSuite

DATASHEET_GYRO = MPU6050_CALIBRATED._replace(gyro_bias_dps=20.0)  # the datasheet's ZRO tolerance, as one sigma


def tilt_error_deg(att, truth) -> float:
    return math.degrees(max(abs(att.roll_rad - truth.roll_rad), abs(att.pitch_rad - truth.pitch_rad)))


@pytest.mark.parametrize("seed", range(10))
def test_the_attitude_is_right_when_the_prearm_check_first_passes(seed):
    sil = Sil(seed=seed)
    sil.suite = sil.sensors.suite = SensorSuite(seed, imu_hz=sil.loop_hz, origin_alt_m=sil.origin[2],
                                                imu=DATASHEET_GYRO, mag=MAG_SIL)
    assert sil.run_until(lambda: sil.bus.latest(T_STATUS).prearm_ok, 10.0)
    error = tilt_error_deg(sil.bus.latest(T_ATTITUDE), sil.truth)
    assert error < 0.5, f"seed {seed}: {error:.2f} deg off when arming became possible"
    sil.run_for(2.0)  # and it stays right while it waits on the ground
    assert tilt_error_deg(sil.bus.latest(T_ATTITUDE), sil.truth) < 1.0
