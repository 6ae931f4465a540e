"""Restarting the simulated world without rebuilding it (what the gym environment's resets use):
JSBSimQuad.save_state / restore_state through JSBSim's ResetToInitialConditions, and SensorSuite.reseed_noise."""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import MotorOutputs
from autopilot.sim.jsbsim_vehicle import JSBSimQuad
from autopilot.sim.sensors import SensorSuite

# A little off hover and a little asymmetric: the vehicle climbs, tilts and turns, so every state moves.
MOTORS = MotorOutputs(0.0, 0.79, 0.78, 0.785, 0.78)


def fly(sim: JSBSimQuad, ticks: int) -> list:
    return [sim.step(MOTORS, 0.004) for _ in range(ticks)]


def test_a_restored_state_flies_the_same_flight_every_time_bit_for_bit():
    sim = JSBSimQuad(start_height_m=2.0, start_motor_command=JSBSimQuad.HOVER_COMMAND, wind_ned_m_s=(1.0, -0.5, 0.0))
    fly(sim, 500)
    state = sim.save_state()
    onwards = fly(sim, 250)
    restored = sim.restore_state(state)
    for a, b in zip(restored, state[0], strict=True):
        assert a == pytest.approx(b, abs=1e-8)
    assert sim.rotor_speeds_rad_s == state[1]
    first = fly(sim, 250)
    sim.restore_state(state)
    second = fly(sim, 250)
    sim.restore_state(state)
    assert fly(sim, 250) == second == first  # every field of every tick, exactly (timestamps included)
    # Not the same as flying on without the reset (JSBSim's integrator history restarts), but close: mm in 1 s.
    assert first != onwards
    assert math.dist(first[-1][1:4], onwards[-1][1:4]) < 0.02
    assert first[-1].timestamp_s == onwards[-1].timestamp_s == pytest.approx(3.0)


def test_reseeded_noise_keeps_the_turn_on_errors_and_gives_new_samples():
    truth = JSBSimQuad().truth()
    a, b = SensorSuite(3), SensorSuite(3)
    bias = a.imu.gyro_bias_rad_s
    hard_iron = a.mag.hard_iron_ga
    a.reseed_noise(7)
    b.reseed_noise(7)
    assert a.mag.hard_iron_ga == hard_iron and a.imu.gyro_bias_rad_s == bias
    same = [(a.sample(truth).imu, b.sample(truth).imu) for _ in range(5)]
    assert all(x == y for x, y in same)
    c = SensorSuite(3)
    c.reseed_noise(8)
    assert c.sample(truth).imu != a.sample(truth).imu
    d = SensorSuite(3)  # never reseeded: its own first stream, not episode 0's
    d.reseed_noise(0)
    assert SensorSuite(3).sample(truth).imu != d.sample(truth).imu
    with pytest.raises(ValueError):
        d.reseed_noise(-1)
