"""The simulator and the autopilot in one process over a real loopback socket, stepped alternately: HIL flies
the shipped square scenario as SIL does (to the millimetre), a minimal simulator is flown on sensors derived from
its ground truth, and a lost UDP answer is recovered without flying a step twice."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.core.messages import FlightMode
from autopilot.core.params import Params
from autopilot.core.topics import T_ANNOUNCEMENT
from autopilot.runtime import scenario
from autopilot.runtime.sil import Sil
from tests.hil.helpers import REPO, SQUARE, LoopbackPair
from tools.experiments.metrics import all_points_passed, cross_track_error

SQUARE_TXT = scenario.load(REPO / "tools" / "scenarios" / "square.txt")


def _fly(loop) -> np.ndarray:
    """square.txt flown on ``loop``; the truth (t, x, y, z) of every step from t = 0.1 s (both loops have
    flown some steps by then: the HIL pair flies its first while connecting)."""
    rows = []

    def record(now_s: float) -> None:
        t = loop.truth
        if t.timestamp_s > 0.1:
            rows.append((t.timestamp_s, t.x_m, t.y_m, t.z_m))

    loop.run_for(0.1)
    loop.services.append(record)
    scenario.run(loop, SQUARE_TXT, "square.txt")
    return np.array(rows)


def _cross_track(track: np.ndarray):
    air = -track[:, 3] > 2.0  # from the climb through 2 m to the descent through it: the square at 2.5 m
    return cross_track_error(track[air, 1], track[air, 2], SQUARE, (0.0, 0.0))


def test_hil_flies_the_square_scenario_as_sil_does():
    pair = LoopbackPair("tcp")
    try:
        hil = _fly(pair)
    finally:
        pair.close()
    sil = _fly(Sil(Params(), seed=0))  # the table's parameters on both sides (Sil alone picks mocap's EKF2_HGT_REF)
    n = min(len(hil), len(sil))
    assert abs(len(hil) - len(sil)) <= 1 and n > 5000
    assert np.max(np.abs(hil[:n, 0] - sil[:n, 0])) < 1e-9  # step for step
    # The same world and seed on both sides of the link: the tracks differ by float32 rounding on the wire.
    assert np.max(np.hypot(hil[:n, 1] - sil[:n, 1], hil[:n, 2] - sil[:n, 2])) < 0.005
    assert np.max(np.abs(hil[:n, 3] - sil[:n, 3])) < 0.005
    hil_ct, sil_ct = _cross_track(hil), _cross_track(sil)
    assert hil_ct.max_m < 0.2 and hil_ct.max_m == pytest.approx(sil_ct.max_m, abs=0.005)
    assert pair.sim.stats.missed == 0 and pair.runner.link.stats.missed == 0
    assert pair.sim.stats.steps == pair.runner.ticks  # one answer per step


def test_a_minimal_simulator_is_flown_on_gps_baro_and_mag_derived_from_its_ground_truth():
    minimal = dict(send_gps=False, send_mag=False, send_baro=False)  # HIL_SENSOR (IMU) + HIL_STATE_QUATERNION
    pair = LoopbackPair("tcp", **minimal)
    try:
        c = pair.vehicle.commander
        told = []
        pair.bus.subscribe(T_ANNOUNCEMENT, lambda a: told.append(a.text))
        pair.run_for(2.5)  # past the advice
        assert any("no HIL_GPS" in t and "SENS_EN_GPSSIM 1" in t for t in told), told
        assert "no valid position estimate" in c.prearm_check().reason  # without a position it will not arm
        assert not pair.vehicle.local_position.xy_valid
    finally:
        pair.close()
    params = Params()
    for name in ("SENS_EN_GPSSIM", "SENS_EN_BAROSIM", "SENS_EN_MAGSIM"):
        params.set(name, 1)
    pair = LoopbackPair("tcp", params=params, **minimal)
    try:
        track = _fly(pair)
        c = pair.vehicle.commander
        # Landed and disarmed; as PX4, back in the mode last chosen that allows arming (the mission's).
        assert c.mode is c.modes[FlightMode.MISSION] and not c.armed and c.landed
    finally:
        pair.close()
    ct = _cross_track(track)
    assert ct.max_m < 1.2, ct  # GPS-class: SIL's gps profile flies this square within 0.56 m
    air = -track[:, 3] > 2.0
    assert all_points_passed(track[air, 1:3], SQUARE, radius_m=1.0)


def test_a_lost_udp_answer_is_recovered_by_the_resend_without_flying_the_step_twice():
    pair = LoopbackPair("udp")
    try:
        pair.run_for(0.2)
        ticks = pair.runner.ticks
        runner_end = pair.runner.connection
        real_send = runner_end.send
        runner_end.send = lambda *msgs: None  # this answer is lost on the way
        pair.sim.send_step()
        assert pair.runner.step(1.0)
        runner_end.send = real_send
        assert not pair.sim.await_reply(0.05)
        pair.sim.connection.send(*pair.sim._sent)  # what HilSimulator.step does after RESEND_S
        assert not pair.runner.step(0.2)  # the repeat is answered, and no new step came
        assert pair.sim.await_reply(1.0)
        pair.sim.finish_step()
        assert pair.runner.ticks == ticks + 1  # flown once
        assert pair.runner.link.stats.repeated == 1
        pair.run_for(0.1)
        assert pair.runner.link.stats.missed == 0
    finally:
        pair.close()
