"""MAVSDK's calibration plugin against the SIL in a subprocess with the datasheet MPU-6050 and magnetometer,
unattended, as the README starts it (``autopilot sil``, whose simulated hands follow the vehicle's prompts by
default, as PX4 SITL's calibrations pass with nobody turning it); the gyro first, as MAVSDK-Python's
``calibration.py``: ``calibrate_gyro()``, ``calibrate_accelerometer()``, ``calibrate_level_horizon()``,
``calibrate_magnetometer()``: PREFLIGHT_CALIBRATION param1 1, param5 1 and 2, param2 1, PX4's "[cal]" STATUSTEXTs,
which MAVSDK turns into progress, instructions and success. The stored CAL_ACC0_* leave under 2 mg of zero-g
offset per axis, measured against the sensor model's own turn-on errors (the same seed draws the same chip) at the
board temperature the vehicle reports; CAL_MAG0_* find the airframe's hard iron."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio.plugins.calibration import CalibrationAsync, CalibrationResult
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from autopilot.core.frames import GRAVITY_M_S2
from autopilot.sim.sensors import MAG_DATASHEET, MPU6050_DATASHEET, ImuModel, MagModel
from tests.clients.mavsdk_session import MavsdkSil

SPEED = 6.0  # times real time: the six sides take about a minute of simulated time (the SIL with the datasheet
# sensors needs about a tenth of a core per simulated second: 6 leaves it a margin beside the other worker)
MG = 1e-3 * GRAVITY_M_S2


@pytest.fixture(scope="module")
def sil(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mavsdk_cal")
    session = MavsdkSil(tmp, ["--speed", str(SPEED), "--sensors", "datasheet", "--duration", "600"])
    try:
        yield session.run, session.system, tmp
    finally:
        session.close()


def test_accelerometer_level_horizon_and_magnetometer_unattended(sil):
    run, system, tmp = sil
    calibration, param, telemetry = CalibrationAsync(system), ParamAsync(system), TelemetryAsync(system)

    async def ready():
        while not (await telemetry.health()).is_armable:
            await asyncio.sleep(0.2)

    run(ready(), 30.0)

    async def steps(generator):
        return [(result, data) async for result, data in generator]

    gyro = run(steps(calibration.calibrate_gyro()), 60.0)
    assert gyro[-1][0] == CalibrationResult.SUCCESS, gyro[-3:]
    accel = run(steps(calibration.calibrate_accelerometer()), 120.0)
    assert accel[-1][0] == CalibrationResult.SUCCESS, accel[-3:]
    assert all(result == CalibrationResult.NEXT for result, _ in accel[:-1])
    progress = [d.progress for _, d in accel[:-1] if d.has_progress]
    assert progress == sorted(progress) and progress[-1] == pytest.approx(1.0)
    assert len(set(progress)) >= 6  # a step a side
    instructions = [d.status_text for _, d in accel[:-1] if d.has_status_text]
    assert instructions, "MAVSDK passed on none of PX4's prompts"

    async def temperature():
        await telemetry.set_rate_imu(20.0)  # HIGHRES_IMU is not streamed until asked for
        async for imu in telemetry.subscribe_imu():
            return imu.temperature_degc

    board_c = run(temperature(), 10.0)
    cal = {n: run(param.get_param_float(f"CAL_ACC0_{n}"), 5.0)
           for n in ("XOFF", "YOFF", "ZOFF", "XSCALE", "YSCALE", "ZSCALE")}
    chip = ImuModel(MPU6050_DATASHEET._replace(rate_hz=250.0), seed=0)  # the SIL's: seed 0, the loop's rate
    residual = []
    for i, a in enumerate("XYZ"):
        f = [0.0, 0.0, 0.0]
        f[i] = GRAVITY_M_S2
        plus = chip.accel_reading_at_rest(*f, 0.0, temperature_c=board_c)[i]
        f[i] = -GRAVITY_M_S2
        minus = chip.accel_reading_at_rest(*f, 0.0, temperature_c=board_c)[i]
        residual.append(0.5 * (plus + minus - 2.0 * cal[f"{a}OFF"]) * cal[f"{a}SCALE"] / MG)
    before = [b / MG for b in chip.accel_bias_at(0.0, temperature_c=board_c)]
    assert max(abs(b) for b in before) > 20.0  # what the flight stack would have flown with
    assert max(abs(r) for r in residual) < 2.0, residual

    level = run(steps(calibration.calibrate_level_horizon()), 60.0)
    assert level[-1][0] == CalibrationResult.SUCCESS, level[-3:]
    board = [run(param.get_param_float(n), 5.0) for n in ("SENS_BOARD_X_OFF", "SENS_BOARD_Y_OFF")]
    assert 0.01 < max(abs(b) for b in board) < 3.0, board
    mag = run(steps(calibration.calibrate_magnetometer()), 120.0)
    assert mag[-1][0] == CalibrationResult.SUCCESS, mag[-3:]
    mag_progress = [d.progress for _, d in mag[:-1] if d.has_progress]
    assert mag_progress == sorted(mag_progress) and mag_progress[-1] == pytest.approx(1.0)
    hard = MagModel(MAG_DATASHEET, seed=0).hard_iron_ga  # the SIL's airframe: seed 0
    found = [run(param.get_param_float(f"CAL_MAG0_{a}OFF"), 5.0) for a in "XYZ"]
    assert found == pytest.approx(hard, abs=0.003)
    assert run(param.get_param_float("ATT_MAG_DECL"), 5.0) == pytest.approx(3.5, abs=0.5)  # Zurich's, ~3.5 deg E

    # Stored in the state directory, for the next boot.
    text = (tmp / "params.params").read_text()
    assert "CAL_ACC0_ZOFF" in text and "SENS_BOARD_X_OFF" in text and "CAL_MAG0_XOFF" in text
    run(ready(), 30.0)  # armable again once it is back on its legs
