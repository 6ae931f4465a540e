"""Position estimator: convergence, tracking with mocap-like and GPS-like fixes, delay compensation,
the baro offset, validity timeouts, refusals."""

from __future__ import annotations

import math
import random

import pytest

from autopilot.core.messages import BaroSample, PositionFix
from autopilot.estimation.position import HGT_BARO, HGT_GNSS, HGT_VISION, REF_BARO, REF_FIX, G, PositionEstimator

IMU_DT = 0.004


def quat(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def to_body(q, v):
    """R^T v for a body->NED quaternion."""
    w, x, y, z = q
    # Rotating by the conjugate: the same formula as the estimator's, with the vector part negated.
    x, y, z = -x, -y, -z
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + y * tz - z * ty, v[1] + w * ty + z * tx - x * tz, v[2] + w * tz + x * ty - y * tx)


def hover(p0):
    def traj(t):
        return p0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return traj


def circle(radius=2.0, omega=1.0, z0=-2.0, z_amp=0.5, z_omega=0.7):
    """A horizontal circle at radius*omega m/s with a vertical bob: (p, v, a) in NED."""
    def traj(t):
        c, s = math.cos(omega * t), math.sin(omega * t)
        cz, sz = math.cos(z_omega * t), math.sin(z_omega * t)
        return ((radius * c, radius * s, z0 + z_amp * sz),
                (-radius * omega * s, radius * omega * c, z_amp * z_omega * cz),
                (-radius * omega**2 * c, -radius * omega**2 * s, -z_amp * z_omega**2 * sz))
    return traj


class Run:
    """A synthetic flight: IMU at 250 Hz, fixes at their own rate and delay, optional baro."""

    def __init__(self, est, traj, rng, acc_noise=0.2, acc_bias=(0.0, 0.0, 0.0)):
        self.est, self.traj, self.rng = est, traj, rng
        self.acc_noise, self.acc_bias = acc_noise, acc_bias
        self.t = 0.0
        self.pending = []  # (arrival time, fix), in arrival order

    def attitude(self, t):
        # A gentle wobble about a fixed heading, so the body-to-NED rotation is exercised.
        return quat(0.1 * math.sin(0.9 * t), -0.08 * math.cos(0.6 * t), 0.6)

    def fly(self, duration, fix_dt=None, delay=0.0, sigma=0.02, stamp_at_arrival=False, gps_error=None,
            vel_sigma=None, baro=None, on_step=None, sats=0):
        """``gps_error`` (sigma, tau): a correlated Gauss-Markov error added to each fix; ``baro(t, z)``
        gives an altitude to send every 20 ms; ``on_step(t, truth, out)`` is called every IMU tick."""
        rng = self.rng
        next_fix = self.t + fix_dt if fix_dt else math.inf
        next_baro = self.t
        err = [0.0, 0.0, 0.0]
        end = self.t + duration
        while self.t < end - 1e-9:
            t = self.t = self.t + IMU_DT
            p, v, a = self.traj(t)
            q = self.attitude(t)
            f = to_body(q, (a[0], a[1], a[2] - G))
            f = tuple(fi + bi + rng.gauss(0.0, self.acc_noise) for fi, bi in zip(f, self.acc_bias, strict=True))
            self.est.predict(t, *f, q, IMU_DT)
            while next_fix <= t:
                tv = next_fix
                pv, vv, _ = self.traj(tv)
                if gps_error:
                    s, tau = gps_error
                    k = math.exp(-fix_dt / tau)
                    err = [k * e + s * math.sqrt(1 - k * k) * rng.gauss(0, 1) for e in err]
                meas = [pi + ei + rng.gauss(0.0, sigma) for pi, ei in zip(pv, err, strict=True)]
                vel = [vi + rng.gauss(0.0, vel_sigma) for vi in vv] if vel_sigma else [math.nan] * 3
                stamp = tv + delay if stamp_at_arrival else tv
                fix = PositionFix(stamp, *meas, *vel, h_acc_m=max(sigma, gps_error[0] if gps_error else 0.0),
                                  v_acc_m=max(sigma, gps_error[0] if gps_error else 0.0), num_sats=sats)
                self.pending.append((tv + delay, fix))
                next_fix += fix_dt
            while self.pending and self.pending[0][0] <= t + 1e-9:
                self.est.fuse_position(self.pending.pop(0)[1], t)
            if baro and next_baro <= t:
                self.est.fuse_baro(BaroSample(t, 101325.0, baro(t, p[2])), t)
                next_baro += 0.02
            if on_step:
                on_step(t, (p, v), self.est.output(t))


def rms(values):
    return math.sqrt(sum(v * v for v in values) / len(values))


def dist(a, b):
    return math.sqrt(sum((u - w) ** 2 for u, w in zip(a, b, strict=True)))


def out_pos(o):
    return (o.x_m, o.y_m, o.z_m)


def out_vel(o):
    return (o.vx_m_s, o.vy_m_s, o.vz_m_s)


# --- convergence and tracking --------------------------------------------------------------------


def test_converges_to_a_constant_position():
    est = PositionEstimator()
    run = Run(est, hover((1.0, -2.0, -3.0)), random.Random(1))
    run.fly(2.0, fix_dt=0.01, sigma=0.02)
    outs = []
    run.fly(2.0, fix_dt=0.01, sigma=0.02, on_step=lambda t, truth, o: outs.append(o))
    assert all(o.xy_valid and o.z_valid for o in outs)
    # No offset left (the mean) and the noise well under a single fix's (the filter's sigma is ~8 mm).
    for axis, true in zip(("x_m", "y_m", "z_m"), (1.0, -2.0, -3.0), strict=True):
        values = [getattr(o, axis) for o in outs]
        assert sum(values) / len(values) == pytest.approx(true, abs=0.005)
        assert rms([v - true for v in values]) < 0.012
    assert rms([dist(out_vel(o), (0.0, 0.0, 0.0)) for o in outs]) < 0.12
    # At rest the output acceleration is about zero: gravity is taken out, not left in.
    o = outs[-1]
    assert dist((o.ax_m_s2, o.ay_m_s2, o.az_m_s2), (0.0, 0.0, 0.0)) < 1.0


def test_tracks_a_circle_from_noisy_mocap_with_a_good_velocity():
    est = PositionEstimator()
    run = Run(est, circle(), random.Random(2))
    pos_err, vel_err = [], []

    def log(t, truth, o):
        if t > 2.0:
            pos_err.append(dist(out_pos(o), truth[0]))
            vel_err.append(dist(out_vel(o), truth[1]))

    run.fly(12.0, fix_dt=0.01, delay=0.01, sigma=0.02, on_step=log)
    # Better than a single fix (2 cm per axis, 3.5 cm in 3-D) ...
    assert rms(pos_err) < 0.02
    assert max(pos_err) < 0.06
    # ... and a velocity that differencing the fixes (~3 m/s of noise at 100 Hz) could not give.
    assert rms(vel_err) < 0.15


def test_learns_the_accelerometer_bias():
    est = PositionEstimator()
    bias = (0.15, -0.1, 0.25)
    run = Run(est, hover((0.0, 0.0, -1.0)), random.Random(3), acc_bias=bias)
    q = quat(0.05, -0.03, 0.6)
    run.attitude = lambda t: q  # held still, so the body bias is a constant NED bias
    run.fly(20.0, fix_dt=0.01, sigma=0.02)
    w, x, y, z = q
    expected = to_body((w, -x, -y, -z), bias)  # R b
    assert est.accel_bias == pytest.approx(expected, abs=0.04)
    o = est.output(run.t)
    assert dist((o.ax_m_s2, o.ay_m_s2, o.az_m_s2), (0.0, 0.0, 0.0)) < 0.8


# --- delayed fixes -------------------------------------------------------------------------------


def _gps_run(stamp_at_arrival, pos_delay=0.0, seed=4):
    est = PositionEstimator(pos_delay_s=pos_delay, vel_noise=0.1)
    run = Run(est, circle(radius=5.0, omega=1.0), random.Random(seed))
    err = []

    def log(t, truth, o):
        if t > 3.0:
            err.append(dist(out_pos(o)[:2], truth[0][:2]))

    run.fly(20.0, fix_dt=0.2, delay=0.2, sigma=0.05, gps_error=(0.3, 5.0), vel_sigma=0.1,
            stamp_at_arrival=stamp_at_arrival, on_step=log)
    return rms(err), est


def test_delayed_gps_fixes_are_compensated():
    # 5 m/s around a circle, fixes at 5 Hz that are 0.2 s old when they arrive.
    compensated, est = _gps_run(stamp_at_arrival=False)
    naive, _ = _gps_run(stamp_at_arrival=True)
    assert est.late == 0
    # Treating the fix as current lags the vehicle by ~1 m; using its timestamp leaves the GPS error.
    assert naive > 0.6
    assert compensated < 0.5 * naive
    # What is left is about the GPS's own correlated error (0.3 m per axis, 0.42 m horizontally).
    assert compensated < 0.6


def test_pos_delay_parameter_covers_a_delay_the_timestamps_do_not_show():
    stamped_late, _ = _gps_run(stamp_at_arrival=True, pos_delay=0.2)
    compensated, _ = _gps_run(stamp_at_arrival=False)
    assert stamped_late == pytest.approx(compensated, rel=0.05)


def test_a_fix_older_than_the_history_is_refused():
    est = PositionEstimator(history_s=0.5)
    run = Run(est, hover((0.0, 0.0, 0.0)), random.Random(5))
    run.fly(1.0)
    assert est.fuse_position(PositionFix(run.t - 0.8, 1.0, 1.0, 1.0), run.t) is False
    assert est.late == 1 and not est.output(run.t).xy_valid


# --- barometer -----------------------------------------------------------------------------------


def test_baro_offset_is_learned_and_carries_altitude_when_fixes_stop():
    # Vision (these fixes have no satellites) as the height reference: the baro aids through its offset.
    rng = random.Random(6)
    est = PositionEstimator(baro_noise=0.3, hgt_ref=HGT_VISION)

    def baro(t, z):
        return 432.0 - z + 0.002 * t + rng.gauss(0.0, 0.3)  # offset 432 m, drifting 2 mm/s

    def climb(t):
        z = -1.0 if t < 10.0 else -1.0 - 0.5 * (t - 10.0)  # climbs 0.5 m/s from t = 10 s
        return (0.5, 0.5, max(z, -4.0)), (0.0, 0.0, -0.5 if 10.0 <= t < 16.0 else 0.0), (0.0, 0.0, 0.0)

    run = Run(est, climb, rng, acc_noise=0.1)
    run.fly(10.0, fix_dt=0.01, sigma=0.02, baro=baro)
    assert est.baro_offset == pytest.approx(432.0 + 0.02, abs=0.15)
    # Fixes stop; the vehicle climbs 3 m on accelerometer and baro alone.
    errs = []
    run.fly(10.0, baro=baro, on_step=lambda t, truth, o: errs.append(o.z_m - truth[0][2]))
    o = est.output(run.t)
    assert not o.xy_valid and o.z_valid
    assert o.z_m == pytest.approx(-4.0, abs=0.35)
    assert max(abs(e) for e in errs) < 0.6


def test_baro_alone_gives_altitude_relative_to_the_start():
    rng = random.Random(7)
    est = PositionEstimator()

    def baro(t, z):
        return 1200.0 - z + rng.gauss(0.0, 0.3)

    run = Run(est, lambda t: ((0.0, 0.0, -0.3 * t), (0.0, 0.0, -0.3), (0.0, 0.0, 0.0)), rng, acc_noise=0.1)
    est.reset()
    run.fly(10.0, baro=baro)
    o = est.output(run.t)
    assert o.z_valid and not o.xy_valid
    # It started at z = 0 (the truth was at 0 then too) and climbed 3 m.
    assert o.z_m == pytest.approx(-3.0, abs=0.4)
    assert o.vz_m_s == pytest.approx(-0.3, abs=0.15)


def test_baro_reference_keeps_a_wandering_gnss_height_out_of_the_altitude():
    """EKF2_HGT_REF=0: a GNSS height wandering by metres goes into its bias; z stays on the baro. With
    EKF2_HGT_REF=1 the same flight's z follows the GNSS (honest GNSS referencing)."""
    worst = {}
    for ref in (HGT_BARO, HGT_GNSS):
        rng = random.Random(11)
        est = PositionEstimator(hgt_ref=ref, baro_noise=0.3)
        errs = []
        run = Run(est, hover((0.0, 0.0, -2.0)), rng, acc_noise=0.1)
        run.fly(60.0, fix_dt=0.1, sigma=0.2, gps_error=(1.5, 30.0), sats=12,
                baro=lambda t, z, rng=rng: 432.0 - z + rng.gauss(0.0, 0.3),
                on_step=lambda t, truth, o, errs=errs: errs.append(o.z_m - truth[0][2]) if t > 5.0 else None)
        # The baro reference's frame is where the vehicle was at the first samples (2 m up here).
        worst[ref] = rms([e - (2.0 if ref == HGT_BARO else 0.0) for e in errs])
        assert est.reference == (REF_BARO if ref == HGT_BARO else REF_FIX)
    assert worst[HGT_BARO] < 0.15, worst  # 0.087
    assert worst[HGT_GNSS] > 0.3, worst  # 0.495: the GNSS error itself


def test_baro_reference_frame_starts_at_zero_and_the_fix_bias_takes_the_difference():
    rng = random.Random(12)
    est = PositionEstimator(hgt_ref=HGT_BARO, baro_noise=0.3)
    run = Run(est, hover((0.0, 0.0, 0.0)), rng, acc_noise=0.1)
    run.fly(20.0, fix_dt=0.1, sigma=0.05, sats=12, baro=lambda t, z: 432.0 - z + rng.gauss(0.0, 0.3),
            gps_error=None)
    # A fix 0.8 m off from the start: its bias says so, z does not.
    est2 = shifted_fixes(PositionEstimator(hgt_ref=HGT_BARO, baro_noise=0.3), 0.8)
    run2 = Run(est2, hover((0.0, 0.0, 0.0)), rng, acc_noise=0.1)
    run2.fly(20.0, fix_dt=0.1, sigma=0.05, sats=12, baro=lambda t, z: 432.0 - z + rng.gauss(0.0, 0.3))
    assert abs(est.output(run.t).z_m) < 0.25 and abs(est2.output(run2.t).z_m) < 0.25
    assert est2.fix_height_bias == pytest.approx(0.8, abs=0.1)
    assert est2.baro_offset == pytest.approx(432.0, abs=0.1)


@pytest.mark.parametrize("ref, use_baro, sats, expected", [
    (HGT_BARO, True, 0, REF_BARO), (HGT_BARO, False, 0, REF_FIX),
    (HGT_GNSS, True, 12, REF_FIX), (HGT_GNSS, True, 0, REF_BARO),  # no GNSS: PX4's next is the baro
    (HGT_VISION, True, 0, REF_FIX), (HGT_VISION, True, 12, REF_BARO),  # no vision: range (none), then baro
])
def test_the_reference_falls_back_in_px4s_order(ref, use_baro, sats, expected):
    rng = random.Random(13)
    est = PositionEstimator(hgt_ref=ref, use_baro=use_baro)
    Run(est, hover((0.0, 0.0, -1.0)), rng).fly(3.0, fix_dt=0.1, sigma=0.05, sats=sats,
                                                 baro=lambda t, z: 100.0 - z + rng.gauss(0.0, 0.2))
    assert est.reference == expected
    assert est.output(3.0).z_valid


def shifted_fixes(est, dz):
    """``est`` hearing every fix ``dz`` metres lower than it is (a GNSS height error)."""
    fuse = est.fuse_position
    est.fuse_position = lambda fix, now: fuse(fix._replace(z_m=fix.z_m + dz), now)
    return est


def test_a_lost_baro_hands_the_reference_to_the_fix_and_takes_it_back_without_a_jump():
    """A reset to the fix's height would jump 1 m: a switch keeps the frame."""
    rng = random.Random(14)
    est = shifted_fixes(PositionEstimator(hgt_ref=HGT_BARO, baro_noise=0.3), 1.0)
    run = Run(est, hover((0.0, 0.0, 0.0)), rng, acc_noise=0.1)

    def baro(t, z):
        return 432.0 - z + rng.gauss(0.0, 0.3)

    errs = []
    run.fly(10.0, fix_dt=0.1, sigma=0.05, sats=12, baro=baro)
    assert est.reference == REF_BARO
    run.fly(5.0, fix_dt=0.1, sigma=0.05, sats=12, on_step=lambda t, truth, o: errs.append(o.z_m))
    assert est.reference == REF_FIX
    run.fly(5.0, fix_dt=0.1, sigma=0.05, sats=12, baro=baro, on_step=lambda t, truth, o: errs.append(o.z_m))
    assert est.reference == REF_BARO
    assert max(abs(e) for e in errs) < 0.4


def test_with_the_baro_as_reference_z_is_valid_once_its_origin_is_averaged():
    rng = random.Random(15)
    est = PositionEstimator(hgt_ref=HGT_BARO, origin_s=0.5)
    run = Run(est, hover((0.0, 0.0, 0.0)), rng, acc_noise=0.1)
    run.fly(0.4, fix_dt=0.1, sigma=0.05, sats=12, baro=lambda t, z: 300.0 - z + rng.gauss(0.0, 0.2))
    assert est.reference == REF_BARO and not est.output(run.t).z_valid  # fixes wait for the origin too
    run.fly(0.3, fix_dt=0.1, sigma=0.05, sats=12, baro=lambda t, z: 300.0 - z + rng.gauss(0.0, 0.2))
    o = est.output(run.t)
    assert o.z_valid and abs(o.z_m) < 0.15
    assert est.baro_offset == pytest.approx(300.0, abs=0.15)  # the mean of 25 samples, not one


def test_a_range_height_reference_is_refused():
    est = PositionEstimator()
    with pytest.raises(ValueError):
        est.configure(0.35, 0.01, 0.0, 0.5, 0.0, True, hgt_ref=2)
    assert est.hgt_ref == HGT_BARO


def test_baro_is_ignored_when_disabled():
    est = PositionEstimator(use_baro=False)
    Run(est, hover((0.0, 0.0, 0.0)), random.Random(8)).fly(0.1)
    assert est.fuse_baro(BaroSample(0.1, 101325.0, 50.0), 0.1) is False
    assert not est.output(0.1).z_valid


# --- validity, gating, refusals ------------------------------------------------------------------


def test_validity_follows_the_fixes_and_times_out():
    est = PositionEstimator(timeout_s=0.5)
    run = Run(est, hover((3.0, 4.0, -1.0)), random.Random(9))
    run.fly(0.5)
    o = est.output(run.t)
    assert not o.xy_valid and not o.z_valid
    run.fly(1.0, fix_dt=0.01)
    assert est.output(run.t).xy_valid and est.output(run.t).z_valid
    t_last = run.t
    run.fly(0.4)
    assert est.output(run.t).xy_valid  # 0.4 s without fixes: still within the timeout
    run.fly(0.2)
    o = est.output(run.t)
    assert run.t - t_last > 0.5 and not o.xy_valid and not o.z_valid


def test_a_glitch_is_gated_and_fixes_that_stay_moved_are_reset_onto_after_est_fix_reset_s():
    est = PositionEstimator(timeout_s=0.5, reset_s=1.0, reset_m=20.0)
    run = Run(est, hover((0.0, 0.0, -1.0)), random.Random(10))
    run.fly(2.0, fix_dt=0.01)
    t = run.t
    # A glitch 3 m away: refused by the gate, estimate unmoved; the next good fix is taken again.
    assert est.fuse_position(PositionFix(t, 3.0, 0.0, -1.0), t) is True  # y and z still fit
    assert est.rejected == 1
    assert est.output(t).x_m == pytest.approx(0.0, abs=0.02)
    run.fly(0.1, fix_dt=0.01)
    assert est.rejected == 1 and est.resets == 0
    # The fixes move by 3 m and stay there (a moved mocap origin, a GPS that jumped): refused while the estimate
    # dead-reckons, still valid (PX4's EKF2 does the same up to its reset timeout) ...
    run.traj = hover((3.0, 0.0, -1.0))
    run.fly(0.9, fix_dt=0.01)
    o = est.output(run.t)
    assert est.rejected >= 80 and est.resets == 0
    assert o.xy_valid and o.x_m == pytest.approx(0.0, abs=0.1)
    # ... then, refused for reset_s, the estimate is reset onto them (before: declared failed for the flight).
    run.fly(0.2, fix_dt=0.01)
    o = est.output(run.t)
    assert est.resets == 1 and est.failures == {}
    assert o.xy_valid and o.x_m == pytest.approx(3.0, abs=0.05)
    rejected = est.rejected
    run.fly(1.0, fix_dt=0.01)
    assert est.rejected == rejected and est.resets == 1  # and fused normally from then on


def test_fixes_further_off_than_est_fix_reset_m_are_declared_failed_not_reset_onto():
    est = PositionEstimator(timeout_s=0.5, reset_s=1.0, reset_m=20.0)
    run = Run(est, hover((0.0, 0.0, -1.0)), random.Random(10))
    run.fly(2.0, fix_dt=0.01)
    # 100 m off (PX4's GPS WRONG is 100 km): refused for reset_s, then failed; the estimate is not moved onto it.
    run.traj = hover((100.0, 0.0, -1.0))
    run.fly(0.9, fix_dt=0.01)
    assert est.failures == {} and est.output(run.t).xy_valid
    run.fly(0.2, fix_dt=0.01)
    assert "fix" in est.failures and "rejected" in est.failures["fix"] and "100 m off" in est.failures["fix"]
    run.fly(0.5, fix_dt=0.01)
    o = est.output(run.t)
    assert est.resets == 0
    assert not o.xy_valid and o.x_m == pytest.approx(0.0, abs=0.3)  # not moved onto the failed source
    assert est.fuse_position(PositionFix(run.t, 100.0, 0.0, -1.0), run.t) is False
    # A new flight trusts it again; after its lapse the next fix is taken whole.
    est.revive()
    run.fly(0.5, fix_dt=0.01)
    o = est.output(run.t)
    assert o.xy_valid and o.x_m == pytest.approx(100.0, abs=0.02)


def test_velocity_has_its_own_gate():
    """EKF2_GPS_V_GATE: a velocity 1 m/s off is refused by a 1-sigma velocity gate and taken by a 10-sigma one,
    whatever the position gate."""
    fates = []
    for vel_gate in (1.0, 10.0):
        est = PositionEstimator(timeout_s=0.5, gate=10.0, vel_gate=vel_gate, vel_noise=0.1)
        run = Run(est, hover((0.0, 0.0, -1.0)), random.Random(10))
        run.fly(2.0, fix_dt=0.1, sigma=0.5, vel_sigma=0.01)
        before = est.rejected
        t = run.t
        est.fuse_position(PositionFix(t, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.5, 0.5), t)
        fates.append(est.rejected - before)
    assert fates == [1, 0]


def test_a_lapse_without_fixes_is_not_a_failure_and_the_next_fix_is_taken_whole():
    est = PositionEstimator(timeout_s=0.5)
    run = Run(est, hover((0.0, 0.0, -1.0)), random.Random(10))
    run.fly(2.0, fix_dt=0.01)
    run.traj = hover((3.0, 0.0, -1.0))
    run.fly(1.0)  # no fixes for a second (a GPS lost, wandering meanwhile)
    run.fly(0.2, fix_dt=0.01)
    o = est.output(run.t)
    assert est.failures == {} and o.xy_valid and o.x_m == pytest.approx(3.0, abs=0.02)


@pytest.mark.parametrize("accel, q, dt", [
    ((math.nan, 0.0, -G), (1.0, 0.0, 0.0, 0.0), 0.004),
    ((0.0, 0.0, -G), (math.nan, 0.0, 0.0, 0.0), 0.004),
    ((0.0, math.inf, -G), (1.0, 0.0, 0.0, 0.0), 0.004),
    ((0.0, 0.0, -G), (1.0, 0.0, 0.0, 0.0), 0.0),
])
def test_bad_imu_samples_are_refused(accel, q, dt):
    est = PositionEstimator()
    assert est.predict(1.0, 0.0, 0.0, -G, (1.0, 0.0, 0.0, 0.0), 0.004)
    before = est.output(1.0)
    assert est.predict(1.004, *accel, q, dt) is False
    assert est.output(1.0) == before and est.refused == 1


def test_bad_fixes_are_refused():
    est = PositionEstimator()
    Run(est, hover((0.0, 0.0, 0.0)), random.Random(11)).fly(0.2)
    assert est.fuse_position(PositionFix(0.2, math.nan, 0.0, 0.0), 0.2) is False
    assert est.fuse_position(PositionFix(0.2, 0.0, 0.0, 0.0, h_acc_m=math.inf), 0.2) is False
    assert est.fuse_baro(BaroSample(0.2, 101325.0, math.nan), 0.2) is False
    assert est.refused == 3 and not est.output(0.2).xy_valid


def test_output_carries_the_state_forward_to_now():
    est = PositionEstimator()
    run = Run(est, lambda t: ((2.0 * t, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 0.0, 0.0)), random.Random(12))
    run.fly(3.0, fix_dt=0.01)
    a, b = est.output(run.t), est.output(run.t + 0.05)
    assert b.timestamp_s == run.t + 0.05
    assert b.x_m - a.x_m == pytest.approx(0.1, abs=0.01)


def test_configure_with_the_parameter_table_keeps_the_other_settings():
    est = PositionEstimator(timeout_s=2.0, vel_noise=0.05)
    est.configure(acc_noise=0.2, acc_bias_noise=0.02, pos_noise=0.0, baro_noise=0.4, pos_delay_s=0.1, use_baro=False)
    assert est.timeout_s == 2.0 and est.pos_delay_s == 0.1 and not est.use_baro
    assert est._r_vel == pytest.approx(0.05**2)


def test_time_going_backwards_is_refused():
    est = PositionEstimator()
    assert est.predict(2.0, 0.0, 0.0, -G, (1.0, 0.0, 0.0, 0.0), 0.004)
    assert est.predict(1.0, 0.0, 0.0, -G, (1.0, 0.0, 0.0, 0.0), 0.004) is False
    assert est.refused == 1


def test_history_reaches_past_a_long_configured_delay():
    est = PositionEstimator(history_s=0.5, pos_delay_s=0.8)
    run = Run(est, hover((1.0, 2.0, -3.0)), random.Random(13))
    run.fly(2.0)
    # Stamped at arrival, valid 0.8 s earlier: still inside the history.
    assert est.fuse_position(PositionFix(run.t, 1.0, 2.0, -3.0), run.t) is True
    assert est.late == 0 and est.output(run.t).xy_valid
