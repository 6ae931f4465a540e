"""The simulated world as SIL and the HIL simulator both fly it: JSBSim and the sensor models."""

from __future__ import annotations

from autopilot.sim.airframe import NOMINAL, Airframe
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN, JSBSimQuad
from autopilot.sim.sensors import DEFAULT_GRADE, SensorSuite, sensor_grade


def build_world(
    loop_hz: int,
    seed: int = 0,
    position_profile: str = "mocap",
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    physics_hz: int = 1000,
    origin: tuple[float, float, float] = PX4_SITL_ORIGIN,
    ideal_sensors: bool = False,
    sensors: str = DEFAULT_GRADE,
    airframe: Airframe = NOMINAL,
) -> tuple[JSBSimQuad, SensorSuite]:
    """JSBSim and the sensor models as SIL flies them, stepped at ``loop_hz``: the HIL simulator
    (``autopilot.sim.hil_simulator``) builds the same world, so both fly the same vehicle and sensors.
    ``sensors`` names a grade of ``autopilot.sim.sensors.SENSOR_GRADES``; ``ideal_sensors`` is grade ``ideal``;
    ``airframe`` the vehicle JSBSim flies (the flight stack is not told)."""
    grade = sensor_grade("ideal" if ideal_sensors else sensors)
    if physics_hz % loop_hz:
        raise ValueError(f"physics rate {physics_hz} Hz must be a multiple of LOOP_HZ {loop_hz} Hz")
    sim = JSBSimQuad(physics_hz=physics_hz, origin=origin, wind_ned_m_s=wind_ned_m_s, airframe=airframe)
    suite = SensorSuite(seed, imu_hz=loop_hz, position_profile=position_profile, origin_alt_m=origin[2],
                        imu=grade.imu, mag=grade.mag, baro=grade.baro, ideal=grade.ideal)
    return sim, suite
