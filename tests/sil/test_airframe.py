"""Airframe variation (issue 11 item 5): JSBSim flies another mass, inertia, CG or per-motor thrust and lag, the
flight stack is not told, and the vehicle still hovers and holds its position (lockstep SIL, mocap, seed 0)."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from autopilot.core.messages import FlightMode, MotorOutputs
from autopilot.core.topics import T_MOTORS
from autopilot.runtime.sil import Sil
from autopilot.sim.airframe import NOMINAL, Airframe
from autopilot.sim.jsbsim_vehicle import SLUG, SLUG_FT2, JSBSimQuad

G = JSBSimQuad.GRAVITY
M_PER_IN = 0.0254


def _hold(airframe: Airframe, hold_s: float = 20.0, window_s: float = 5.0) -> dict:
    """Take off to 2.5 m, go to (2, 2), hold (the paper's position hold); the figures over the last ``window_s``."""
    sil = Sil(seed=0, airframe=airframe)
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 10.0)
    assert c.arm().ok and c.takeoff(2.5).ok
    assert sil.run_until(lambda: c.mode.name is FlightMode.HOLD, 20.0)
    sil.run_for(2.0)
    assert c.goto(2.0, 2.0, -2.5).ok
    sil.run_for(hold_s - window_s)
    errors, thrusts, motors = [], [], []

    def record(now_s: float) -> None:
        t = sil.truth
        errors.append(math.hypot(t.x_m - 2.0, t.y_m - 2.0, t.z_m + 2.5))
        thrusts.append(sil.sim.thrust_n)
        motors.append(sil.bus.latest(T_MOTORS)[1:])

    sil.services.append(record)
    sil.run_for(window_s)
    n = len(motors)
    return {
        "sil": sil,
        "max_error_m": max(errors),
        "thrust_n": sum(thrusts) / len(thrusts),
        "motor": [sum(m[i] for m in motors) / n for i in range(4)],
    }


def test_a_heavier_airframe_hovers_at_a_higher_thrust_and_jsbsim_has_its_mass():
    nominal, heavy = _hold(NOMINAL), _hold(Airframe(mass_kg=1.725))  # +15 %
    fdm = heavy["sil"].sim
    assert fdm.get_property("inertia/mass-slugs") * SLUG == pytest.approx(1.725, rel=1e-6)
    assert nominal["sil"].sim.get_property("inertia/mass-slugs") * SLUG == pytest.approx(1.5, rel=1e-6)
    # Hovering, the rotors carry the weight: JSBSim's thrust is m g (within the hold's small accelerations).
    assert nominal["thrust_n"] == pytest.approx(1.5 * G, rel=0.005)
    assert heavy["thrust_n"] == pytest.approx(1.725 * G, rel=0.005)
    # Thrust goes with the command squared: 15 % more thrust is sqrt(1.15) = 7.2 % more command (0.778 -> 0.834).
    ratio = sum(heavy["motor"]) / sum(nominal["motor"])
    assert ratio == pytest.approx(math.sqrt(1.15), rel=0.01)
    for flight in (nominal, heavy):
        assert flight["max_error_m"] < 0.1, flight["max_error_m"]  # 0.058 m and 0.065 m measured


def test_cg_offset_and_a_weak_motor_still_hold_position():
    af = Airframe.parse("cg_x_m=0.02,cg_y_m=0.02,motor2_thrust=0.95")
    flight = _hold(af)
    sim = flight["sil"].sim
    # JSBSim's CG moved: 2 cm forward is -0.787 in along its structural x (aft), 2 cm right +0.787 in along y.
    assert sim.get_property("inertia/cg-x-in") * M_PER_IN == pytest.approx(-0.02, abs=1e-9)
    assert sim.get_property("inertia/cg-y-in") * M_PER_IN == pytest.approx(0.02, abs=1e-9)
    # The weak front-right motor runs faster than the other three to give its share (thrust ~ command^2).
    fl, fr, rr, rl = flight["motor"]
    assert fr > max(fl, rr, rl) + 0.01, flight["motor"]
    assert flight["max_error_m"] < 0.1, flight["max_error_m"]  # 0.059 m measured (nominal 0.058 m)


def test_inertia_and_motor_lag_reach_jsbsim():
    af = Airframe(ixx_kg_m2=0.05, izz_kg_m2=0.11, tau=(1.0, 1.0, 2.0, 1.0))
    sim = JSBSimQuad(airframe=af)
    assert sim.get_property("inertia/ixx-slugs_ft2") * SLUG_FT2 == pytest.approx(0.05, rel=1e-6)
    assert sim.get_property("inertia/iyy-slugs_ft2") * SLUG_FT2 == pytest.approx(0.0458929, rel=1e-6)
    assert sim.get_property("inertia/izz-slugs_ft2") * SLUG_FT2 == pytest.approx(0.11, rel=1e-6)
    slow = sim.get_property("rotors/rr/lag-factor-up")
    fast = sim.get_property("rotors/fl/lag-factor-up")
    assert fast == pytest.approx(1.0 - math.exp(-0.001 / 0.0125), rel=1e-12)
    assert slow == pytest.approx(1.0 - math.exp(-0.001 / 0.025), rel=1e-12)
    # On the ground at rest the CG sits where rest_height_m says: the legs carry this airframe's weight.
    heavy = JSBSimQuad(airframe=Airframe(mass_kg=2.0))
    assert heavy.rest_height_m < JSBSimQuad.REST_HEIGHT_M
    truth = heavy.step(MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0), 1.0)
    assert abs(truth.z_m) < 2e-4 and truth.on_ground, truth  # parked: z = 0, as the nominal airframe


def test_parse_names_fields_and_refuses_bad_input_in_one_line():
    af = Airframe.parse("mass=1.7, cg_x_m=0.02, motor2_thrust=0.95, motor4_tau=1.5")
    assert (af.mass_kg, af.cg_x_m, af.thrust, af.tau) == (1.7, 0.02, (1.0, 0.95, 1.0, 1.0), (1.0, 1.0, 1.0, 1.5))
    assert af.describe() == "mass_kg=1.7,cg_x_m=0.02,motor2_thrust=0.95,motor4_tau=1.5"
    assert Airframe.parse("").is_nominal and not af.is_nominal
    for bad, words in (("mass=abc", "NAME=NUMBER"), ("mass", "NAME=NUMBER"), ("motor5_thrust=1", "unknown name"),
                       ("mass=-1", "positive"), ("cg_x_m=0.2", "0.05"), ("motor1_thrust=0.1", "0.5..1.5")):
        with pytest.raises(ValueError, match=words):
            Airframe.parse(bad)
    with pytest.raises(ValueError):
        Airframe(thrust=(1.0, 1.0, 1.0))


def test_cli_refuses_a_bad_airframe_with_one_line():
    run = subprocess.run([sys.executable, "-m", "autopilot", "sil", "--airframe", "mass=1.7,motor9_tau=2",
                          "--no-mavlink", "--speed", "max", "--duration", "0.1"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    errors = [line for line in run.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "unknown name 'motor9_tau'" in errors[0], run.stderr
