"""The JSBSim quadrotor model and its wrapper, checked against JSBSim itself.

Every figure below is computed from the wrapper's constants (which the first test ties to the XML), so a
wrong sign, lever arm, unit conversion or time constant anywhere shows up as a number off.
"""

import math
from itertools import pairwise

import pytest

from autopilot.core.messages import MotorOutputs
from autopilot.sim.jsbsim_vehicle import JSBSimQuad

Q = JSBSimQuad
G = Q.GRAVITY
FT = 0.3048
SLUG_FT2 = 1.3558179  # kg m^2
HOVER = Q.HOVER_COMMAND


def cmd(fl, fr=None, rr=None, rl=None):
    if fr is None:
        fr = rr = rl = fl
    return MotorOutputs(0.0, fl, fr, rr, rl)


def run(sim, motors, seconds, dt=0.004):
    """Hold ``motors`` for ``seconds``; return every truth along the way."""
    return [sim.step(motors, dt) for _ in range(round(seconds / dt))]


def rotor_thrust(u):
    return Q.MOTOR_CONSTANT * (min(max(u, 0.0), 1.0) * Q.MAX_ROTOR_SPEED) ** 2


def rotate(t, v):
    """Body vector -> NED with the truth's quaternion."""
    w, x, y, z = t.qw, t.qx, t.qy, t.qz
    vx, vy, vz = v
    # v + 2 q_vec x (q_vec x v + w v)
    cx, cy, cz = y * vz - z * vy + w * vx, z * vx - x * vz + w * vy, x * vy - y * vx + w * vz
    return vx + 2 * (y * cz - z * cy), vy + 2 * (z * cx - x * cz), vz + 2 * (x * cy - y * cx)


def test_constants_agree_with_the_loaded_model():
    sim = Q()
    p = sim.get_property
    assert p("inertia/mass-slugs") * 14.5939029 == pytest.approx(Q.MASS_KG, rel=1e-6)
    assert p("inertia/ixx-slugs_ft2") * SLUG_FT2 == pytest.approx(Q.IXX_KG_M2, rel=1e-5)
    assert p("inertia/iyy-slugs_ft2") * SLUG_FT2 == pytest.approx(Q.IYY_KG_M2, rel=1e-5)
    assert p("inertia/izz-slugs_ft2") * SLUG_FT2 == pytest.approx(Q.IZZ_KG_M2, rel=1e-5)
    assert p("rotors/max-speed-rad_sec") == Q.MAX_ROTOR_SPEED
    assert p("rotors/motor-constant") == Q.MOTOR_CONSTANT
    assert p("rotors/moment-constant-m") == Q.MOMENT_CONSTANT
    assert p("rotors/time-constant-up-sec") == Q.TIME_CONSTANT_UP_S
    assert p("rotors/time-constant-down-sec") == Q.TIME_CONSTANT_DOWN_S
    assert p("rotors/drag-coefficient") == Q.ROTOR_DRAG_COEFFICIENT
    for i in range(4):
        unit = f"contact/unit[{i}]"
        assert -p(f"{unit}/z-position") * 0.0254 == pytest.approx(Q.LEG_DEPTH_M)
    assert p("external_reactions/rotor-fl/location-x-in") * 0.0254 == pytest.approx(-Q.ARM_XY_M)  # x aft
    assert p("external_reactions/rotor-fl/location-y-in") * 0.0254 == pytest.approx(-Q.ARM_XY_M)  # y right
    assert abs(Q.MAX_THRUST_N - 24.01) < 0.01
    assert abs(Q.HOVER_THRUST_FRACTION * Q.MAX_THRUST_N - Q.MASS_KG * G) < 1e-9
    assert rotor_thrust(HOVER) * 4 == pytest.approx(Q.MASS_KG * G)


def test_loads_from_our_folder_silently_and_writes_nothing(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    sim = Q()
    run(sim, cmd(0.9), 0.5)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("origin", [(47.397742, 8.545594, 488.0), (-33.86, 151.21, 20.0)])
def test_sits_on_the_ground_with_motors_off(origin):
    sim = Q(origin=origin, start_xy_m=(2.0, -3.0), start_yaw_rad=0.7)
    log = run(sim, cmd(0.0), 3.0)
    for t in log:
        assert t.on_ground
        assert abs(t.z_m) < 1e-4
        assert abs(t.x_m - 2.0) < 1e-4 and abs(t.y_m + 3.0) < 1e-4
    t = log[-1]
    assert abs(t.vx_m_s) + abs(t.vy_m_s) + abs(t.vz_m_s) < 1e-4
    assert t.yaw_rad == pytest.approx(0.7, abs=1e-6)
    assert abs(t.roll_rad) < 1e-5 and abs(t.pitch_rad) < 1e-5
    assert (t.ax_m_s2, t.ay_m_s2) == pytest.approx((0.0, 0.0), abs=1e-3)
    assert t.az_m_s2 == pytest.approx(-G, abs=0.015)  # JSBSim's WGS-84 gravity: 9.807 at Zurich, 9.796 at Sydney
    assert sim.thrust_n == 0.0


def test_ground_friction_holds_it_against_wind_and_idle_thrust():
    sim = Q(wind_ned_m_s=(6.0, -4.0, 0.0))
    log = run(sim, cmd(0.4), 3.0)
    assert all(t.on_ground for t in log)
    drag_n = math.hypot(sim.get_property("forces/fbx-aero-lbs"), sim.get_property("forces/fby-aero-lbs")) * 4.448
    assert drag_n > 1.5  # the wind does push...
    assert math.hypot(log[-1].x_m, log[-1].y_m) < 1e-3  # ...and the legs' friction holds
    assert abs(log[-1].z_m) < 1e-3
    assert math.hypot(log[-1].ax_m_s2, log[-1].ay_m_s2) < 0.02


def test_hover_command_holds_altitude():
    sim = Q(start_height_m=10.0, start_motor_command=HOVER)
    log = run(sim, cmd(HOVER), 5.0)
    assert max(abs(t.vz_m_s) for t in log) < 0.005
    assert log[-1].z_m == pytest.approx(-10.0, abs=0.01)
    assert sim.thrust_n == pytest.approx(Q.MASS_KG * G, rel=1e-6)
    assert log[-1].az_m_s2 == pytest.approx(-G, abs=1e-3)


def test_hover_command_from_stopped_rotors_stops_the_fall_once_the_motors_spin_up():
    sim = Q(start_height_m=10.0)
    log = run(sim, cmd(HOVER), 4.0)
    after_lag = [t for t in log if t.timestamp_s >= 0.5]
    # The sink rate picked up while the rotors spin up stays (drag barely slows it), but stops growing.
    assert 0.05 < after_lag[0].vz_m_s < 0.4
    assert abs(after_lag[-1].vz_m_s - after_lag[0].vz_m_s) < 0.01


def test_specific_force_is_zero_in_free_fall_and_thrust_over_mass_when_climbing():
    sim = Q(start_height_m=30.0)
    t = run(sim, cmd(0.0), 0.048)[-1]
    assert t.vz_m_s == pytest.approx(G * 0.048, rel=0.005)
    assert math.hypot(t.ax_m_s2, t.ay_m_s2, t.az_m_s2) < 0.02  # only the drag of 0.5 m/s
    # The accelerometer sees this step's thrust at once (JSBSim's a-pilot-* would lag a frame).
    t = sim.step(cmd(1.0), 0.01)
    assert sim.thrust_n > 5.0
    assert t.az_m_s2 == pytest.approx(-sim.thrust_n / Q.MASS_KG, abs=0.02)


def test_takes_off_and_lands_and_settles():
    sim = Q()
    climb = run(sim, cmd(0.85), 1.5)
    assert not climb[-1].on_ground
    assert climb[-1].z_m < -1.0 and climb[-1].vz_m_s < -1.0
    # Thrust 0.85^2 * 24 N against 14.7 N of weight: the initial climb acceleration.
    expected = (rotor_thrust(0.85) * 4 - Q.MASS_KG * G) / Q.MASS_KG
    t1, t2 = climb[50], climb[75]
    assert (t1.vz_m_s - t2.vz_m_s) / (t2.timestamp_s - t1.timestamp_s) == pytest.approx(expected, rel=0.05)

    descent = run(sim, cmd(0.75), 8.0)
    landed = [i for i, t in enumerate(descent) if t.on_ground]
    assert landed, "never touched down"
    touchdown = landed[0]
    assert descent[touchdown - 1].vz_m_s > 0.5  # a real touchdown, not a hover in ground contact
    after = descent[touchdown:]
    assert min(t.z_m for t in after) > -0.01  # no bounce higher than a centimetre
    settled = [t for t in after if t.timestamp_s > after[0].timestamp_s + 0.5]
    assert all(t.on_ground for t in settled)
    assert all(abs(t.vz_m_s) < 0.01 and abs(t.z_m) < 2e-3 for t in settled)
    assert math.hypot(settled[-1].x_m, settled[-1].y_m) < 0.01


@pytest.mark.parametrize(
    ("axis", "motors"),
    [
        ("roll", (HOVER + 0.05, HOVER - 0.05, HOVER - 0.05, HOVER + 0.05)),  # left pair up: right wing down
        ("pitch", (HOVER + 0.05, HOVER + 0.05, HOVER - 0.05, HOVER - 0.05)),  # front pair up: nose up
        ("yaw", (HOVER - 0.05, HOVER + 0.05, HOVER - 0.05, HOVER + 0.05)),  # CCW rotors up: nose right
        ("roll", (HOVER - 0.1, HOVER + 0.1, HOVER + 0.1, HOVER - 0.1)),
    ],
)
def test_torque_signs_and_magnitudes(axis, motors):
    sim = Q(start_height_m=20.0, start_motor_command=HOVER)
    m = cmd(*motors)
    run(sim, m, 0.2)  # 16 up and 8 down time constants: the rotor speeds have settled
    t1 = sim.truth()
    t2 = run(sim, m, 0.04)[-1]
    dt = t2.timestamp_s - t1.timestamp_s
    measured = [(b - a) / dt for a, b in zip(t1[14:17], t2[14:17], strict=True)]  # p, q, r
    fl, fr, rr, rl = (rotor_thrust(u) for u in motors)
    arm = Q.ARM_XY_M
    expected = [
        arm * (fl + rl - fr - rr) / Q.IXX_KG_M2,
        arm * (fl + fr - rr - rl) / Q.IYY_KG_M2,
        Q.MOMENT_CONSTANT * (-fl + fr - rr + rl) / Q.IZZ_KG_M2,
    ]
    # The wrapper's rotor geometry and spin table say the same.
    thrusts = (fl, fr, rr, rl)
    from_table = [
        sum(-y * f for (_, y), f in zip(Q.ROTOR_XY_M, thrusts, strict=True)) / Q.IXX_KG_M2,
        sum(x * f for (x, _), f in zip(Q.ROTOR_XY_M, thrusts, strict=True)) / Q.IYY_KG_M2,
        sum(s * Q.MOMENT_CONSTANT * f for s, f in zip(Q.ROTOR_YAW_SIGN, thrusts, strict=True)) / Q.IZZ_KG_M2,
    ]
    assert from_table == pytest.approx(expected)
    i = ("roll", "pitch", "yaw").index(axis)
    assert abs(expected[i]) > 0.1
    assert measured[i] == pytest.approx(expected[i], rel=0.01)
    for j in range(3):
        if j != i:
            assert abs(measured[j]) < 1e-3 * abs(expected[i])


def crossing_time(samples, level):
    """When a monotonic sampled signal crosses ``level``, interpolating between samples."""
    for (t0, v0), (t1, v1) in pairwise(samples):
        if (v0 - level) * (v1 - level) <= 0 and v0 != v1:
            return t0 + (level - v0) / (v1 - v0) * (t1 - t0)
    raise AssertionError(f"never crossed {level}")


def test_motor_lag_time_constants_and_speed_limit():
    sim = Q(start_height_m=50.0)
    target = 0.5 * Q.MAX_ROTOR_SPEED
    up = [(0.0, 0.0)]
    for _ in range(150):
        sim.step(cmd(0.5), 0.001)
        speeds = sim.rotor_speeds_rad_s
        assert max(speeds) == min(speeds)  # the four rotors share one model
        up.append((sim.time_s, speeds[0]))
    assert crossing_time(up, (1 - math.exp(-1)) * target) == pytest.approx(Q.TIME_CONSTANT_UP_S, rel=0.01)
    assert up[-1][1] == pytest.approx(target, rel=1e-4)

    t0, w0 = sim.time_s, up[-1][1]
    down = [(0.0, w0)]
    for _ in range(150):
        sim.step(cmd(0.0), 0.001)
        down.append((sim.time_s - t0, sim.rotor_speeds_rad_s[0]))
    assert crossing_time(down, math.exp(-1) * w0) == pytest.approx(Q.TIME_CONSTANT_DOWN_S, rel=0.01)

    run(sim, cmd(1.7), 0.3)  # beyond full scale: the rotor stops at its maximum speed
    assert sim.rotor_speeds_rad_s[0] == pytest.approx(Q.MAX_ROTOR_SPEED, rel=1e-6)
    assert sim.thrust_n == pytest.approx(Q.MAX_THRUST_N, rel=1e-5)
    run(sim, cmd(-0.5), 0.5)
    assert sim.rotor_speeds_rad_s[0] < 1.0 and sim.thrust_n >= 0.0


@pytest.mark.parametrize("physics_hz", [500, 250])
def test_motor_lag_is_the_exact_discrete_step_at_any_physics_rate(physics_hz):
    # The lag factor 1 - exp(-dt/tau) is a constant the wrapper sets for its dt; the XML's own value is
    # for 1 kHz, so a wrapper that forgot it would double or quadruple the time constants here.
    sim = Q(physics_hz=physics_hz, start_height_m=50.0)
    dt = 1.0 / physics_hz
    target = 0.5 * Q.MAX_ROTOR_SPEED
    w = [0.0]
    for _ in range(30):
        sim.step(cmd(0.5), dt)
        w.append(sim.rotor_speeds_rad_s[0])
    up = 1.0 - math.exp(-dt / Q.TIME_CONSTANT_UP_S)
    assert w[1] == pytest.approx(target * up, rel=1e-12)
    assert w[2] == pytest.approx(w[1] + (target - w[1]) * up, rel=1e-12)
    t63 = crossing_time([(i * dt, v) for i, v in enumerate(w)], (1 - math.exp(-1)) * target)
    assert t63 == pytest.approx(Q.TIME_CONSTANT_UP_S, rel=0.03)  # the samples are 2-4 ms apart
    w0 = w[-1]
    sim.step(cmd(0.0), dt)
    assert sim.rotor_speeds_rad_s[0] == pytest.approx(w0 * math.exp(-dt / Q.TIME_CONSTANT_DOWN_S), rel=1e-12)


def test_xml_lag_factors_are_those_of_its_time_constants_at_1_khz():
    # The XML alone (without the wrapper's recomputation) must still model the lag its time constants say.
    import jsbsim

    from jsbsim_models import MODEL_DIR

    jsbsim.FGJSBBase().debug_lvl = 0
    fdm = jsbsim.FGFDMExec(str(MODEL_DIR))
    fdm.set_debug_level(0)
    fdm.set_aircraft_path(str(MODEL_DIR / "aircraft"))
    assert fdm.load_model("quadrotor")
    for edge in ("up", "down"):
        tau = fdm[f"rotors/time-constant-{edge}-sec"]
        for rotor in ("fl", "fr", "rr", "rl"):  # one per rotor since an airframe may have a slower motor
            assert fdm[f"rotors/{rotor}/lag-factor-{edge}"] == pytest.approx(1.0 - math.exp(-0.001 / tau), rel=1e-12)


def test_thrust_readout_is_k_w_squared_of_the_four_rotors():
    sim = Q(start_height_m=20.0, start_motor_command=HOVER)
    run(sim, cmd(0.9, 0.3, 0.7, 0.5), 0.02)
    speeds = sim.rotor_speeds_rad_s
    assert len(set(speeds)) == 4
    assert sim.thrust_n == pytest.approx(Q.MOTOR_CONSTANT * sum(w * w for w in speeds), rel=1e-6)


def test_wind_pushes_a_hovering_vehicle_downwind_through_the_drag():
    wind = (4.0, -3.0, 0.0)
    sim = Q(start_height_m=20.0, start_motor_command=HOVER, wind_ned_m_s=wind)
    t0 = sim.truth()
    # At rest in the wind, heading north (body x = north): rotor drag, linear in the airspeed and the rotor
    # speed, plus the body's drag, quadratic in the airspeed.
    rho = sim.get_property("atmosphere/rho-slugs_ft3") * 515.378818
    rotor_drag = 4 * HOVER * Q.MAX_ROTOR_SPEED * Q.ROTOR_DRAG_COEFFICIENT
    speed = math.hypot(*wind)
    for measured, w in ((t0.ax_m_s2, wind[0]), (t0.ay_m_s2, wind[1])):
        force = rotor_drag * w + 0.5 * rho * 0.05 * speed * w
        assert measured == pytest.approx(force / Q.MASS_KG, rel=0.01)
    assert t0.az_m_s2 == pytest.approx(-G, abs=1e-3)

    log = [t0, *run(sim, cmd(HOVER), 3.0)]
    t = log[-1]
    assert t.x_m > 1.0 and t.y_m < -0.75
    assert t.x_m / t.y_m == pytest.approx(wind[0] / wind[1], rel=0.01)  # along the wind
    assert 0 < math.hypot(t.vx_m_s, t.vy_m_s) < speed
    assert abs(t.roll_rad) + abs(t.pitch_rad) < 1e-4  # drag acts at the CG: no tilt
    # The local frame's metres agree with JSBSim's velocities (the lat/lon conversion).
    x = y = 0.0
    for a, b in pairwise(log):
        x += 0.5 * (a.vx_m_s + b.vx_m_s) * (b.timestamp_s - a.timestamp_s)
        y += 0.5 * (a.vy_m_s + b.vy_m_s) * (b.timestamp_s - a.timestamp_s)
    assert (t.x_m, t.y_m) == pytest.approx((x, y), rel=1e-3)

    sim.set_wind(0.0, 0.0, 0.0)  # calm again: drag now slows it
    v0 = math.hypot(t.vx_m_s, t.vy_m_s)
    t = run(sim, cmd(HOVER), 1.0)[-1]
    assert math.hypot(t.vx_m_s, t.vy_m_s) < 0.9 * v0


def test_quaternion_euler_and_frames_agree():
    sim = Q(start_height_m=20.0, start_motor_command=HOVER, start_yaw_rad=-2.5)
    run(sim, cmd(HOVER + 0.03, HOVER, HOVER - 0.02, HOVER + 0.01), 0.6)
    t = sim.truth()
    assert abs(t.roll_rad) > 0.05 and abs(t.pitch_rad) > 0.05
    assert -math.pi < t.yaw_rad <= math.pi
    assert t.qw**2 + t.qx**2 + t.qy**2 + t.qz**2 == pytest.approx(1.0, abs=1e-9)
    # The body velocity JSBSim reports, rotated by our quaternion, is the NED velocity it reports.
    uvw = [sim.get_property(f"velocities/{c}-fps") * FT for c in "uvw"]
    assert rotate(t, uvw) == pytest.approx((t.vx_m_s, t.vy_m_s, t.vz_m_s), abs=1e-6)
    # Thrust is along body -Z: the specific force's NED direction is the body's up axis.
    up = rotate(t, (0.0, 0.0, -1.0))
    f = rotate(t, (t.ax_m_s2, t.ay_m_s2, t.az_m_s2))
    n = math.hypot(*f)
    assert [c / n for c in f] == pytest.approx(up, abs=0.02)


def test_same_inputs_give_identical_truth():
    def fly():
        sim = Q(wind_ned_m_s=(1.0, 2.0, 0.0))
        out = []
        for i in range(600):
            u = 0.86 if i < 300 else 0.7
            d = 0.02 * math.sin(i * 0.05)
            out.append(sim.step(cmd(u + d, u - d, u + d, u - d), 0.004))
        return out

    a, b = fly(), fly()
    assert a == b
    assert a[-1] != a[300]


def test_step_refuses_a_dt_that_is_not_whole_physics_steps():
    sim = Q(physics_hz=1000)
    for dt in (0.0045, 0.0, -0.004, 0.0001):
        with pytest.raises(ValueError):
            sim.step(cmd(0.0), dt)
    with pytest.raises(ValueError):
        sim.step(cmd(float("nan")), 0.004)
    assert sim.time_s == 0.0
    t = sim.step(cmd(0.0), 0.004)
    assert t.timestamp_s == pytest.approx(0.004)
    with pytest.raises(ValueError):
        Q(start_height_m=-0.5)
    slow = Q(physics_hz=500)
    with pytest.raises(ValueError):
        slow.step(cmd(0.0), 0.001)
    assert slow.step(cmd(0.0), 0.004).timestamp_s == pytest.approx(0.004)
