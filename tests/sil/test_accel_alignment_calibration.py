"""The accelerometer's and the gyro's cross-axis terms, measured by the magnetometer calibration's turns, end to end
in lockstep SIL (issue 11). The datasheet MPU-6050 of seed 5 has accelerometer and gyro cross-axis terms of 1-2 %,
which the six-side fit (offsets and scales, as PX4's) cannot see: the level horizon read them as a board tilt of
0.65 / 0.80 deg and turned the gyro and the compass by it, though the chip sits square on the airframe, and the
roll-angle step flew 0.366 deg off (the paper: 0.35). Through the product's own ground calibrations (the simulated
hands turning the airframe) CAL_ACC0_M* and CAL_GYRO0_M* match what the sim's chip needs (each chip's symmetric
cross-axis terms taken out, the accelerometer turned into the gyro's axes) within 0.006, and the step flies within
the paper's figure. About 10 s of CPU."""

from __future__ import annotations

import numpy as np

from autopilot.runtime.sil import Sil, profile_params
from tools.experiments import paper

SEED = 5
TERMS = ("XY", "XZ", "YX", "YZ", "ZX", "ZY")  # the order of the sim's cross-axis tuples
OFF = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]


def _matrix(terms: tuple[float, ...]) -> np.ndarray:
    m = np.zeros((3, 3))
    for (r, c), t in zip(OFF, terms, strict=True):
        m[r, c] = t
    return m


def test_the_compass_turns_measure_both_chips_cross_axis_terms_and_the_angle_step_flies_within_the_paper():
    sil = Sil(profile_params("mocap"), seed=SEED, position_profile="mocap", sensors="calibrated")
    imu = sil.suite.imu
    # The sim's truth (not the product's): what the corrections should be, to first order.
    ca, cg = _matrix(imu._accel_cross), _matrix(imu._gyro_cross)
    sym_a, sym_g = 0.5 * (ca + ca.T), 0.5 * (cg + cg.T)
    want_accel = -(sym_a + (ca - sym_a) - (cg - sym_g))  # its own symmetric part; its rotation into the gyro's axes
    want_gyro = -sym_g
    for prefix, want in (("CAL_ACC0_M", want_accel), ("CAL_GYRO0_M", want_gyro)):
        truth = [want[r, c] for r, c in OFF]
        fitted = [sil.params[f"{prefix}{n}"] for n in TERMS]
        assert max(abs(t) for t in truth) > 0.009  # zeros (no measurement) would miss by more than 0.006
        assert max(abs(f - t) for f, t in zip(fitted, truth, strict=True)) < 0.006, (prefix, fitted, truth)
    flight = paper.run_roll_angle_step(seed=SEED, sensors="calibrated", setup=paper.Setup(sil=sil))
    assert flight.figures["steady_state_error"] < 0.35  # deg, the paper's figure (0.366 without the alignment)
