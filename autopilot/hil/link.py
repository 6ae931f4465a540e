"""The autopilot's side of HIL: a sensor source fed by a simulator's HIL_* messages and a motor sink
answering with HIL_ACTUATOR_CONTROLS, as PX4's ``simulator_mavlink`` module is. No sockets and no clock:
the runner (``autopilot.runtime.hil``) hands in each decoded message and the wall time it arrived.

One HIL_SENSOR is one step of the vehicle's loop, and its ``time_usec`` is the vehicle's clock (PX4 sets its
clock from it); the HIL_GPS (or motion-capture ODOMETRY) and HIL_STATE_QUATERNION that came before it belong
to that step. A HIL_SENSOR
repeating the step just flown (a simulator re-sending over UDP) is answered again without flying it twice.

Not every simulator sends every sensor (some send only HIL_SENSOR and HIL_STATE_QUATERNION). As PX4's
``sensor_gps_sim``, ``sensor_baro_sim`` and ``sensor_mag_sim`` do, and switched by the same parameters
(SENS_EN_GPSSIM, SENS_EN_BAROSIM, SENS_EN_MAGSIM), the GPS, barometer and magnetometer can instead be
derived from the simulator's ground truth (HIL_STATE_QUATERNION) with seeded noise, by the SIL's own sensor
models (``autopilot.sim.sensors.DerivedSensors``, handed in by the runtime: GPS, BARO, MAG_SIL; the field
has no declination, as in SIL). With a
parameter at 1 the simulator's own sample of that sensor is not used.

The local frame starts at the first position the simulator reports (HIL_STATE_QUATERNION, else HIL_GPS),
unless an origin is given: our simulator's vehicle starts parked at the origin, so the frames agree.

Statistics (``HilStats``): the round trip as the autopilot sees it (reply sent -> next HIL_SENSOR: the
network both ways and the simulator's step), the compute time (HIL_SENSOR in -> reply out), steps the
simulator skipped (gaps in ``time_usec``), steps repeated and stale.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Protocol, TypeVar

from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import NAN, BaroSample, MagSample, MotorOutputs, PositionFix, VehicleTruth
from autopilot.core.topics import Readings
from autopilot.hil import protocol as hp

if TYPE_CHECKING:
    from pymavlink.dialects.v20 import development as mavlink

    from autopilot.core.params import Params

NOTHING, NEW_STEP, REPEAT, STALE = 0, 1, 2, 3  # what a message meant for the loop
UNIX_EPOCH_US = 10**15  # a HIL_SENSOR time above this (2001 on) is UNIX time: the clock starts at the first
WENT_BACK_S = 1.0  # the simulator's time going back more than this: it restarted
POSITION_MESSAGES = {"HIL_GPS", "ODOMETRY", "VISION_POSITION_ESTIMATE"}


class HilError(RuntimeError):
    """The simulator did something the link cannot follow (its clock went back: it restarted)."""


S_co = TypeVar("S_co", covariant=True)


class SampleModel(Protocol[S_co]):
    """A sensor model deriving one sensor's samples from the ground truth (None: no sample this step)."""

    def sample(self, truth: VehicleTruth) -> S_co | None: ...


class DerivedModels(Protocol):
    """What ``derive`` builds (``autopilot.sim.sensors.DerivedSensors``): the models of GPS, baro and mag."""

    @property
    def gps(self) -> SampleModel[PositionFix]: ...

    @property
    def baro(self) -> SampleModel[BaroSample]: ...

    @property
    def mag(self) -> SampleModel[MagSample]: ...


def percentile(values: Iterable[float], q: float) -> float:
    s = sorted(values)
    if not s:
        return NAN
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


class HilStats:
    """Counts and recent durations of a lockstep link, either end. Durations in seconds."""

    KEEP = 4096  # recent samples kept for the percentiles

    def __init__(self) -> None:
        self.steps = 0
        self.missed = 0  # steps the peer never delivered (gaps), or re-sent for want of an answer
        self.repeated = 0  # a step delivered twice
        self.stale = 0  # answers for an earlier step, ignored
        self.round_trip_s: deque[float] = deque(maxlen=self.KEEP)
        self.compute_s: deque[float] = deque(maxlen=self.KEEP)
        self.max_round_trip_s = 0.0

    def add_round_trip(self, seconds: float) -> None:
        self.round_trip_s.append(seconds)
        self.max_round_trip_s = max(self.max_round_trip_s, seconds)

    def summary(self, what: str = "round trip") -> str:
        rt = self.round_trip_s
        if not rt:
            return f"{self.steps} steps, no {what} measured yet, {self.missed} missed"
        ms = 1e3
        text = (f"{what} median {percentile(rt, 0.5) * ms:.2f} ms, p99 {percentile(rt, 0.99) * ms:.2f} ms, "
                f"max {self.max_round_trip_s * ms:.1f} ms; {self.steps} steps, {self.missed} missed")
        if self.repeated or self.stale:
            text += f", {self.repeated} repeated, {self.stale} stale"
        return text


class HilLink:
    """The vehicle's sensor source and motor sink over a simulator's HIL messages (see the module doc)."""

    def __init__(self, params: Params, seed: int = 0, origin: tuple[float, float, float] | None = None,
                 derive: Callable[[int, float], DerivedModels] | None = None) -> None:
        """``derive(seed, origin_alt_m)`` builds the models that derive GPS, baro and mag from the ground truth
        (``autopilot.sim.sensors.DerivedSensors``: attributes ``gps``, ``baro``, ``mag``, each with
        ``sample(truth)``); the runtime hands it in, so this package needs none of the simulator's code. None:
        nothing is derived, whatever SENS_EN_*SIM say."""
        self.params = params
        self.seed = seed
        self._derive = derive
        self.geo: GeoOrigin | None = None
        self.derived: DerivedModels | None = None
        if origin is not None:
            self._set_origin(origin)
        self.stats = HilStats()
        self.time_s = NAN  # the step being flown, on the vehicle's clock
        self.time_usec = -1  # that step's HIL_SENSOR time as sent (the reply carries it back)
        self.period_us = 0  # the simulator's step, learned from HIL_SENSOR times
        self.pending = False  # a step arrived and is not flown yet
        self.truth: VehicleTruth | None = None  # the simulator's ground truth, latest
        self.motors = MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0)
        self.seen: dict[str, int] = {}  # message type -> how many arrived
        self._epoch_us = 0
        self._sensor_bits_seen = 0  # every fields_updated bit any HIL_SENSOR had
        self._sensor: mavlink.MAVLink_hil_sensor_message | None = None
        self._state: mavlink.MAVLink_hil_state_quaternion_message | None = None
        self._positions: list[mavlink.MAVLink_message] = []  # HIL_GPS, ODOMETRY, VISION_POSITION_ESTIMATE of this step
        self._reply: mavlink.MAVLink_hil_actuator_controls_message | None = None
        self.arrival_s = NAN  # wall time this step's HIL_SENSOR arrived
        self._replied_s = NAN

    # --- the frame ---
    @property
    def origin(self) -> tuple[float, float, float] | None:
        g = self.geo
        return None if g is None else (g.lat_deg, g.lon_deg, g.alt_m)

    def _set_origin(self, origin: tuple[float, float, float]) -> None:
        self.geo = GeoOrigin(*origin)
        self.derived = None if self._derive is None else self._derive(self.seed, self.geo.alt_m)

    # --- messages in ---
    def handle(self, msg: mavlink.MAVLink_message, arrival_s: float) -> int:
        """Take one message from the simulator (``arrival_s``: wall time, for the statistics); returns NEW_STEP
        when it is the HIL_SENSOR of a step to fly, REPEAT for the step just flown again, STALE, or NOTHING."""
        kind = msg.get_type()
        self.seen[kind] = self.seen.get(kind, 0) + 1
        if kind == "HIL_SENSOR":
            return self._on_sensor(msg, arrival_s)
        if kind == "HIL_STATE_QUATERNION":
            if self.geo is None and msg.lat != 0 and msg.lon != 0:
                self._set_origin(hp.gps_origin(msg))
            self._state = msg
        elif kind == "HIL_GPS":
            if self.geo is None and msg.fix_type >= hp.FIX_3D:
                self._set_origin(hp.gps_origin(msg))
            self._positions.append(msg)
        elif kind in ("ODOMETRY", "VISION_POSITION_ESTIMATE"):
            self._positions.append(msg)
        return NOTHING

    def _on_sensor(self, msg: mavlink.MAVLink_hil_sensor_message, arrival_s: float) -> int:
        if msg.id != 0:
            return NOTHING  # a second IMU: PX4 too steps on sensor 0 only
        t_us = msg.time_usec
        last = self.time_usec
        if last < 0 and t_us > UNIX_EPOCH_US:
            self._epoch_us = t_us
        if last >= 0:
            if t_us == last:
                self.stats.repeated += 1
                return REPEAT
            if t_us < last:
                if last - t_us > WENT_BACK_S * 1e6:
                    raise HilError(f"the simulator's time went back from {(last - self._epoch_us) * 1e-6:.3f} s "
                                   f"to {(t_us - self._epoch_us) * 1e-6:.3f} s: it restarted; restart the autopilot "
                                   f"too")
                self.stats.stale += 1
                return STALE
            gap = t_us - last
            if self.period_us == 0 or gap < self.period_us:
                self.period_us = gap
            elif gap * 2 > 3 * self.period_us:
                self.stats.missed += round(gap / self.period_us) - 1
            if math.isfinite(self._replied_s):
                self.stats.add_round_trip(arrival_s - self._replied_s)
        self.time_usec = t_us
        self.time_s = (t_us - self._epoch_us) * 1e-6
        self._sensor_bits_seen |= msg.fields_updated
        self._sensor = msg
        self.arrival_s = arrival_s
        self.pending = True
        return NEW_STEP

    # --- the vehicle's sensor source ---
    def read(self, now_s: float) -> Readings:
        """This step's samples; GPS, baro and mag derived from the ground truth where the parameters say."""
        self.pending = False
        if self._sensor is None:
            return Readings(None, None, None, None)
        imu, mag, baro = hp.decode_sensor(self._sensor, now_s)
        self._sensor = None
        geo = self.geo
        position: PositionFix | None = None
        if geo is not None:
            if self._state is not None:
                truth = hp.decode_state(self._state, geo, now_s)
                if truth is not None:
                    self.truth = truth
                self._state = None
            for m in self._positions:
                fix = hp.decode_gps(m, geo, now_s) if m.get_type() == "HIL_GPS" else hp.decode_mocap(m, now_s)
                if fix is not None:
                    position = fix
        self._positions.clear()
        p, derived, truth = self.params, self.derived, self.truth
        if derived is not None and truth is not None:
            if p["SENS_EN_GPSSIM"]:
                position = derived.gps.sample(truth)
            if p["SENS_EN_BAROSIM"]:
                baro = derived.baro.sample(truth)
            if p["SENS_EN_MAGSIM"]:
                mag = derived.mag.sample(truth)
        return Readings(imu, mag, baro, position)

    # --- the vehicle's motor sink ---
    def write(self, motors: MotorOutputs) -> None:
        self.motors = motors

    def reply(self, armed: bool) -> mavlink.MAVLink_hil_actuator_controls_message:
        """The HIL_ACTUATOR_CONTROLS answering the step just flown (the same again for a REPEAT)."""
        if self._reply is None or self._reply.time_usec != self.time_usec:
            self._reply = hp.encode_actuators(self.time_usec * 1e-6, self.motors, armed)
        return self._reply

    def replied(self, sent_s: float) -> None:
        """The reply went out at wall time ``sent_s``: the step is done."""
        if math.isfinite(self.arrival_s):
            self.stats.compute_s.append(sent_s - self.arrival_s)
        self._replied_s = sent_s
        self.stats.steps += 1

    # --- what the operator should know ---
    @property
    def rate_hz(self) -> float:
        return 1e6 / self.period_us if self.period_us else NAN

    def advice(self) -> list[str]:
        """What the simulator does not send that the vehicle needs, and the parameter that fixes it."""
        p, seen = self.params, self.seen
        state = "HIL_STATE_QUATERNION" in seen
        out = []
        for param, needed, wire, what in (
            ("SENS_EN_GPSSIM", True, bool(seen.keys() & POSITION_MESSAGES), "HIL_GPS (nor ODOMETRY)"),
            ("SENS_EN_BAROSIM", bool(p["EST_USE_BARO"]), self._sensor_had(hp.BARO_BITS), "baro in HIL_SENSOR"),
            ("SENS_EN_MAGSIM", bool(p["ATT_USE_MAG"]), self._sensor_had(hp.MAG_BITS), "mag in HIL_SENSOR"),
        ):
            if p[param] and not state:
                out.append(f"HIL: {param} is 1 but the simulator sends no HIL_STATE_QUATERNION to derive it from")
            elif needed and not wire and not p[param]:
                out.append(f"HIL: the simulator sends no {what}; set {param} 1 to derive it from its ground truth")
        loop_hz = p["LOOP_HZ"]
        if self.period_us and abs(self.rate_hz - loop_hz) > 0.1 * loop_hz:
            out.append(f"HIL: the simulator steps at {self.rate_hz:.0f} Hz but LOOP_HZ is {loop_hz}")
        return out

    def _sensor_had(self, bits: int) -> bool:
        return self._sensor_bits_seen & bits == bits
