"""The second implementations fly: Mahony, VQF and the quaternion attitude controller, each in the lockstep SIL
through the paper's square and its 10 deg roll-angle step on three seeds, against stated bounds; the attitude
estimators all get ATT_ACC_COMP's accelerometer correction; a plug-in's parameter reaches it in flight.

Bounds. The square: every point passed, cross-track error under 0.25 m (measured 0.12-0.15 m for all, the
built-ins 0.13-0.14 m), the final hold within 0.3 m. The roll step: the paper's "must" of 0.35 deg for Mahony and
the quaternion controller (measured 0.01-0.25 deg, Madgwick/euler 0.10-0.25); VQF 1.0 deg, because it is worse
here (measured 0.11-0.74 deg over seeds 0-5: its 3 s accelerometer low-pass in the inertial frame carries the
step's transient longer), and the test says so rather than hide it.
"""

from __future__ import annotations

import math

import pytest

from tools.experiments import compare, paper

PLUGINS = [("attitude_estimator", "mahony"), ("attitude_estimator", "vqf"), ("attitude_controller", "quat")]
STEP_BOUND_DEG = {"mahony": 0.35, "vqf": 1.0, "quat": 0.35}


@pytest.mark.parametrize("slot,name", PLUGINS)
def test_the_square_with_each_plugin(slot, name):
    if name == "vqf":
        pytest.importorskip("vqf")
    for seed in range(3):
        f = paper.run_square_trajectory(seed=seed, setup=paper.Setup(plugins={slot: name}))
        fig = f.figures
        assert fig["all_points_passed"] == 1.0, (name, seed)
        assert fig["max_cross_track_m"] < 0.25, (name, seed, fig)
        assert fig["final_hold_error_m"] < 0.3, (name, seed, fig)
        assert 9.0 < fig["mission_time_s"] < 14.0, (name, seed, fig)  # flown at the same pace (11.1-11.4 s)


@pytest.mark.parametrize("slot,name", PLUGINS)
def test_the_roll_angle_step_with_each_plugin(slot, name):
    if name == "vqf":
        pytest.importorskip("vqf")
    for seed in range(3):
        f = paper.run_roll_angle_step(seed=seed, setup=paper.Setup(plugins={slot: name}))
        fig = f.figures
        assert 0.0 <= fig["steady_state_error"] < STEP_BOUND_DEG[name], (name, seed, fig)
        assert fig["rise_time_s"] < 0.3 and fig["overshoot_pct"] < 40.0, (name, seed, fig)


@pytest.mark.parametrize("name", ["madgwick", "mahony", "vqf"])
def test_acc_comp_corrects_the_accelerometer_for_every_attitude_estimator(name, monkeypatch):
    """Banked 10 deg, the vehicle accelerates sideways at 1.7 m/s^2: uncompensated, each estimator is pulled toward
    level by several degrees (measured 3.2-5.4 deg RMS); compensated, under 0.6 deg."""
    if name == "vqf":
        pytest.importorskip("vqf")
    errors = {}
    for comp in (0, 1):
        base = paper.profile_params

        def params(profile, comp=comp, base=base):
            p = base(profile)
            p.set("ATT_ACC_COMP", comp)
            return p

        monkeypatch.setattr(paper, "profile_params", params)
        f = paper.run_roll_angle_step(seed=0, setup=paper.Setup(plugins={"attitude_estimator": name}))
        monkeypatch.setattr(paper, "profile_params", base)
        errors[comp] = compare.estimate_error(f)
    assert errors[1] < 0.6 and errors[0] > 2.5 and errors[0] > 4 * errors[1], (name, errors)


def test_a_plugins_parameter_reaches_it_in_flight():
    from autopilot.runtime.sil import Sil

    sil = Sil(plugins={"attitude_estimator": "mahony"})
    f = sil.vehicle.attitude_filter
    assert type(f).__name__ == "Mahony" and f.kp == sil.params["ATT_MAHONY_KP"]
    sil.run_for(1.0)
    assert f.initialised and math.isfinite(sil.vehicle.attitude.roll_rad)
    sil.params.set("ATT_MAHONY_KP", 0.5)
    assert f.kp == 0.5
    assert sil.plugins["attitude_estimator"] == "mahony" and sil.plugins["attitude_controller"] == "euler"


@pytest.mark.parametrize("name", ["euler", "quat"])
def test_a_goto_with_a_heading_flip_keeps_height_with_either_attitude_controller(name):
    """4 m north with the heading turned 180 deg at once: the tilt is built about the present heading and the heading
    setpoint slewed (quat: at MPC_YAWRAUTO_MAX, 45 deg/s; euler: its braking curve), so neither sinks. Measured:
    height within 0.02 m, tilt 34-36 deg, on the target to 0.1 m, heading within 5 deg after 3.3-3.5 s (euler)
    and 4.2-4.3 s (quat). Before the quaternion loop built its attitude that way it flew 40 m past the target;
    before it slewed the heading it sank 1.9-2.3 m."""
    for seed in range(2):
        sil = paper._new_sil(seed, "mocap", (0.0, 0.0, 0.0), setup=paper.Setup(plugins={"attitude_controller": name}))
        paper._hover(sil)
        c = sil.vehicle.commander
        x0, y0, z0 = sil.truth.x_m, sil.truth.y_m, sil.truth.z_m
        assert c.goto(x0 + 4.0, y0, z0, math.pi).ok
        t0, tilt, sink, turned = sil.now_s, 0.0, 0.0, math.nan
        while sil.now_s - t0 < 12.0:
            sil.step()
            t = sil.truth
            tilt = max(tilt, math.degrees(math.acos(min(1.0, math.cos(t.roll_rad) * math.cos(t.pitch_rad)))))
            sink = max(sink, abs(t.z_m - z0))
            if math.isnan(turned) and abs(math.remainder(t.yaw_rad - math.pi, 2 * math.pi)) < math.radians(5):
                turned = sil.now_s - t0
        t = sil.truth
        assert sink < 0.15 and tilt < 45.0, (name, seed, sink, tilt)
        assert math.hypot(t.x_m - x0 - 4.0, t.y_m - y0) < 0.3, (name, seed)
        assert turned < 6.0, (name, seed, turned)
