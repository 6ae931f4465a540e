"""Lockstep when one end goes silent, each end a real process and the other played by the test:

- ``autopilot sim`` over UDP against a test autopilot that loses a step (the simulator re-sends it) and then
  stops answering (the simulator holds time and says so, and says so again when it answers);
- ``autopilot hil``, in an interpreter that cannot import jsbsim (as on the Pi), against a test simulator that
  sends only HIL_SENSOR and HIL_STATE_QUATERNION (the autopilot answers each step once, in PX4's format, and
  advises the parameter for the missing GPS) and then stops (the autopilot tells its ground station by
  STATUSTEXT, and again when the simulator is back).
"""

from __future__ import annotations

import time

from pymavlink import mavutil

from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import ImuSample, MotorOutputs, VehicleTruth
from autopilot.hil import protocol as hp
from autopilot.hil.transport import HilSocket
from tests.hil.helpers import AUTOPILOT, AUTOPILOT_WITHOUT_JSBSIM, Proc, StatusTexts, free_port

M = mavutil.mavlink
ZERO = MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0)


def _sensor(msgs):
    return next((m for m in msgs if m.get_type() == "HIL_SENSOR"), None)


def _next_sensor(sock: HilSocket, timeout_s: float = 10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = _sensor(sock.receive(0.2))
        if m is not None:
            return m
    raise AssertionError(f"no HIL_SENSOR within {timeout_s} s")


def test_the_simulator_resends_a_lost_step_and_reports_a_silent_autopilot(tmp_path):
    autopilot = HilSocket.udp_bind("127.0.0.1", 0)
    port = autopilot.local_address[1]
    sim = Proc([*AUTOPILOT, "sim", "--udp", f"127.0.0.1:{port}", "--speed", "max", "--timeout-s", "1"])
    try:
        answered: list[int] = []
        lost = None
        while len(answered) < 30:
            m = _next_sensor(autopilot)
            if answered and m.time_usec == answered[-1]:
                pass  # a step we answered, sent again because we were slow (a loaded machine): answer again
            elif len(answered) == 10 and lost is None:
                lost = m.time_usec  # this step is "lost": not answered, so the simulator must send it again
                continue
            else:
                answered.append(m.time_usec)
            autopilot.send(hp.encode_actuators(m.time_usec * 1e-6, ZERO, armed=False))
        assert answered == [4000 * k for k in range(30)] and lost == 40_000  # each step in order, lockstep
        held = _next_sensor(autopilot)  # step 30: now say nothing
        line = sim.expect(r"autopilot silent: no HIL_ACTUATOR_CONTROLS for step (\d+) \(t=([\d.]+) s\) within 1 s",
                          timeout_s=10.0, stream="err")
        assert (int(line.group(1)), float(line.group(2))) == (30, 0.12)
        again = _next_sensor(autopilot)
        assert again.time_usec == held.time_usec == 120_000  # time stood still: the same step again
        autopilot.send(hp.encode_actuators(again.time_usec * 1e-6, ZERO, armed=False))
        sim.expect(r"autopilot back after", timeout_s=10.0, stream="err")
        assert _next_sensor(autopilot).time_usec == 124_000  # and it goes on
        sim.interrupt()
        assert sim.wait() == 0
    finally:
        sim.kill()
        autopilot.close()
    summary = [line for line in sim.lines if line.startswith("simulator: round trip")]
    assert summary and "31 steps" in summary[-1], sim.lines[-5:]
    missed = int(summary[-1].split(" missed")[0].rsplit(" ", 1)[1])
    assert missed >= 2  # step 10 and step 30 were sent again (more only if this test was slow to answer)


class MinimalSimulator:
    """What some simulators send: HIL_STATE_QUATERNION and an IMU-only HIL_SENSOR, a vehicle parked at the origin."""

    ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)

    def __init__(self, conn: HilSocket) -> None:
        self.conn = conn
        self.k = 0
        self.replies: list = []

    def step(self) -> None:
        t = self.k * 0.004
        truth = VehicleTruth(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                             0.0, 0.0, -9.80665, True)
        imu = ImuSample(t, 0.0, 0.0, 0.0, 0.0, 0.0, -9.80665, 25.0)
        self.conn.send(hp.encode_state(truth, self.ORIGIN), hp.encode_sensor(t, imu))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            got = [m for m in self.conn.receive(0.2) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
            if got:
                self.replies += got
                self.k += 1
                return
        raise AssertionError(f"no HIL_ACTUATOR_CONTROLS for step {self.k}")


def test_the_autopilot_answers_a_minimal_simulator_and_reports_its_silence_to_the_ground_station(tmp_path):
    gcs_port = free_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    listener = HilSocket.tcp_listen("127.0.0.1", 0)
    hil = Proc([*AUTOPILOT_WITHOUT_JSBSIM, "hil", "--sim", f"tcp:127.0.0.1:{listener.getsockname()[1]}",
                "--timeout-s", "1", "--state-dir", str(tmp_path / "state"),
                "--mavlink", f"udpout:127.0.0.1:{gcs_port}"])
    texts = StatusTexts()

    def statustext_until(fragment: str, timeout_s: float = 10.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            text = None if m is None else texts.add(m)
            if text is not None and fragment in text:
                return text
        raise AssertionError(f"no STATUSTEXT with {fragment!r}; seen {texts.texts}")

    try:
        conn = HilSocket.tcp_accept(listener, 20.0)
        assert conn is not None, hil.lines
        sim = MinimalSimulator(conn)
        for _ in range(750):  # 3 s simulated
            sim.step()
        # One answer per step, each echoing its step's time, in PX4's format.
        assert [r.time_usec for r in sim.replies] == [4000 * k for k in range(750)]
        last = sim.replies[-1]
        assert last.flags == M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
        assert last.mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not last.mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert last.controls == [0.0] * 16  # disarmed: no output
        assert "SENS_EN_GPSSIM 1" in statustext_until("no HIL_GPS")
        text = statustext_until("simulator silent", timeout_s=10.0)  # we send nothing now
        assert "last step at 2.996 s" in text
        sim.step()
        assert sim.replies[-1].time_usec == 750 * 4000
        assert "back after" in statustext_until("simulator back")
        conn.close()  # the simulator leaves: the autopilot says so and ends
        assert hil.wait(20) == 0
    finally:
        hil.kill()
        listener.close()
        gcs.close()
    assert any("the simulator closed the connection" in line for line in hil.lines), hil.lines[-5:]
