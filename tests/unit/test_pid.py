import math

import pytest

from autopilot.control.pid import PID

NAN, INF = math.nan, math.inf


def test_p_term_is_gain_times_error():
    pid = PID(kp=2.0, ki=0.0, kd=0.0, i_limit=0.0)
    assert pid.update(1.0, 0.25, 0.01) == pytest.approx(1.5)
    assert (pid.p_term, pid.i_term, pid.d_term) == (pytest.approx(1.5), 0.0, 0.0)


def test_i_term_sums_ki_error_dt():
    pid = PID(kp=0.0, ki=0.5, kd=0.0, i_limit=10.0)
    for _ in range(3):
        out = pid.update(1.0, 0.0, 0.1)
    assert pid.i_term == pytest.approx(0.15)
    assert out == pytest.approx(0.15)


def test_d_term_differentiates_the_measurement():
    pid = PID(kp=0.0, ki=0.0, kd=0.2, i_limit=0.0)
    pid.update(0.0, 0.0, 0.01)
    out = pid.update(0.0, 0.01, 0.01)  # measurement rising at 1/s
    assert pid.d_term == pytest.approx(-0.2)
    assert out == pytest.approx(-0.2)


def test_setpoint_step_gives_no_derivative_kick_but_a_measurement_step_does():
    pid = PID(kp=1.0, ki=0.0, kd=0.5, i_limit=0.0)
    pid.update(0.0, 0.0, 0.01)
    assert pid.update(1.0, 0.0, 0.01) == pytest.approx(1.0)  # P only
    assert pid.d_term == 0.0

    other = PID(kp=1.0, ki=0.0, kd=0.5, i_limit=0.0)
    other.update(0.0, 0.0, 0.01)
    other.update(0.0, -1.0, 0.01)  # the same error, made by the measurement
    assert other.d_term == pytest.approx(0.5 * 1.0 / 0.01)


def test_setpoint_rate_enters_the_d_term():
    pid = PID(kp=0.0, ki=0.0, kd=0.5, i_limit=0.0)
    pid.update(0.0, 0.0, 0.01, setpoint_rate=2.0)
    assert pid.d_term == pytest.approx(1.0)


def test_known_measurement_rate_is_used_without_differentiating():
    pid = PID(kp=0.0, ki=0.0, kd=0.4, i_limit=0.0, d_cutoff_hz=5.0)
    for measurement in (0.0, 3.0, -7.0, 100.0):  # jumps that differentiation would turn into spikes
        pid.update(0.0, measurement, 0.01, measurement_rate=0.5, setpoint_rate=2.0)
        assert pid.d_term == pytest.approx(0.4 * (2.0 - 0.5))


def test_d_low_pass_follows_a_ramp_as_a_first_order_lag():
    kd, dt, fc = 0.3, 0.001, 10.0
    alpha = 1.0 - math.exp(-2.0 * math.pi * fc * dt)
    pid = PID(kp=0.0, ki=0.0, kd=kd, i_limit=0.0, d_cutoff_hz=fc)
    pid.update(0.0, 0.0, dt)
    for k in range(1, 201):
        pid.update(0.0, k * dt, dt)  # slope 1
        assert pid.d_term == pytest.approx(-kd * (1.0 - (1.0 - alpha) ** k))
    assert pid.d_term == pytest.approx(-kd, abs=0.01 * kd)  # 200 ms = 12.6 time constants


def test_d_low_pass_attenuates_noise_at_nyquist():
    dt = 0.004

    def d_amplitude(cutoff):
        pid = PID(kp=0.0, ki=0.0, kd=1.0, i_limit=0.0, d_cutoff_hz=cutoff)
        seen = []
        for k in range(500):
            pid.update(0.0, 0.001 * (-1) ** k, dt)
            seen.append(abs(pid.d_term))
        return max(seen[-100:])

    unfiltered, filtered = d_amplitude(None), d_amplitude(30.0)
    assert unfiltered == pytest.approx(0.002 / dt)
    # A first-order lag fed +-A every other sample settles at +-A*alpha/(2 - alpha).
    alpha = 1.0 - math.exp(-2.0 * math.pi * 30.0 * dt)
    assert filtered == pytest.approx(unfiltered * alpha / (2.0 - alpha), rel=1e-6)
    assert filtered < 0.4 * unfiltered


def test_integrator_clamped_to_i_limit_both_ways():
    pid = PID(kp=0.0, ki=10.0, kd=0.0, i_limit=0.3)
    for _ in range(100):
        pid.update(1.0, 0.0, 0.01)
    assert pid.i_term == 0.3
    for _ in range(100):
        pid.update(-1.0, 0.0, 0.01)
    assert pid.i_term == -0.3


def test_no_windup_while_output_saturated_and_quick_recovery():
    pid = PID(kp=1.0, ki=1.0, kd=0.0, i_limit=10.0, out_min=-1.0, out_max=1.0)
    for _ in range(500):  # 5 s of an error that P alone saturates
        assert pid.update(5.0, 0.0, 0.01) == 1.0
    assert pid.i_term == 0.0  # a naive integrator would hold 25 here and pin the output for 50 s
    out = pid.update(-0.5, 0.0, 0.01)
    assert out == pytest.approx(-0.5 - 0.005)  # the first step of the reversed error already acts


def test_integrator_stops_exactly_where_the_output_reaches_its_limit():
    pid = PID(kp=0.1, ki=1.0, kd=0.0, i_limit=10.0, out_min=-1.0, out_max=1.0)
    for _ in range(300):
        out = pid.update(1.0, 0.0, 0.01)
    assert out == pytest.approx(1.0)
    assert pid.i_term == pytest.approx(0.9)
    # It unwinds in the other direction at once.
    assert pid.update(0.0, 0.0, 0.01) == pytest.approx(0.9)
    assert pid.update(-1.0, 0.0, 0.01) == pytest.approx(-0.1 + 0.9 - 0.01)


def test_external_saturation_flag_stops_integration_in_that_direction_only():
    pid = PID(kp=0.0, ki=1.0, kd=0.0, i_limit=10.0)
    pid.set_saturation(positive=True, negative=False)
    for _ in range(10):
        pid.update(1.0, 0.0, 0.1)
    assert pid.i_term == 0.0
    pid.update(-1.0, 0.0, 0.1)
    assert pid.i_term == pytest.approx(-0.1)  # integrating out of the saturation is allowed
    pid.set_saturation(False, False)
    pid.update(1.0, 0.0, 0.1)
    assert pid.i_term == pytest.approx(0.0)


def test_output_clamp_and_feedforward():
    pid = PID(kp=1.0, ki=0.0, kd=0.0, i_limit=0.0, out_min=0.0, out_max=0.8)
    assert pid.update(0.1, 0.0, 0.01, feedforward=0.5) == pytest.approx(0.6)
    assert pid.ff_term == 0.5
    assert pid.update(1.0, 0.0, 0.01, feedforward=0.5) == 0.8
    assert pid.update(-1.0, 0.0, 0.01, feedforward=0.5) == 0.0


def test_reset_clears_integrator_and_derivative_history():
    pid = PID(kp=0.0, ki=1.0, kd=1.0, i_limit=10.0, d_cutoff_hz=20.0)
    for k in range(50):
        pid.update(1.0, 0.01 * k, 0.01)
    assert pid.i_term != 0.0 and pid.d_term != 0.0
    pid.reset()
    assert (pid.i_term, pid.p_term, pid.d_term, pid.output) == (0.0, 0.0, 0.0, 0.0)
    out = pid.update(0.0, 5.0, 0.01)  # far from the last measurement: no spike
    assert pid.d_term == 0.0
    assert out == pytest.approx(-0.05)  # I only: ki * (-5) * dt


def test_reset_clears_saturation_flags():
    pid = PID(kp=0.0, ki=1.0, kd=0.0, i_limit=10.0)
    pid.set_saturation(True, True)
    pid.reset()
    pid.update(1.0, 0.0, 0.1)
    assert pid.i_term == pytest.approx(0.1)


@pytest.mark.parametrize(
    "args, kwargs",
    [
        ((NAN, 0.0, 0.01), {}),
        ((0.0, INF, 0.01), {}),
        ((0.0, 0.0, 0.0), {}),
        ((0.0, 0.0, -0.01), {}),
        ((0.0, 0.0, NAN), {}),
        ((0.0, 0.0, INF), {}),
        ((0.0, 0.0, 0.01), {"measurement_rate": NAN}),
        ((0.0, 0.0, 0.01), {"setpoint_rate": -INF}),
        ((0.0, 0.0, 0.01), {"feedforward": NAN}),
        ((INF, INF, 0.01), {}),
    ],
)
def test_non_finite_input_refused_and_state_unchanged(args, kwargs):
    pid = PID(kp=1.0, ki=1.0, kd=0.5, i_limit=10.0, d_cutoff_hz=30.0)
    twin = PID(kp=1.0, ki=1.0, kd=0.5, i_limit=10.0, d_cutoff_hz=30.0)
    for p in (pid, twin):
        p.update(1.0, 0.2, 0.01)
        last = p.update(1.0, 0.3, 0.01)
    assert pid.update(*args, **kwargs) == last
    assert pid.rejected == 1
    # Afterwards it behaves exactly as if the bad sample had never come.
    assert pid.update(1.0, 0.35, 0.01) == twin.update(1.0, 0.35, 0.01)
    assert (pid.p_term, pid.i_term, pid.d_term) == (twin.p_term, twin.i_term, twin.d_term)


def test_set_gains_changes_ki_without_an_output_jump():
    pid = PID(kp=0.0, ki=1.0, kd=0.0, i_limit=10.0)
    for _ in range(10):
        pid.update(1.0, 0.0, 0.1)
    assert pid.i_term == pytest.approx(1.0)
    pid.set_gains(kp=0.0, ki=5.0, kd=0.0, i_limit=10.0)
    assert pid.update(0.0, 0.0, 0.1) == pytest.approx(1.0)  # zero error: output holds
    pid.set_gains(kp=0.0, ki=5.0, kd=0.0, i_limit=0.4)
    assert pid.i_term == 0.4
    pid.set_gains(kp=0.0, ki=0.0, kd=0.0, i_limit=0.4)
    assert pid.i_term == 0.0


def test_bad_gains_refused():
    with pytest.raises(ValueError):
        PID(kp=NAN, ki=0.0, kd=0.0, i_limit=0.0)
    with pytest.raises(ValueError):
        PID(kp=1.0, ki=0.0, kd=0.0, i_limit=-1.0)
    with pytest.raises(ValueError):
        PID(kp=1.0, ki=0.0, kd=0.0, i_limit=0.0, out_min=1.0, out_max=0.0)
    with pytest.raises(ValueError):
        PID(kp=1.0, ki=0.0, kd=0.0, i_limit=0.0, d_cutoff_hz=0.0)


def test_the_d_filter_coefficients_remembered_by_dt_give_the_recomputed_outputs():
    """The coefficient is remembered per dt (the IMU-timed dt wanders among a few values in the last bits); a PID
    that recomputes it every step (set_gains forgets what it remembered) must give the same outputs bit for bit,
    and a cutoff change must not keep the old coefficients."""
    dts = [0.0039999999999995595, 0.004000000000000448, 0.004000000000001336, 0.0040000000000000036] * 25
    cached = PID(kp=0.1, ki=0.2, kd=0.02, i_limit=0.3, out_min=-1.0, out_max=1.0, d_cutoff_hz=30.0)
    fresh = PID(kp=0.1, ki=0.2, kd=0.02, i_limit=0.3, out_min=-1.0, out_max=1.0, d_cutoff_hz=30.0)
    for k, dt in enumerate(dts):
        measurement = math.sin(0.05 * k)
        fresh.set_gains(0.1, 0.2, 0.02, 0.3, -1.0, 1.0, 30.0)
        assert cached.update(0.2, measurement, dt) == fresh.update(0.2, measurement, dt)
        assert cached.d_term == fresh.d_term
    cached.set_gains(0.1, 0.2, 0.02, 0.3, -1.0, 1.0, 5.0)  # a slower filter: the remembered ones are forgotten
    fresh.set_gains(0.1, 0.2, 0.02, 0.3, -1.0, 1.0, 5.0)
    assert cached.update(0.2, 0.5, dts[0]) == fresh.update(0.2, 0.5, dts[0])
    assert cached._alpha == pytest.approx(1.0 - math.exp(-2.0 * math.pi * 5.0 * dts[0]), rel=1e-12)
