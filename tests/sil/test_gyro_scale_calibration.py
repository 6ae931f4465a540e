"""The gyro's sensitivity, measured by the magnetometer calibration's turns, end to end in lockstep SIL: the datasheet
MPU-6050 of seed 7 reads roll rates 3.0 % low (the largest scale error of seeds 0-7), which made the roll-rate step
fly 0.26 deg/s off the paper's 5 deg/s step before the product measured it. Through the product's own ground
calibrations (the simulated hands turning the airframe) CAL_GYRO0_XSCALE/YSCALE undo the chip's scale within
0.3 %, and the step flies within the paper's 0.2 deg/s by the truth. About 10 s of CPU."""

from __future__ import annotations

from autopilot.runtime.sil import Sil, profile_params
from tools.experiments import paper

SEED = 7


def test_the_compass_turns_measure_the_gyro_scale_and_the_rate_step_flies_the_truth():
    sil = Sil(profile_params("mocap"), seed=SEED, position_profile="mocap", sensors="calibrated")
    true_scale = sil.suite.imu.scale_factors[:3]
    assert true_scale[0] < 0.975  # the chip this test is about: x reads 2.5 % low or more
    corrections = [sil.params[f"CAL_GYRO0_{a}SCALE"] for a in "XYZ"]
    residual = [s * k - 1.0 for s, k in zip(true_scale, corrections, strict=True)]
    assert abs(residual[0]) < 0.003 and abs(residual[1]) < 0.003, residual
    assert abs(residual[2]) < 0.006, residual  # one side measures z (see estimation/mag_cal)
    flight = paper.run_roll_rate_step(seed=SEED, sensors="calibrated", setup=paper.Setup(sil=sil))
    assert flight.figures["steady_state_error"] < 0.2  # deg/s, the paper's figure (0.258 without the scale)
