"""Sensor models: noise, bias, quantisation, clipping, rates, delay and determinism, in numbers."""

from __future__ import annotations

import math
import statistics

import pytest

from autopilot.core.frames import GRAVITY_M_S2, isa_altitude_m, isa_pressure_pa
from autopilot.core.messages import VehicleTruth
from autopilot.sim.sensors import (
    ACCEL_LSB_PER_G,
    GPS,
    GYRO_LSB_PER_DPS,
    MAG_ZURICH,
    MOCAP,
    MPU6050,
    BaroConfig,
    BaroModel,
    ImuModel,
    MagModel,
    PositionModel,
    SensorSuite,
    noise_bandwidth_hz,
)

G = GRAVITY_M_S2
DT = 1.0 / 250.0
DEG = math.pi / 180.0

# At rest, level, at the origin: the accelerometer reads the reaction to gravity.
REST = VehicleTruth(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    0.0, 0.0, 0.0, 0.0, 0.0, -G, True)  # fmt: skip


def yawed(truth: VehicleTruth, yaw_rad: float) -> VehicleTruth:
    return truth._replace(qw=math.cos(yaw_rad / 2), qx=0.0, qy=0.0, qz=math.sin(yaw_rad / 2), yaw_rad=yaw_rad)


def run(model, n: int, truth: VehicleTruth = REST, dt: float = DT) -> list:
    """n calls one tick apart; returns what the model emitted."""
    out = []
    for k in range(n):
        s = model.sample(truth._replace(timestamp_s=k * dt))
        if s is not None:
            out.append(s)
    return out


def lag_corr(xs: list[float], lag: int) -> float:
    m = statistics.fmean(xs)
    d = [x - m for x in xs]
    return sum(a * b for a, b in zip(d, d[lag:], strict=False)) / sum(a * a for a in d)


# --- IMU ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dlpf_hz", [5.0, 42.0, 98.0, 0.0])
def test_imu_noise_sigma_is_density_times_sqrt_dlpf_noise_bandwidth(dlpf_hz):
    # Bandwidth of a first-order low-pass: pi/2 * f_c; with the DLPF off, Nyquist (f_s / 2).
    # Quantisation off here so the noise itself is measured; walk off so the mean is constant.
    cfg = MPU6050._replace(dlpf_hz=dlpf_hz, quantize=False, gyro_bias_walk_dps_rt_s=0.0, accel_bias_walk_mg_rt_s=0.0)
    bw = 0.5 * math.pi * dlpf_hz if dlpf_hz else 125.0
    assert noise_bandwidth_hz(cfg) == pytest.approx(bw)
    expect_gyro = 0.005 * DEG * math.sqrt(bw)
    expect_accel = 400e-6 * G * math.sqrt(bw)
    a = math.exp(-2 * math.pi * dlpf_hz * DT) if dlpf_hz else 0.0

    samples = run(ImuModel(cfg, seed=3), 30000)
    for axis, expect in [("gyro_x", expect_gyro), ("gyro_y", expect_gyro), ("gyro_z", expect_gyro),
                         ("accel_x", expect_accel), ("accel_y", expect_accel), ("accel_z", expect_accel)]:  # fmt: skip
        xs = [getattr(s, axis) for s in samples]
        assert statistics.stdev(xs) == pytest.approx(expect, rel=0.08), axis
        # The noise carries the filter's sample-to-sample correlation: the DLPF is really there.
        assert lag_corr(xs, 1) == pytest.approx(a, abs=0.05), axis


def test_imu_default_noise_includes_quantisation():
    # Default: +-500 dps, +-4 g, 42 Hz DLPF; rounding adds step^2 / 12 to the variance.
    cfg = MPU6050._replace(gyro_bias_walk_dps_rt_s=0.0, accel_bias_walk_mg_rt_s=0.0)
    bw = 0.5 * math.pi * 42.0
    qg = DEG / 65.5
    qa = G / 8192.0
    expect_gyro = math.hypot(0.005 * DEG * math.sqrt(bw), qg / math.sqrt(12))
    expect_accel = math.hypot(400e-6 * G * math.sqrt(bw), qa / math.sqrt(12))
    samples = run(ImuModel(cfg, seed=11), 20000)
    assert statistics.stdev(s.gyro_y for s in samples) == pytest.approx(expect_gyro, rel=0.08)
    assert statistics.stdev(s.accel_y for s in samples) == pytest.approx(expect_accel, rel=0.08)
    # ~0.04 deg/s and ~3.3 mg: what the MPU-6050's datasheet densities give at this bandwidth.
    assert 0.035 < expect_gyro / DEG < 0.045
    assert 3.0e-3 < expect_accel / G < 3.6e-3


@pytest.mark.parametrize("fs_dps", sorted(GYRO_LSB_PER_DPS))
def test_gyro_quantisation_step_is_one_lsb(fs_dps):
    lsb = GYRO_LSB_PER_DPS[fs_dps]
    model = ImuModel(MPU6050.ideal()._replace(gyro_fs_dps=fs_dps, quantize=True), seed=0)
    values = []
    for k in range(2000):  # a slow ramp over 0..1 deg/s
        s = model.sample(REST._replace(timestamp_s=k * DT, p_rad_s=k / 2000 * DEG))
        values.append(s.gyro_x / DEG)
    for v in values:
        assert v * lsb == pytest.approx(round(v * lsb), abs=1e-9)
    steps_lsb = {round((b - a) * lsb, 6) for a, b in zip(values, values[1:], strict=False)}
    assert steps_lsb == {0.0, 1.0}
    assert values[-1] == pytest.approx(1.0, abs=0.5 / lsb + 1e-12)


@pytest.mark.parametrize("fs_g", sorted(ACCEL_LSB_PER_G))
def test_accel_quantisation_step_is_one_lsb(fs_g):
    lsb = ACCEL_LSB_PER_G[fs_g]
    model = ImuModel(MPU6050.ideal()._replace(accel_fs_g=fs_g, quantize=True), seed=0)
    values = []
    for k in range(1000):  # a ramp over 0..0.01 g: under one LSB per sample at every full scale
        s = model.sample(REST._replace(timestamp_s=k * DT, ax_m_s2=0.01 * G * k / 1000))
        values.append(s.accel_x / G)
    for v in values:
        assert v * lsb == pytest.approx(round(v * lsb), abs=1e-9)
    steps_lsb = {round((b - a) * lsb, 6) for a, b in zip(values, values[1:], strict=False)}
    assert steps_lsb == {0.0, 1.0}


def test_imu_clips_at_full_scale():
    spin = REST._replace(p_rad_s=400 * DEG, q_rad_s=-400 * DEG, r_rad_s=100 * DEG, ax_m_s2=3 * G, az_m_s2=-3 * G)
    cfg = MPU6050._replace(gyro_fs_dps=250, accel_fs_g=2)  # with all its errors on
    for s in run(ImuModel(cfg, seed=5), 50, spin):
        assert s.gyro_x / DEG == pytest.approx(32767 / 131.0)
        assert s.gyro_y / DEG == pytest.approx(-32768 / 131.0)
        assert s.gyro_z / DEG == pytest.approx(100.0, rel=0.05)  # in range: not clipped
        assert s.accel_x / G == pytest.approx(32767 / 16384.0)
        assert s.accel_z / G == pytest.approx(-32768 / 16384.0)
    wider = run(ImuModel(cfg._replace(gyro_fs_dps=500, accel_fs_g=4), seed=5), 50, spin)
    assert statistics.fmean(s.gyro_x for s in wider) / DEG == pytest.approx(400.0, rel=0.05)
    assert statistics.fmean(s.accel_x for s in wider) / G == pytest.approx(3.0, rel=0.05)


def test_dlpf_step_response_is_first_order_at_the_sample_rate():
    cfg = MPU6050.ideal()._replace(dlpf_hz=20.0)
    a = math.exp(-2 * math.pi * 20.0 * DT)
    model = ImuModel(cfg, seed=0)
    run(model, 10)
    outs = [model.sample(REST._replace(timestamp_s=(10 + k) * DT, p_rad_s=1.0)).gyro_x for k in range(30)]
    for k, v in enumerate(outs):
        assert v == pytest.approx(1.0 - a ** (k + 1), abs=1e-12)
    # About 1 / (2 pi f_c) to reach 63 %: 8 ms at 20 Hz, two samples at 250 Hz.
    assert outs[0] < 0.63 < outs[2]


def test_turn_on_bias_is_drawn_per_seed_within_about_one_deg_s():
    gyro = []
    accel = []
    for seed in range(200):
        m = ImuModel(MPU6050, seed)
        gyro.extend(b / DEG for b in m.gyro_bias_rad_s)
        accel.extend(b / G * 1e3 for b in m.accel_bias_m_s2)
        assert all(0.97 <= s <= 1.03 for s in m.scale_factors)
    assert max(abs(b) for b in gyro) <= 1.0
    assert 0.35 < statistics.pstdev(gyro) < 0.55  # sigma 0.5 clamped at 2 sigma: ~0.47
    assert max(abs(b) for b in accel) <= 40.0
    assert 14.0 < statistics.pstdev(accel) < 22.0  # sigma 20 mg clamped: ~19
    assert len({round(b, 9) for b in gyro}) > 0.9 * len(gyro)  # all differ but the ~5 % clamped


def test_gyro_bias_is_in_the_output_and_nearly_constant():
    model = ImuModel(MPU6050, seed=2)
    bias = [b / DEG for b in model.gyro_bias_rad_s]
    assert max(abs(b) for b in bias) > 0.1
    samples = run(model, 250 * 60)
    first = samples[: 250 * 2]
    last = samples[-250 * 2 :]
    for axis, b in zip(("gyro_x", "gyro_y", "gyro_z"), bias, strict=True):
        m0 = statistics.fmean(getattr(s, axis) for s in first) / DEG
        m1 = statistics.fmean(getattr(s, axis) for s in last) / DEG
        assert m0 == pytest.approx(b, abs=0.01)
        # 0.001 deg/s/sqrt(s) for a minute: a few thousandths; the bias is 100x that.
        assert abs(m1 - m0) < 0.03


def test_bias_random_walk_grows_with_sqrt_time():
    walk = 0.05  # deg/s/sqrt(s): exaggerated so 20 s shows it over the noise
    cfg = MPU6050._replace(gyro_bias_walk_dps_rt_s=walk)
    diffs = []
    for seed in range(30):
        samples = run(ImuModel(cfg, seed), 250 * 20)
        for axis in ("gyro_x", "gyro_y", "gyro_z"):
            m0 = statistics.fmean(getattr(s, axis) for s in samples[:250]) / DEG
            m1 = statistics.fmean(getattr(s, axis) for s in samples[-250:]) / DEG
            diffs.append(m1 - m0)
    expect = walk * math.sqrt(19.0)  # the two one-second windows are 19 s apart
    assert math.sqrt(statistics.fmean(d * d for d in diffs)) == pytest.approx(expect, rel=0.25)


def test_scale_factor_error_shows_in_the_reading():
    model = ImuModel(MPU6050, seed=4)
    sf = model.scale_factors
    bias = model.gyro_bias_rad_s
    turning = REST._replace(p_rad_s=100 * DEG, q_rad_s=100 * DEG, r_rad_s=100 * DEG)
    samples = run(model, 500, turning)
    for i, axis in enumerate(("gyro_x", "gyro_y", "gyro_z")):
        mean = statistics.fmean(getattr(s, axis) for s in samples)
        assert mean == pytest.approx(100 * DEG * sf[i] + bias[i], abs=0.01 * DEG)
    assert max(abs(s - 1.0) for s in sf[:3]) > 0.003


def test_imu_temperature_is_constant_plus_noise():
    temps = [s.temperature_c for s in run(ImuModel(MPU6050, seed=1), 2000)]
    assert statistics.fmean(temps) == pytest.approx(25.0, abs=0.01)
    assert statistics.stdev(temps) == pytest.approx(0.05, rel=0.15)


def test_imu_config_is_validated():
    with pytest.raises(ValueError):
        ImuModel(MPU6050._replace(gyro_fs_dps=300))
    with pytest.raises(ValueError):
        ImuModel(MPU6050._replace(accel_fs_g=3))
    with pytest.raises(ValueError):
        ImuModel(MPU6050._replace(rate_hz=0.0))


# --- magnetometer -------------------------------------------------------------------------------------


def test_ideal_mag_rotates_the_earth_field_into_the_body():
    m = MagModel(MAG_ZURICH.ideal(), seed=0)
    n, e, d = 0.21, 0.01, 0.43
    level = m.sample(REST)
    assert (level.x_ga, level.y_ga, level.z_ga) == pytest.approx((n, e, d), abs=1e-12)
    east = MagModel(MAG_ZURICH.ideal()).sample(yawed(REST, math.pi / 2))  # nose east
    assert (east.x_ga, east.y_ga, east.z_ga) == pytest.approx((e, -n, d), abs=1e-12)
    # Rolled upside down about the nose: body y points west, z up.
    inverted = REST._replace(qw=0.0, qx=1.0, roll_rad=math.pi)
    inv = MagModel(MAG_ZURICH.ideal()).sample(inverted)
    assert (inv.x_ga, inv.y_ga, inv.z_ga) == pytest.approx((n, -e, -d), abs=1e-12)
    # Any attitude keeps the magnitude.
    q = (0.8, 0.2, -0.3, 0.4)
    qn = math.sqrt(sum(c * c for c in q))
    w, x, y, z = (c / qn for c in q)
    tilted = MagModel(MAG_ZURICH.ideal()).sample(REST._replace(qw=w, qx=x, qy=y, qz=z))
    assert math.hypot(tilted.x_ga, tilted.y_ga, tilted.z_ga) == pytest.approx(math.hypot(n, e, d), rel=1e-12)


def test_noisy_mag_has_hard_iron_and_noise_and_still_rotates():
    model = MagModel(MAG_ZURICH, seed=9)
    hx, hy, hz = model.hard_iron_ga
    assert 0.0 < max(abs(hx), abs(hy), abs(hz)) < 0.08
    level = run(model, 2000, dt=0.01)
    model.reset()
    east = run(model, 2000, yawed(REST, math.pi / 2), dt=0.01)
    mean = lambda xs, f: statistics.fmean(f(s) for s in xs)  # noqa: E731
    assert mean(level, lambda s: s.x_ga) - hx == pytest.approx(0.21, abs=0.001)
    assert mean(level, lambda s: s.y_ga) - hy == pytest.approx(0.01, abs=0.001)
    assert mean(east, lambda s: s.x_ga) - hx == pytest.approx(0.01, abs=0.001)
    assert mean(east, lambda s: s.y_ga) - hy == pytest.approx(-0.21, abs=0.001)
    assert mean(east, lambda s: s.z_ga) - hz == pytest.approx(0.43, abs=0.001)
    assert statistics.stdev(s.z_ga for s in level) == pytest.approx(0.003, rel=0.1)


# --- barometer ----------------------------------------------------------------------------------------


def test_isa_matches_the_standard_table():
    assert isa_pressure_pa(0.0) == pytest.approx(101325.0)
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=5.0)
    assert isa_pressure_pa(5000.0) == pytest.approx(54019.9, abs=20.0)
    for alt in (-100.0, 0.0, 400.0, 3000.0):
        assert isa_altitude_m(isa_pressure_pa(alt)) == pytest.approx(alt, abs=1e-6)


def test_baro_tracks_true_altitude_with_its_noise():
    model = BaroModel(BaroConfig(), seed=6, origin_alt_m=400.0)
    errs = []
    for k in range(3000):  # 60 s at 50 Hz: climb to 30 m and back
        t = k * 0.02
        z = -30.0 * math.sin(math.pi * t / 60.0)
        s = model.sample(REST._replace(timestamp_s=t, z_m=z))
        assert s.pressure_pa == pytest.approx(isa_pressure_pa(s.alt_m), rel=1e-12)
        errs.append(s.alt_m - (400.0 - z))
    assert max(abs(e) for e in errs) < 1.5
    # White part from successive differences (the slow drift cancels in them).
    white = statistics.stdev(b - a for a, b in zip(errs, errs[1:], strict=False)) / math.sqrt(2)
    assert white == pytest.approx(0.2, rel=0.1)
    s = model.sample(REST._replace(timestamp_s=100.0))
    assert s.temperature_c == pytest.approx(15.0 - 0.0065 * 400.0, abs=1e-9)


def test_baro_drift_is_a_slow_random_walk():
    ends = []
    for seed in range(200):
        # 5 Hz keeps it quick: the walk's variance per second does not depend on the rate.
        model = BaroModel(BaroConfig(rate_hz=5.0, noise_m=0.0, drift_m_rt_s=0.01), seed=seed)
        run(model, 500, dt=0.2)  # 100 s
        ends.append(model.drift_m)
    assert math.sqrt(statistics.fmean(d * d for d in ends)) == pytest.approx(0.01 * math.sqrt(100.0), rel=0.2)


# --- position: GPS and motion capture -----------------------------------------------------------------


def test_gps_error_magnitude_and_correlation_time():
    tau_fixes = round(GPS.gm_tau_s * GPS.rate_hz)
    errs_h, errs_v, ac_num, ac_den = [], [], 0.0, 0.0
    for seed in range(24):
        model = PositionModel(GPS, seed)
        fixes = run(model, 6000, dt=0.1)  # 600 s of 10 Hz calls
        ex = [f.x_m for f in fixes]
        ey = [f.y_m for f in fixes]
        errs_h += ex + ey
        errs_v += [f.z_m for f in fixes]
        for e in (ex, ey):
            ac_num += sum(a * b for a, b in zip(e, e[tau_fixes:], strict=False)) / (len(e) - tau_fixes)
            ac_den += sum(a * a for a in e) / len(e)
    rms = lambda xs: math.sqrt(statistics.fmean(x * x for x in xs))  # noqa: E731  (the truth is zero)
    assert rms(errs_h) == pytest.approx(math.hypot(0.6, 0.1), rel=0.15)
    assert rms(errs_v) == pytest.approx(math.hypot(1.5, 0.2), rel=0.15)
    # Autocorrelation one time constant apart: 1/e of the Gauss-Markov part.
    expect = math.exp(-1.0) * 0.6**2 / (0.6**2 + 0.1**2)
    assert ac_num / ac_den == pytest.approx(expect, abs=0.12)


def test_gps_delay_measured_from_a_step_in_truth():
    suite = SensorSuite(seed=1, position_profile="gps")
    step_t = 5.0
    arrivals = []
    t = 0.0
    for _ in range(250 * 8):
        x = 10.0 if t >= step_t - 1e-9 else 0.0
        fix = suite.sample(REST._replace(timestamp_s=t, x_m=x)).position
        if fix is not None:
            arrivals.append((t, fix))
        t += DT
    for published, fix in arrivals:
        assert GPS.delay_s - 1e-6 <= published - fix.timestamp_s < GPS.delay_s + DT
    first = next((p, f) for p, f in arrivals if f.x_m > 5.0)
    before = [f for p, f in arrivals if p < first[0]]
    assert all(f.x_m < 5.0 for f in before)
    assert before[-1].timestamp_s < step_t - 1e-6 < first[1].timestamp_s
    measured = first[0] - step_t
    assert GPS.delay_s - 1e-6 <= measured < GPS.delay_s + 1.0 / GPS.rate_hz + DT


def test_gps_velocity_and_reported_accuracy():
    moving = REST._replace(vx_m_s=2.0, vy_m_s=-1.0, vz_m_s=0.5)
    fixes = run(PositionModel(GPS, seed=3), 3000, moving, dt=0.1)
    assert statistics.stdev(f.vx_m_s for f in fixes) == pytest.approx(0.1, rel=0.1)
    assert statistics.fmean(f.vx_m_s for f in fixes) == pytest.approx(2.0, abs=0.01)
    assert statistics.stdev(f.vz_m_s for f in fixes) == pytest.approx(0.15, rel=0.1)
    sats = [f.num_sats for f in fixes]
    assert 4 <= min(sats) < max(sats) <= 22
    assert 10 < statistics.fmean(sats) < 18
    for f in fixes:
        assert 0.35 < f.h_acc_m < 1.3
        assert 0.9 < f.v_acc_m < 3.0
        assert f.v_acc_m > f.h_acc_m


def test_mocap_is_centimetre_white_noise_without_delay_or_velocity():
    truth = REST._replace(x_m=1.0, y_m=-2.0, z_m=-1.5)
    fixes = run(PositionModel(MOCAP, seed=2), 5000, truth, dt=0.01)
    for axis, true in (("x_m", 1.0), ("y_m", -2.0), ("z_m", -1.5)):
        xs = [getattr(f, axis) for f in fixes]
        assert statistics.fmean(xs) == pytest.approx(true, abs=0.002)
        assert statistics.stdev(xs) == pytest.approx(0.02, rel=0.1)
        assert abs(lag_corr(xs, 1)) < 0.05
    assert [f.timestamp_s for f in fixes] == pytest.approx([k * 0.01 for k in range(5000)])
    f = fixes[0]
    assert math.isnan(f.vx_m_s) and math.isnan(f.vy_m_s) and math.isnan(f.vz_m_s)
    assert (f.h_acc_m, f.v_acc_m, f.num_sats) == (0.02, 0.02, 0)


# --- the suite: rates, ideal, determinism -------------------------------------------------------------


def count_over(suite: SensorSuite, seconds: float, tick_hz: float = 250.0) -> tuple[list[int], list[list[float]]]:
    counts = [0, 0, 0, 0]
    times: list[list[float]] = [[], [], [], []]
    t = 0.0
    for _ in range(round(seconds * tick_hz)):
        for i, msg in enumerate(suite.sample(REST._replace(timestamp_s=t))):
            if msg is not None:
                counts[i] += 1
                times[i].append(t)
        t += 1.0 / tick_hz  # summed, as a clock would: the schedule must tolerate the rounding
    return counts, times


def test_rates_are_honoured_per_simulated_second():
    counts, times = count_over(SensorSuite(seed=0), 10.0)
    assert counts == [2500, 1000, 500, 1000]
    # 100 Hz from a 250 Hz tick: alternately two and three ticks apart.
    gaps = {round((b - a) / DT) for a, b in zip(times[1], times[1][1:], strict=False)}
    assert gaps == {2, 3}
    assert {round((b - a) / DT) for a, b in zip(times[2], times[2][1:], strict=False)} == {5}

    counts, _ = count_over(SensorSuite(seed=0, imu_hz=125.0, position_profile="gps"), 10.0)
    assert counts[0] == 1250
    assert counts[3] == pytest.approx(100, abs=2)  # 10 Hz, the first after the 0.15 s delay

    counts, _ = count_over(SensorSuite(seed=0, imu_hz=1000.0), 2.0)
    assert counts[0] == 500  # a model cannot emit faster than it is called


def test_ideal_suite_reports_the_truth():
    suite = SensorSuite(seed=5, ideal=True, origin_alt_m=400.0)
    truth = yawed(REST, 0.3)._replace(
        timestamp_s=0.0, x_m=1.0, y_m=2.0, z_m=-3.0, p_rad_s=0.1, q_rad_s=-0.2, r_rad_s=0.3,
        ax_m_s2=0.5, ay_m_s2=-0.4, az_m_s2=-9.0,
    )  # fmt: skip
    imu, mag, baro, pos = suite.sample(truth)
    assert (imu.gyro_x, imu.gyro_y, imu.gyro_z) == pytest.approx((0.1, -0.2, 0.3), abs=1e-12)
    assert (imu.accel_x, imu.accel_y, imu.accel_z) == pytest.approx((0.5, -0.4, -9.0), abs=1e-12)
    c, s = math.cos(0.3), math.sin(0.3)
    assert (mag.x_ga, mag.y_ga) == pytest.approx((0.21 * c + 0.01 * s, -0.21 * s + 0.01 * c), abs=1e-12)
    assert baro.alt_m == pytest.approx(403.0, abs=1e-6)
    assert (pos.x_m, pos.y_m, pos.z_m) == (1.0, 2.0, -3.0)


def _trace(suite: SensorSuite, n: int = 1500) -> list[str]:
    out = []
    for k in range(n):
        t = k * DT
        truth = yawed(REST, 0.2 * math.sin(t))._replace(timestamp_s=t, x_m=math.sin(0.5 * t), p_rad_s=0.3 * math.cos(t))
        out.append(repr(tuple(suite.sample(truth))))
    return out


@pytest.mark.parametrize("profile", ["mocap", "gps"])
def test_one_seed_gives_identical_output_and_another_seed_differs(profile):
    a = _trace(SensorSuite(seed=42, position_profile=profile))
    b = _trace(SensorSuite(seed=42, position_profile=profile))
    c = _trace(SensorSuite(seed=43, position_profile=profile))
    assert a == b
    assert sum(x != y for x, y in zip(a, c, strict=False)) > 0.99 * len(a)
    suite = SensorSuite(seed=42, position_profile=profile)
    _trace(suite, 300)
    suite.reset()
    assert _trace(suite) == a


def test_each_sensor_has_its_own_stream():
    # Changing the position sensor must not shift the IMU, magnetometer or barometer draws.
    def imu_mag_baro(profile):
        suite = SensorSuite(seed=8, position_profile=profile)
        return [repr(tuple(suite.sample(REST._replace(timestamp_s=k * DT)))[:3]) for k in range(500)]

    assert imu_mag_baro("mocap") == imu_mag_baro("gps")
    # A model alone with the same seed replays the suite's stream for that sensor.
    suite = SensorSuite(seed=8)
    alone = MagModel(MAG_ZURICH, seed=8)
    for k in range(200):
        truth = REST._replace(timestamp_s=k * DT)
        mag = suite.sample(truth).mag
        assert mag == alone.sample(truth)


def test_suite_refuses_bad_arguments():
    with pytest.raises(ValueError):
        SensorSuite(seed=0, position_profile="rtk")
    with pytest.raises(ValueError):
        SensorSuite(seed=-1)
