"""HilLink, the autopilot's side of the protocol, fed real messages (no sockets): steps, repeats, gaps, the
clock, and the sensors derived from the ground truth when a simulator sends none (SENS_EN_*SIM)."""

from __future__ import annotations

import math

import pytest

from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import ImuSample, MagSample, MotorOutputs, VehicleTruth
from autopilot.core.params import Params
from autopilot.hil import protocol as hp
from autopilot.hil.link import NEW_STEP, NOTHING, REPEAT, STALE, HilError, HilLink
from autopilot.sim.sensors import DerivedSensors

ORIGIN = (47.397742, 8.545594, 488.0)
GEO = GeoOrigin(*ORIGIN)
IMU = ImuSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81, 25.0)


def truth_at(t: float, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> VehicleTruth:
    return VehicleTruth(t, x, y, z, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                        0.0, 0.0, -9.80665, True)


def feed_step(link: HilLink, t: float, state: bool = True, mag: bool = False, x: float = 0.0) -> int:
    """A minimal simulator's step: HIL_STATE_QUATERNION then HIL_SENSOR (IMU only unless ``mag``)."""
    if state:
        link.handle(hp.encode_state(truth_at(t, x=x), GEO), 0.0)
    m = MagSample(t, 0.2, 0.0, 0.4) if mag else None
    return link.handle(hp.encode_sensor(t, IMU._replace(timestamp_s=t), m), 0.0)


def fly(link: HilLink, t: float, **kw):
    assert feed_step(link, t, **kw) == NEW_STEP
    readings = link.read(link.time_s)
    link.write(MotorOutputs(link.time_s, 0.5, 0.5, 0.5, 0.5))
    link.reply(armed=True)
    link.replied(0.0)
    return readings


def test_each_hil_sensor_is_a_step_on_the_simulators_clock_and_the_reply_echoes_its_time():
    link = HilLink(Params())
    assert link.handle(hp.encode_state(truth_at(0.0), GEO), 0.0) == NOTHING
    assert link.origin == pytest.approx(ORIGIN)  # the first ground truth fixes the local frame
    r = fly(link, 0.0)
    assert r.imu is not None and r.imu.timestamp_s == 0.0
    r = fly(link, 0.004)
    assert link.time_s == 0.004 and r.imu.timestamp_s == 0.004
    reply = link.reply(armed=True)
    assert reply.time_usec == 4000 and reply.controls[:4] == [0.5] * 4
    assert link.rate_hz == pytest.approx(250.0)


def test_a_repeated_step_is_answered_again_not_flown_twice_and_older_ones_are_stale():
    link = HilLink(Params(), origin=ORIGIN)
    fly(link, 0.0)
    fly(link, 0.004)
    first = link.reply(armed=True)
    assert feed_step(link, 0.004) == REPEAT and link.reply(armed=True) is first
    assert feed_step(link, 0.0) == STALE
    assert (link.stats.repeated, link.stats.stale, link.stats.steps) == (1, 1, 2)


def test_gaps_in_the_simulators_time_count_as_missed_steps():
    link = HilLink(Params(), origin=ORIGIN)
    for t in (0.0, 0.004, 0.008, 0.020, 0.024):  # 0.012 and 0.016 never came
        fly(link, t)
    assert link.stats.missed == 2


def test_a_simulator_whose_time_goes_back_has_restarted():
    link = HilLink(Params(), origin=ORIGIN)
    fly(link, 5.0)
    with pytest.raises(HilError, match="restarted"):
        feed_step(link, 0.0)


def test_a_unix_time_clock_starts_at_zero():
    link = HilLink(Params(), origin=ORIGIN)
    t0 = 1_700_000_000.0
    link.handle(hp.encode_sensor(t0, IMU), 0.0)
    link.read(0.0)
    link.handle(hp.encode_sensor(t0 + 0.004, IMU), 0.0)
    assert link.time_s == pytest.approx(0.004, abs=1e-9)


def derived_run(params: Params, seed: int = 0, seconds: float = 2.0) -> list:
    """A minimal simulator (HIL_SENSOR with the IMU only, and HIL_STATE_QUATERNION) flying north at 1 m/s."""
    link = HilLink(params, seed=seed, derive=DerivedSensors)
    out = []
    for k in range(round(seconds * 250)):
        t = k * 0.004
        out.append(fly(link, t, x=1.0 * t))
    return out


def test_gps_baro_and_mag_are_derived_from_the_ground_truth_when_the_parameters_say():
    params = Params()
    plain = derived_run(params)
    assert all(r.position is None and r.baro is None and r.mag is None for r in plain)
    for name in ("SENS_EN_GPSSIM", "SENS_EN_BAROSIM", "SENS_EN_MAGSIM"):
        params.set(name, 1)
    derived = derived_run(params)
    fixes = [r.position for r in derived if r.position is not None]
    baros = [r.baro for r in derived if r.baro is not None]
    mags = [r.mag for r in derived if r.mag is not None]
    # SIL's sensor models at their rates: GPS 10 Hz (0.15 s late), baro 50 Hz, mag 100 Hz, over 2 s.
    assert 17 <= len(fixes) <= 20 and len(baros) == 100 and len(mags) == 200
    assert all(f.num_sats >= 4 and math.isfinite(f.vx_m_s) for f in fixes)  # a GNSS receiver, with velocity
    errors = [f.x_m - f.timestamp_s for f in fixes]  # truth north = 1 m/s * t at the fix's own time
    assert max(abs(e) for e in errors) < 3.0 and len({round(e, 6) for e in errors}) > 1  # noisy, metre-class
    assert all(abs(b.alt_m - 488.0) < 2.0 for b in baros)
    assert all(0.4 < math.sqrt(m.x_ga ** 2 + m.y_ga ** 2 + m.z_ga ** 2) < 0.56 for m in mags)  # ~0.48 gauss


def test_the_derived_noise_is_seeded():
    params = Params()
    params.set("SENS_EN_GPSSIM", 1)
    a = [r.position for r in derived_run(params, seed=3, seconds=1.0) if r.position]
    b = [r.position for r in derived_run(params, seed=3, seconds=1.0) if r.position]
    c = [r.position for r in derived_run(params, seed=4, seconds=1.0) if r.position]
    assert a == b and a != c


def test_with_the_parameter_set_the_simulators_own_sample_is_not_used():
    params = Params()
    params.set("SENS_EN_MAGSIM", 1)
    link = HilLink(params, origin=ORIGIN, derive=DerivedSensors)
    feed_step(link, 0.0, mag=True)
    mag = link.read(0.0).mag
    assert mag is not None and mag.x_ga != pytest.approx(0.2, abs=1e-6)  # SIL's field and noise, not the 0.2 sent


def test_advice_names_the_parameter_for_what_the_simulator_does_not_send():
    params = Params()
    link = HilLink(params)
    for k in range(10):
        fly(link, k * 0.004)
    advice = " | ".join(link.advice())
    assert "no HIL_GPS" in advice and "SENS_EN_GPSSIM 1" in advice
    assert "no baro" in advice and "SENS_EN_BAROSIM 1" in advice
    assert "no mag" in advice and "SENS_EN_MAGSIM 1" in advice
    params.set("LOOP_HZ", 500)
    assert any("steps at 250 Hz but LOOP_HZ is 500" in a for a in link.advice())
    for name in ("SENS_EN_GPSSIM", "SENS_EN_BAROSIM", "SENS_EN_MAGSIM", "LOOP_HZ"):
        params.set(name, params.spec(name).default if name == "LOOP_HZ" else 1)
    assert link.advice() == []
