"""The accelerometer's alignment with the gyro, measured by the magnetometer calibration's turns, end to end in
lockstep SIL (issue 11). The datasheet MPU-6050 of seed 5 has accelerometer and gyro cross-axis terms of 1-2 %,
which the six-side fit (offsets and scales, as PX4's) cannot see: the level horizon read them as a board tilt of
0.65 / 0.80 deg and turned the gyro and the compass by it, though the chip sits square on the airframe, and the
roll-angle step flew 0.366 deg off (the paper: 0.35). Through the product's own ground calibrations (the simulated
hands turning the airframe) CAL_ACC0_M* match the difference of the sim chip's accelerometer and gyro cross-axis
terms within 0.006, and the step flies within the paper's figure. About 10 s of CPU."""

from __future__ import annotations

from autopilot.runtime.sil import Sil, profile_params
from tools.experiments import paper

SEED = 5
TERMS = ("XY", "XZ", "YX", "YZ", "ZX", "ZY")  # the order of the sim's cross-axis tuples


def test_the_compass_turns_measure_the_accelerometers_alignment_and_the_angle_step_flies_within_the_paper():
    sil = Sil(profile_params("mocap"), seed=SEED, position_profile="mocap", sensors="calibrated")
    imu = sil.suite.imu
    # What maps this accelerometer into the gyro's axes, to first order (the sim's truth, not the product's).
    truth = [-(a - g) for a, g in zip(imu._accel_cross, imu._gyro_cross, strict=True)]
    assert max(abs(t) for t in truth) > 0.015  # the chip this test is about: zeros would miss by more than 0.006
    fitted = [sil.params[f"CAL_ACC0_M{n}"] for n in TERMS]
    assert max(abs(f - t) for f, t in zip(fitted, truth, strict=True)) < 0.006, (fitted, truth)
    flight = paper.run_roll_angle_step(seed=SEED, sensors="calibrated", setup=paper.Setup(sil=sil))
    assert flight.figures["steady_state_error"] < 0.35  # deg, the paper's figure (0.366 without the alignment)
