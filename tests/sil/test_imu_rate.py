"""The IMU rate fault in lockstep SIL (issue 10): the IMU at a tenth of its rate (MAV_CMD_INJECT_FAILURE's SLOW, one
sample in ten: 25 Hz) is judged within 0.2 s from the new samples counted (estimation/sensor_checks.ImuRateMonitor),
said (STATUSTEXT, the flight log), and the vehicle lands with its cascade run on each new sample, the motors held
between them. Before, the rate loop ran every tick on the stale gyro and the vehicle wobbled off and crashed 4-25 m
away, 1.2-4.3 s later (tools/fault_campaign_results.md)."""

from __future__ import annotations

import math

from pyulog import ULog

from autopilot.core import failures as F
from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_ANNOUNCEMENT, T_IMU, T_MOTORS
from autopilot.estimation.sensor_checks import IMU_RATE_WINDOW_S
from autopilot.runtime.assemble import flight_logger
from autopilot.runtime.sil import Sil
from tools.experiments import paper

EXPECTED = "Failsafe: IMU rate 25 Hz, expected 250 Hz"


class Tap:
    """Every message of a topic with the tick it arrived in."""

    def __init__(self, sil: Sil, topic: str) -> None:
        self.got: list[tuple[float, object]] = []
        sil.bus.subscribe(topic, lambda m: self.got.append((sil.now_s, m)))


def hovering(seed: int = 0, alt_m: float = 2.5, before=lambda sil: None) -> Sil:
    sil = Sil(seed=seed)
    before(sil)
    paper._hover(sil, alt_m, 2.0)
    sil.params.set("SYS_FAILURE_EN", 1)
    return sil


def test_a_slow_imu_in_the_air_is_judged_at_once_and_lands_with_the_cascade_on_each_new_sample(tmp_path):
    loggers = []
    sil = hovering(0, before=lambda sil: loggers.append(flight_logger(sil, tmp_path / "log", lambda: 1.7e9)))
    v, c = sil.vehicle, sil.vehicle.commander
    logger = loggers[0]
    assert logger.active
    path = logger.path
    said, imu, motors = Tap(sil, T_ANNOUNCEMENT), Tap(sil, T_IMU), Tap(sil, T_MOTORS)
    sil.run_for(0.5)
    assert v.imu_rate.rate_hz == 250.0 and not v.imu_rate.low  # the healthy hover: every tick a sample
    assert not any(a.text.startswith("Failsafe") for _, a in said.got)
    t = sil.truth
    x0, y0, alt0 = t.x_m, t.y_m, -t.z_m
    assert sil.failures.inject(F.UNIT_GYRO, F.SLOW, 0).ok
    t0 = sil.now_s
    assert sil.run_until(lambda: c.mode.name is FlightMode.LAND, 1.0)
    fired = sil.now_s - t0
    # Within the window, not the 1.2-4.3 s the tilt monitor and the attitude-failure detector took.
    assert IMU_RATE_WINDOW_S - 0.05 <= fired <= IMU_RATE_WINDOW_S + 0.02, fired
    texts = [a.text for _, a in said.got]
    assert f"{EXPECTED}, LAND" in texts, texts
    t_fault = sil.now_s
    # It lands where it was, slowly; truth every tick.
    far = high = 0.0
    touchdown = math.nan
    prev = sil.truth

    def watch(now_s: float) -> None:
        nonlocal far, high, touchdown, prev
        t = sil.truth
        far = max(far, math.hypot(t.x_m - x0, t.y_m - y0))
        high = max(high, -t.z_m)
        if t.on_ground and not prev.on_ground and math.isnan(touchdown):
            touchdown = math.sqrt(prev.vx_m_s ** 2 + prev.vy_m_s ** 2 + prev.vz_m_s ** 2)
        prev = t

    sil.services.append(watch)
    assert sil.run_until(lambda: not c.armed, 15.0), c.mode.name
    texts = [a.text for _, a in said.got]
    assert "Disarmed: landed" in texts, texts
    assert not any("attitude failure" in x or "motors cut" in x for x in texts), texts
    assert far < 1.0, far  # measured 0.1 m (seeds 0-2, takeoff/hover/landing phases: 0.0-0.1 m)
    assert high < alt0 + 0.5, (high, alt0)
    # Measured 0.7-0.8 m/s, LAND's MPC_LAND_SPEED (1.4-1.5 while the modes stepped by the 40 ms gap every tenth
    # tick, 1.9 times the time); the bound is 3.
    assert touchdown < 1.1, touchdown
    # The mechanism: after the fault the motors changed only on ticks that brought a new IMU sample, and the
    # samples came at 25 Hz.
    new_sample_ticks = {round(now * 1e6) for now, _ in imu.got if now > t_fault}
    assert 20 <= len(new_sample_ticks) / (sil.now_s - t_fault) <= 30
    t_disarm = next(now for now, a in said.got if a.text == "Disarmed: landed")
    changed = 0
    last = None
    for now, m in motors.got:
        if now >= t_disarm - 1e-9:
            break  # the disarm zeroes them, at once
        if now <= t_fault:
            last = m
            continue
        if last is not None and m[1:] != last[1:]:
            changed += 1
            assert round(now * 1e6) in new_sample_ticks, now  # held between samples
        last = m
    assert changed > 10
    # The flight log has it too.
    sil.run_for(0.1)
    logger.close()
    log = ULog(str(path))
    assert any(m.message.startswith(EXPECTED) for m in log.logged_messages)


def test_an_intermittent_imu_at_half_its_rate_is_no_rate_fault_and_a_slow_one_is_no_ready_to_arm():
    """INTERMITTENT (each sample lost with probability 0.5: 125 Hz on average) flies on: half of its 0.2 s windows
    are under half the nominal rate, none under a fifth. On the ground, a slow IMU fails the pre-arm check."""
    sil = hovering(2)
    c = sil.vehicle.commander
    said = Tap(sil, T_ANNOUNCEMENT)
    assert sil.failures.inject(F.UNIT_GYRO, F.INTERMITTENT, 0).ok
    sil.run_for(5.0)
    assert c.armed and c.mode.name is FlightMode.HOLD
    assert not any("IMU rate" in a.text for _, a in said.got), said.got
    assert 75.0 <= sil.vehicle.imu_rate.rate_hz <= 175.0
    assert sil.failures.inject(F.UNIT_GYRO, F.OK, 0).ok
    assert c.set_mode(FlightMode.LAND).ok
    assert sil.run_until(lambda: not c.armed, 15.0)
    assert sil.failures.inject(F.UNIT_GYRO, F.SLOW, 0).ok
    sil.run_for(0.5)
    check = c.prearm_check()
    assert not check.ok and check.reason == "Preflight Fail: IMU rate 25 Hz, expected 250 Hz", check
    assert not c.arm().ok and not c.armed
