"""The ground calibrations' pure parts: the six-side fit, the side detector's rules, the level horizon, the
magnetometer's ellipsoid fit, the declination table, and the simulated hands' turned truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.core.bus import Bus
from autopilot.core.frames import GRAVITY_M_S2, ned_to_body
from autopilot.core.geomag import declination_deg
from autopilot.core.handling import SIDE_ATTITUDES_DEG
from autopilot.core.messages import VehicleStatus, VehicleTruth
from autopilot.core.topics import T_STATUS
from autopilot.estimation.accel_cal import EXPECTED, SIDES, LevelCalibration, SixSideCalibration, fit_six_sides
from autopilot.estimation.mag_cal import (
    MagCalibration,
    fit_accel_alignment,
    fit_ellipsoid,
    fit_gyro_alignment,
    fit_gyro_scales,
)
from autopilot.sim.handling import Handling

G = GRAVITY_M_S2
DT = 1.0 / 250.0
REST = VehicleTruth(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    0.0, 0.0, 0.0, 0.0, 0.0, -G, True)


def chip(f, bias=(0.3, -0.2, 0.7), scale=(1.02, 0.99, 0.97)):
    return tuple(fi * s + b for fi, s, b in zip(f, scale, bias, strict=True))


def test_six_side_fit_recovers_offsets_and_scales_and_refuses_sides_that_do_not_straddle_zero():
    means = {s: chip(EXPECTED[s]) for s in SIDES}
    offsets, scales = fit_six_sides(means)
    assert offsets == pytest.approx((0.3, -0.2, 0.7), abs=1e-12)
    assert scales == pytest.approx((1 / 1.02, 1 / 0.99, 1 / 0.97), abs=1e-12)
    # Placed 3 degrees off on every side: only the cosine is lost (a fraction of a mg).
    e = math.radians(3.0)
    tilted = {}
    for k, s in enumerate(SIDES):
        i, j = k // 2, (k // 2 + 1) % 3  # the side's axis, and the one it is tilted towards
        f = list(EXPECTED[s])
        f[i] *= math.cos(e)
        f[j] = G * math.sin(e)
        tilted[s] = chip(f)
    off2, _ = fit_six_sides(tilted)
    assert max(abs(a - b) for a, b in zip(off2, (0.3, -0.2, 0.7), strict=True)) < 0.5e-3 * G
    means["front"] = means["back"]  # two sides reading the same way: no scale from them
    assert fit_six_sides(means) is None


def feed(cal, f, seconds, t0=0.0, events=None):
    events = [] if events is None else events
    n = round(seconds / DT)
    for k in range(n):
        events += cal.update(t0 + k * DT, *f)
    return t0 + n * DT, events


def test_six_sides_detects_measures_refuses_a_done_side_and_gives_up_after_five():
    cal = SixSideCalibration(measure_s=1.0)
    assert [e[0] for e in cal.start()] == ["started", "pending"]
    t, ev = feed(cal, chip(EXPECTED["down"]), 3.0)
    kinds = [e[0] for e in ev]
    assert kinds[:3] == ["still", "detected", "measuring"] and ev[1][1] == "down"
    assert kinds[3:7] == ["measured", "progress", "side_done", "pending"]
    assert cal.means["down"] == pytest.approx(chip(EXPECTED["down"]))
    # Still on the side just done: "already", five times in a row, then it gives up.
    t, ev = feed(cal, chip(EXPECTED["down"]), 12.0, t)
    assert [e[0] for e in ev].count("already") == 5 and ev[-1][0] == "failed" and cal.finished
    assert "no motion" in ev[-1][4]


def test_a_side_that_moves_while_measured_is_measured_again():
    cal = SixSideCalibration(measure_s=1.0)
    t, ev = feed(cal, chip(EXPECTED["up"]), 1.5)
    assert ("detected", "up") in [(e[0], e[1]) for e in ev]
    rng = np.random.default_rng(0)
    for k in range(250):  # shaken during the measurement: 0.2 m/s^2 of noise, variance above the limit
        ev += cal.update(t + k * DT, *(v + 0.2 * rng.standard_normal() for v in chip(EXPECTED["up"])))
    assert [e[0] for e in ev].count("measuring") == 2 and "up" not in cal.means


def test_level_horizon_measures_the_board_tilt_and_refuses_a_tilted_vehicle():
    roll, pitch = math.radians(1.5), math.radians(-0.8)
    q = (math.cos(roll / 2) * math.cos(pitch / 2), math.sin(roll / 2) * math.cos(pitch / 2),
         math.cos(roll / 2) * math.sin(pitch / 2), -math.sin(roll / 2) * math.sin(pitch / 2))
    f = ned_to_body(q, 0.0, 0.0, -G)
    cal = LevelCalibration(duration_s=2.0)
    _, ev = feed(cal, f, 2.5)
    assert ev[-1][0] == "done" and cal.result == pytest.approx((roll, pitch), abs=1e-9)
    progress = [e[3] for e in ev if e[0] == "progress"]
    assert progress == sorted(progress) and progress[-1] == 100
    tilted = LevelCalibration(duration_s=1.0)
    _, ev = feed(tilted, ned_to_body((math.cos(0.1), math.sin(0.1), 0.0, 0.0), 0.0, 0.0, -G), 1.5)
    assert ev[-1][0] == "failed" and tilted.result is None


def test_ellipsoid_fit_undoes_hard_and_soft_iron():
    rng = np.random.default_rng(1)
    s = np.array([[1.03, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])
    h = np.array([0.08, -0.05, 0.12])
    u = rng.standard_normal((400, 3))
    u = 0.48 * u / np.linalg.norm(u, axis=1, keepdims=True)
    raw = u @ s.T + h
    offsets, w = fit_ellipsoid(raw)
    assert offsets == pytest.approx(tuple(h), abs=1e-9)
    xx, yy, zz, xy, xz, yz = w
    wm = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    radii = np.linalg.norm((raw - h) @ wm.T, axis=1)
    assert np.ptp(radii) < 1e-9 and radii.mean() == pytest.approx(0.48, rel=0.02)  # a sphere, in gauss
    assert fit_ellipsoid(raw[:5]) is None


def _turns(gyro_m, bias, soft, hard, field, sides, rng, rate_dps=90.0, turn_s=3.7, dt=0.01):
    """Each side's records as the magnetometer calibration keeps them: (t, the gyro's integral, the raw compass),
    the airframe on ``side`` a few degrees off and turned about the vertical at ``rate``."""
    from autopilot.core.frames import qmul, quaternion_from_euler

    out, rate = [], math.radians(rate_dps)
    for side in sides:
        roll, pitch = SIDE_ATTITUDES_DEG[side]
        err = rng.standard_normal(3) * math.radians(2.0)
        q_side = qmul(quaternion_from_euler(math.radians(roll), math.radians(pitch), 0.0),
                      quaternion_from_euler(*err))
        records, integral = [], np.zeros(3)
        for k in range(int(turn_s / dt)):
            psi = rate * k * dt
            q = qmul(quaternion_from_euler(0.0, 0.0, psi), q_side)  # turned about the world's down axis
            w_body = np.array(ned_to_body(q, 0.0, 0.0, rate))
            b = soft @ np.array(ned_to_body(q, *field)) + hard + rng.standard_normal(3) * 0.003
            records.append((k * dt, tuple(integral), tuple(b)))
            integral = integral + (gyro_m @ w_body + bias) * dt
        out.append(records)
    return out


def test_the_magnetometer_turns_measure_the_gyro_scale_against_the_compass():
    """A gyro 2.6 % slow on x, 1.7 % fast on y, 2.4 % slow on z, with 1-2 % cross-axis terms and 0.3 deg/s of bias
    left: both sides of each axis give its scale within 0.2 %; one side alone (the bias not told from the scale) within
    0.5 %; a side turned about the wrong axis (a hand still setting it down) measures nothing."""
    rng = np.random.default_rng(3)
    scale = np.array([0.974, 1.017, 0.976])
    gyro_m = np.diag(scale) + np.array([[0.0, 0.01, -0.02], [0.015, 0.0, 0.01], [-0.01, 0.02, 0.0]])
    bias = np.radians([0.3, -0.25, 0.3])
    soft = np.array([[1.03, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])
    hard = np.array([0.08, -0.05, 0.12])
    field = (0.215, 0.014, 0.433)
    sides = ("back", "front", "left", "right", "up", "down")
    turns = _turns(gyro_m, bias, soft, hard, field, sides, rng)
    samples = [r[2] for side in turns for r in side]
    offsets, w = fit_ellipsoid(samples)
    k = fit_gyro_scales(turns, offsets, w, sides)
    assert [ki * si for ki, si in zip(k, scale, strict=True)] == pytest.approx([1.0, 1.0, 1.0], abs=0.002)
    one = fit_gyro_scales(turns[::2], offsets, w, sides[::2])  # back, left, up
    assert [ki * si for ki, si in zip(one, scale, strict=True)] == pytest.approx([1.0, 1.0, 1.0], abs=0.005)
    # The bias, one-sided, is in it (0.5 % on y and z here, against 0.1 % with both sides).
    assert max(abs(b * si - 1.0) for b, si in zip(one, scale, strict=True)) > 0.003
    # The up side's records said to be the back side's: its turn is about z, not x; x keeps no measurement.
    wrong = fit_gyro_scales([turns[4]], offsets, w, ["back"])
    assert wrong == (None, None, None)
    # A turn too short to measure (under half a circle), and a "scale" no MPU-6050 has (20 % off), store nothing.
    assert fit_gyro_scales([turns[0][:100]], offsets, w, ["back"]) == (None, None, None)
    fast = _turns(np.eye(3) * 1.2, bias, soft, hard, field, ("back", "front"), rng)
    assert fit_gyro_scales(fast, offsets, w, ("back", "front"))[0] is None


def test_declination_table_against_the_world_magnetic_model():
    # WMM2025 at 2026.0 (pygeomag): Zurich 3.67, San Francisco 12.90, Sydney 12.82 degrees east.
    assert declination_deg(47.397742, 8.545594) == pytest.approx(3.67, abs=0.5)
    assert declination_deg(37.77, -122.42) == pytest.approx(12.90, abs=0.5)
    assert declination_deg(-33.9, 151.2) == pytest.approx(12.82, abs=0.5)
    assert declination_deg(10.0, 180.0) == pytest.approx(declination_deg(10.0, -180.0))  # the date line wraps
    with pytest.raises(ValueError):
        declination_deg(math.nan, 0.0)


def _status(armed: bool) -> VehicleStatus:
    return VehicleStatus(0.0, "HOLD", armed, True, not armed, False, "", "HOLD")


def test_the_hands_turn_gravity_into_the_side_asked_for_and_let_go_when_armed():
    bus = Bus()
    bus.publish(T_STATUS, _status(False))
    hands = Handling(bus, seed=0, placement_error_deg=0.0)
    assert hands.apply(REST) is REST  # not held: the simulator's truth itself
    for side in SIDE_ATTITUDES_DEG:
        assert hands.place_side(side, turn_s=1.0).ok
        held = hands.apply(REST._replace(timestamp_s=hands._now_s + 1.5))
        expect = EXPECTED[side]
        f = (held.ax_m_s2, held.ay_m_s2, held.az_m_s2)
        assert f == pytest.approx(expect, abs=1e-9), side
        assert math.isclose(math.hypot(held.qw, held.qx, held.qy, held.qz), 1.0)
        assert (held.p_rad_s, held.q_rad_s, held.r_rad_s) == (0.0, 0.0, 0.0)  # still once placed
    # Turning: the gyro sees it (a quarter turn in 1 s is 1.57 rad/s).
    hands.place_side("down", 0.0)
    hands.apply(REST._replace(timestamp_s=20.0))
    hands.place(90.0, 0.0, 1.0)
    mid = hands.apply(REST._replace(timestamp_s=20.5))
    assert mid.p_rad_s == pytest.approx(math.pi / 2, rel=1e-6)
    # A spin about the vertical on the left side: the rate is about the body's y axis, the gravity stays put.
    hands.place_side("left", 0.0)
    hands.apply(REST._replace(timestamp_s=30.0))
    assert hands.spin(1.0, 4.0).ok
    spun = hands.apply(REST._replace(timestamp_s=31.0))
    assert (spun.ax_m_s2, spun.ay_m_s2, spun.az_m_s2) == pytest.approx(EXPECTED["left"], abs=1e-9)
    assert abs(spun.q_rad_s) == pytest.approx(math.pi / 2, rel=1e-6)
    # Placing is refused while armed, and arming lets go.
    bus.publish(T_STATUS, _status(True))
    assert not hands.place_side("up").ok and hands.place_side("up").temporary
    assert hands.apply(REST._replace(timestamp_s=40.0)) == REST._replace(timestamp_s=40.0)
    assert not hands.held


def test_placement_error_is_a_few_degrees():
    bus = Bus()
    bus.publish(T_STATUS, _status(False))
    hands = Handling(bus, seed=2)  # the default: 2 degrees sigma per axis
    errs = []
    for k in range(30):
        hands.place_side("down", 0.0)
        held = hands.apply(REST._replace(timestamp_s=float(k)))
        errs.append(math.degrees(math.acos(min(1.0, -held.az_m_s2 / G))))
    assert 0.5 < sum(errs) / len(errs) < 6.0 and max(errs) < 12.0


def _alignment_sides(accel_m, gyro_m, bias, rng, axes=(0, 1, 2), placement_deg=2.0, turn_rad=2.0 * math.pi - 0.5,
                     turn_s=4.0, compass_m=None, with_axes=False):
    """Per side (both of each axis): the gyro's integral over a turn about the vertical and the still accel's mean
    (and, ``with_axes``, the turn's axis as a compass rotated by ``compass_m`` sees it)."""
    compass_m = np.eye(3) if compass_m is None else compass_m
    spans, verticals, seen = [], [], []
    for i in axes:
        for sign in (1.0, -1.0):
            down = np.zeros(3)
            down[i] = sign  # the body axis that points down on this side
            tilt = rng.standard_normal(3) * math.radians(placement_deg)
            down = down + np.cross(tilt, down)
            down /= np.linalg.norm(down)
            spans.append(gyro_m @ (turn_rad * down) + bias * turn_s)
            verticals.append(accel_m @ (-G * down))
            seen.append(compass_m @ down)
    return (spans, verticals, seen) if with_axes else (spans, verticals)


def test_the_magnetometer_turns_measure_the_accelerometers_alignment_with_the_gyro():
    """An accelerometer with 1-2 % cross-axis terms and a gyro with its own (and 2-3 % scale errors, 0.3 deg/s of
    bias left), turned about the vertical on its six sides placed 2 deg off: K maps the accel into the gyro's axes
    within 0.15 deg for any direction (over a degree without), its terms within 0.002 of the difference of the two
    chips' cross-axis terms; turns about two axes only, or a "misalignment" of 10 %, store nothing."""
    rng = np.random.default_rng(5)
    cross_a = np.array([[0.0, 0.012, -0.018], [0.02, 0.0, 0.009], [-0.015, 0.011, 0.0]])
    cross_g = np.array([[0.0, -0.01, 0.006], [0.014, 0.0, -0.019], [0.008, 0.017, 0.0]])
    accel_m = np.eye(3) + cross_a
    gyro_m = np.diag([0.974, 1.017, 0.976]) @ (np.eye(3) + cross_g)
    bias = np.radians([0.3, -0.25, 0.3])
    spans, verticals = _alignment_sides(accel_m, gyro_m, bias, rng)
    k = fit_accel_alignment(spans, verticals)
    assert k is not None
    km = np.array(k).reshape(3, 3)
    assert np.diag(km) == pytest.approx([1.0, 1.0, 1.0])  # scales stay the six-side fit's
    off = ~np.eye(3, dtype=bool)
    # To first order the difference of the two chips' terms (their products, 2 % times 2 %, are the rest).
    assert km[off] == pytest.approx(-(cross_a - cross_g)[off], abs=0.002)
    worst = 0.0
    for d in rng.standard_normal((50, 3)):
        a, g = km @ accel_m @ d, (np.eye(3) + cross_g) @ d
        worst = max(worst, math.degrees(math.acos(min(1.0, a @ g / np.linalg.norm(a) / np.linalg.norm(g)))))
    assert worst < 0.15  # second order: the gyro's 4 % of scale spread times 2 % cross-axis terms
    # Without the fit the two disagree by a degree somewhere (the test would not see a fit that did nothing).
    assert math.degrees(np.max(np.abs(cross_a - cross_g))) > 1.0
    # The turns' sense does not matter (a hand spinning the other way round).
    flipped = fit_accel_alignment([-s for s in spans], verticals)
    assert flipped is not None and flipped == pytest.approx(k, abs=1e-9)
    # Two axes only: the third column is unknown.
    assert fit_accel_alignment(*_alignment_sides(accel_m, gyro_m, bias, rng, axes=(0, 2))) is None
    # Not a chip's cross-axis terms (10 % is 6 deg: a bent mount, or a side not held still).
    bent = np.eye(3) + np.array([[0.0, 0.12, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert fit_accel_alignment(*_alignment_sides(bent, gyro_m, bias, rng)) is None


def test_a_side_not_turned_about_its_vertical_is_left_out_of_the_alignment():
    """The level side is recognised on its legs before the hands take it, and "turns" while they set it on the next
    side: that turn is not about the vertical its accelerometer read, and taken in it would spoil the fit."""
    rng = np.random.default_rng(8)
    accel_m = np.eye(3) + np.array([[0.0, 0.012, -0.018], [0.02, 0.0, 0.009], [-0.015, 0.011, 0.0]])
    spans, verticals = _alignment_sides(accel_m, np.eye(3), np.zeros(3), rng)
    cal = MagCalibration()
    cal.result = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 0.0, 0.0, 0.0))  # (two records a side: no compass axis to tell)
    cal.turns = [[(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), (4.0, tuple(s), (0.0, 0.0, 0.0))] for s in spans]
    cal.verticals = [tuple(v) for v in verticals]
    good, gyro = cal._alignment()
    assert gyro is None  # no compass axes: the gyro's terms are not measured
    assert good is not None and good == pytest.approx(fit_accel_alignment(spans, verticals))
    # A seventh side: still level (gravity on -z) while the gyro turned 90 deg about x.
    cal.turns.append([(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), (2.0, (1.57, 0.0, 0.0), (0.0, 0.0, 0.0))])
    cal.verticals.append((0.0, 0.0, -G))
    assert cal._alignment()[0] == pytest.approx(good)
    assert fit_accel_alignment([*spans, (1.57, 0.0, 0.0)], [*verticals, (0.0, 0.0, -G)]) != pytest.approx(good)


def test_against_the_compass_axes_the_symmetric_cross_axis_terms_of_both_chips_come_out():
    """The same chips, and the turns' axes as the calibrated compass sees them: the accelerometer and the gyro
    corrected each lose their symmetric cross-axis error (within 0.002, from 0.007-0.018) and agree with each other
    within 0.15 deg; what is left of both is one rotation, which the level horizon takes the tilt of. A compass
    mounted 3 deg askew changes the corrections by under 0.001 (its rotation cancels to first order)."""

    cross_a = np.array([[0.0, 0.012, -0.018], [0.02, 0.0, 0.009], [-0.015, 0.011, 0.0]])
    cross_g = np.array([[0.0, -0.01, 0.006], [0.014, 0.0, -0.019], [0.008, 0.017, 0.0]])
    accel_m = np.eye(3) + cross_a
    gyro_m = np.diag([0.974, 1.017, 0.976]) @ (np.eye(3) + cross_g)
    bias = np.radians([0.3, -0.25, 0.3])
    a = math.radians(3.0)
    askew = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    results = []
    for compass_m in (np.eye(3), askew):
        spans, verticals, axes = _alignment_sides(accel_m, gyro_m, bias, np.random.default_rng(6), compass_m=compass_m,
                                                  with_axes=True)
        ka, kg = fit_accel_alignment(spans, verticals, axes), fit_gyro_alignment(spans, axes)
        assert ka is not None and kg is not None
        ea = np.array(ka).reshape(3, 3) @ accel_m - np.eye(3)
        eg = np.array(kg).reshape(3, 3) @ (np.eye(3) + cross_g) - np.eye(3)  # (its scales are the turns' fit)
        for e, before in ((ea, cross_a), (eg, cross_g)):
            sym, sym_before = 0.5 * (e + e.T), 0.5 * (before + before.T)
            assert np.max(np.abs(sym - np.diag(np.diag(sym)))) < 0.002 < 0.005 < np.max(np.abs(sym_before))
        assert np.max(np.abs(ea - eg)) < math.radians(0.15)  # one frame: the same rotation left in both
        results.append((ka, kg))
    # (to second order: 3 deg times 2 % terms)
    assert results[1][0] == pytest.approx(results[0][0], abs=1e-3)
    assert results[1][1] == pytest.approx(results[0][1], abs=1e-3)
