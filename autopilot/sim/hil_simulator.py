"""``autopilot sim``: our JSBSim quadrotor and sensor models as a simulator speaking PX4's simulator MAVLink
API, so it can drive this autopilot on another machine (a Pi) or PX4 itself.

The world is the SIL's (``autopilot.sim.world.build_world``: the same JSBSim model, MPU-6050, magnetometer,
barometer and position sensor, from one seed). Each step k, in lockstep as PX4's simulators do:

1. sample the sensors at the truth of time t_k and send, as one write, HIL_STATE_QUATERNION (ground truth),
   the position sensor's fix when it has one (HIL_GPS for the ``gps`` profile, ODOMETRY for ``mocap``), and
   HIL_SENSOR (IMU every step; mag and baro when they sampled, flagged in ``fields_updated``) stamped t_k;
2. wait for the HIL_ACTUATOR_CONTROLS answering step k (``time_usec`` >= t_k); PX4's quad-X order is mapped
   to ours at the protocol edge (``autopilot.hil.protocol``); disarmed means motors off;
3. integrate JSBSim to t_k + 1/rate with those motor commands.

Nothing advances while the autopilot is silent (that is lockstep); after ``timeout_s`` the operator is told,
and again when it answers. Over UDP a step unanswered for ``RESEND_S`` is sent again (a datagram may be
lost; the autopilot answers a repeated step without flying it twice) and counted as missed. ``--speed``
paces the steps to the wall clock; ``max`` runs as fast as both ends allow. The round trip (HIL_SENSOR out
-> HIL_ACTUATOR_CONTROLS in: the network both ways and the autopilot's tick) is measured here.

The motion-capture profile's 100 Hz fixes travel as ODOMETRY (see ``autopilot.hil.protocol``); PX4 files those as
motion-capture odometry, which its EKF2 does not fuse by default, so PX4 as the autopilot wants ``--profile gps``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import MotorOutputs, VehicleTruth
from autopilot.core.params import atomic_write_text
from autopilot.hil import protocol as hp
from autopilot.hil.link import HilStats
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from autopilot.sim.sensors import DEFAULT_GRADE
from autopilot.sim.world import build_world

if TYPE_CHECKING:
    from pymavlink.dialects.v20 import development as mavlink

    from autopilot.hil.transport import HilSocket

TRUTH_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad",
                 "armed", "m_fl", "m_fr", "m_rr", "m_rl")


class HilSimulator:
    RESEND_S = 0.1  # UDP: an unanswered step is sent again after this long
    WAIT_SLICE_S = 0.05  # how often a wait checks for silence

    def __init__(
        self,
        connection: HilSocket,
        seed: int = 0,
        position_profile: str = "mocap",
        wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        rate_hz: int = 250,
        physics_hz: int = 1000,
        origin: tuple[float, float, float] = PX4_SITL_ORIGIN,
        send_gps: bool = True,
        send_mag: bool = True,
        send_baro: bool = True,
        timeout_s: float = 1.0,
        log: Callable[[str], None] = print,
        wall_clock: Callable[[], float] = time.perf_counter,
        record: bool = False,
        sensors: str = DEFAULT_GRADE,
    ) -> None:
        """``connection``: a ``HilSocket`` to the autopilot. ``record`` keeps every step's truth for
        ``write_truth``. ``sensors``: the grade of the sensor models (``SENSOR_GRADES``); the product's own
        calibrations are the autopilot's to run (no simulated hands here: ``calibrated`` flies as ``datasheet``)."""
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s!r}")
        self.connection = connection
        self.rate_hz = int(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.sim, self.suite = build_world(self.rate_hz, seed, position_profile, wind_ned_m_s, physics_hz, origin,
                                           sensors=sensors)
        self.geo = GeoOrigin(*origin)
        self.wind = wind_ned_m_s
        self.send_gps, self.send_mag, self.send_baro = send_gps, send_mag, send_baro
        self.timeout_s = timeout_s
        self.log = log
        self.stats = HilStats()
        self.truth: VehicleTruth = self.sim.truth()
        self.motors = MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0)
        self.armed = False
        self.rows: list[tuple[float, ...]] | None = [] if record else None
        self._wall = wall_clock
        self._sent: tuple[mavlink.MAVLink_message, ...] = ()
        self._sent_s = math.nan
        self._step_us = 0
        self._answered = False  # the autopilot has answered a step: silence from now on is news

    @property
    def now_s(self) -> float:
        return self.truth.timestamp_s

    # --- one lockstep step, in three parts (a test can interleave an in-process autopilot) ---
    def send_step(self) -> None:
        """Sample the sensors at the current truth and send this step's messages."""
        truth = self.truth
        imu, mag, baro, fix = self.suite.sample(truth)
        msgs = [hp.encode_state(truth, self.geo, self.wind)]
        if fix is not None and self.send_gps:
            msgs.append(hp.encode_gps(fix, self.geo) if fix.num_sats > 0 else hp.encode_mocap(fix))
        msgs.append(hp.encode_sensor(truth.timestamp_s, imu, mag if self.send_mag else None,
                                     baro if self.send_baro else None))
        self._sent = tuple(msgs)
        self._step_us = hp.usec(truth.timestamp_s)
        self.connection.send(*msgs)
        self._sent_s = self._wall()

    def await_reply(self, timeout_s: float) -> bool:
        """Wait at most ``timeout_s`` for the HIL_ACTUATOR_CONTROLS of this step; True when it came."""
        deadline = self._wall() + timeout_s
        while True:
            for msg in self.connection.receive(max(0.0, deadline - self._wall())):
                if msg.get_type() != "HIL_ACTUATOR_CONTROLS":
                    continue
                if msg.time_usec and msg.time_usec < self._step_us:
                    self.stats.stale += 1  # the answer to a step sent twice, or older
                    continue
                self.stats.add_round_trip(self._wall() - self._sent_s)
                self.motors, self.armed = hp.decode_actuators(msg, self.truth.timestamp_s)
                self._answered = True
                return True
            if self._wall() >= deadline:
                return False

    def finish_step(self) -> VehicleTruth:
        """Integrate to the next step with the motor commands received."""
        if self.rows is not None:
            t, m = self.truth, self.motors
            self.rows.append((t.timestamp_s, t.x_m, t.y_m, t.z_m, t.vx_m_s, t.vy_m_s, t.vz_m_s, t.roll_rad,
                              t.pitch_rad, t.yaw_rad, int(self.armed), m.m_fl, m.m_fr, m.m_rr, m.m_rl))
        self.truth = self.sim.step(self.motors, self.dt_s)
        self.stats.steps += 1
        return self.truth

    def step(self) -> VehicleTruth:
        """One whole lockstep step: send, wait for the answer however long it takes, integrate."""
        self.send_step()
        udp = not self.connection.stream
        silent = resent = False
        resend_at = self.RESEND_S
        start = self._wall()
        while not self.await_reply(self.WAIT_SLICE_S):
            waited = self._wall() - start
            if udp and waited >= resend_at:
                resend_at += self.RESEND_S
                self.connection.send(*self._sent)
                if self._answered and not resent:
                    resent = True
                    self.stats.missed += 1  # a step whose answer did not come in time
            if self._answered and not silent and waited >= self.timeout_s:
                silent = True
                self.log(f"autopilot silent: no HIL_ACTUATOR_CONTROLS for step {self.stats.steps} "
                         f"(t={self.now_s:.3f} s) within {self.timeout_s:g} s; the simulation waits (lockstep)")
        if silent:
            self.log(f"autopilot back after {self._wall() - start:.1f} s; the simulation goes on")
        return self.finish_step()

    def run(self, speed: float = 1.0, duration_s: float | None = None, stop: Callable[[], bool] = lambda: False,
            every_s: float = 0.0, status: Callable[[], None] = lambda: None,
            sleep: Callable[[float], None] = time.sleep) -> None:
        """Step until ``stop()`` or ``duration_s`` simulated seconds, at ``speed`` times real time (inf: as fast
        as the autopilot answers); ``status()`` every ``every_s`` simulated seconds (0: never)."""
        start_wall, start_sim = self._wall(), self.now_s
        next_status = start_sim + every_s
        while not stop() and (duration_s is None or self.now_s - start_sim < duration_s - 0.5 * self.dt_s):
            self.step()
            if every_s and self.now_s >= next_status:
                next_status += every_s
                status()
            if math.isfinite(speed):
                ahead = (self.now_s - start_sim) / speed - (self._wall() - start_wall)
                if ahead > 0:
                    sleep(ahead)

    def status_line(self) -> str:
        t = self.truth
        return (f"[{t.timestamp_s:7.1f}s] sim: N {t.x_m:6.2f} E {t.y_m:6.2f} alt {-t.z_m:5.2f} m, "
                f"{'armed' if self.armed else 'disarmed'}; {self.stats.summary()}")

    def write_truth(self, path: str | Path) -> None:
        """The recorded truth as CSV (one row per step), written atomically."""
        lines = [",".join(TRUTH_COLUMNS)]
        lines += [",".join(f"{v:.6f}" if isinstance(v, float) else str(v) for v in row) for row in self.rows or ()]
        atomic_write_text(Path(path), "\n".join(lines) + "\n")


def read_truth(path: str | Path) -> dict[str, list[float]]:
    """A truth CSV written by ``write_truth``: column name -> values."""
    lines = Path(path).read_text().splitlines()
    names = lines[0].split(",")
    cols: dict[str, list[float]] = {n: [] for n in names}
    for line in lines[1:]:
        for n, v in zip(names, line.split(","), strict=True):
            cols[n].append(float(v))
    return cols
