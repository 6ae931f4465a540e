"""The autopilot sends HEARTBEAT on the simulator link from the moment it connects, as PX4's simulator_mavlink
does: a third-party simulator (RotorPy's PX4 bridge) waits for one before its first step, and a pair that waits
for each other never starts."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import development as M

from autopilot.core.params import Params
from autopilot.hil.transport import HilSocket
from autopilot.runtime.hil import HilRunner
from autopilot.sim.hil_simulator import HilSimulator

WAIT_S = 5.0


def _pair():
    listener = HilSocket.tcp_listen("127.0.0.1", 0)
    try:
        autopilot_end = HilSocket.tcp_connect("127.0.0.1", listener.getsockname()[1], timeout_s=WAIT_S)
        sim_end = HilSocket.tcp_accept(listener, WAIT_S)
    finally:
        listener.close()
    return autopilot_end, sim_end


def _heartbeats(sim_end: HilSocket, timeout_s: float) -> list:
    deadline = time.monotonic() + timeout_s
    got = []
    while not got and time.monotonic() < deadline:
        got = [m for m in sim_end.receive(0.05) if m.get_type() == "HEARTBEAT"]
    return got


def test_a_simulator_that_waits_for_the_heartbeat_gets_one_and_then_steps_it():
    autopilot_end, sim_end = _pair()
    try:
        runner = HilRunner(autopilot_end, Params(), origin=(47.397742, 8.545594, 488.0), timeout_s=1.0)
        assert runner.step(wait_s=0.05) is False  # nothing to fly yet: the simulator waits for us
        beats = _heartbeats(sim_end, WAIT_S)
        assert beats, "no HEARTBEAT on the simulator link before the first step"
        hb = beats[0]
        assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        # Now the simulator starts, as RotorPy's bridge does once it has heard the autopilot.
        sim = HilSimulator(sim_end, seed=0)
        for _ in range(5):
            sim.send_step()
            assert runner.step(WAIT_S), "the autopilot flew no step"
            assert sim.await_reply(WAIT_S), "the simulator got no HIL_ACTUATOR_CONTROLS"
            sim.finish_step()
        assert runner.ticks == 5
    finally:
        autopilot_end.close()
        sim_end.close()


def test_the_heartbeat_goes_on_once_a_second_while_the_simulator_is_silent():
    autopilot_end, sim_end = _pair()
    try:
        clock = [0.0]
        runner = HilRunner(autopilot_end, Params(), origin=(47.397742, 8.545594, 488.0), timeout_s=10.0,
                           wall_clock=lambda: clock[0])
        seen = 0
        for tick in range(35):  # 3.4 s of (injected) wall time, the simulator silent throughout
            clock[0] = tick * 0.1
            runner.step(wait_s=0.0)
            seen += len(_heartbeats(sim_end, 0.02))
        assert seen == 4  # at 0, 1, 2 and 3 s
    finally:
        autopilot_end.close()
        sim_end.close()
