"""A Gymnasium environment around the lockstep SIL: the policy flies the rate controller or the mixer, sees the
estimator.

``action_mode="rates"`` (``pyquad/Hover-v0``): the action goes in where an offboard ground station's body-rate
setpoint goes (MAVLink SET_ATTITUDE_TARGET with body rates): ``VehicleCommands.set_offboard_setpoint(RateSetpoint)``
in OFFBOARD. The policy replaces the position and attitude loops. ``action_mode="torque"``
(``pyquad/HoverTorque-v0``): the action is the mixer's input in place of the rate controller's output (PX4's
offboard thrust-and-torque); the rate loop is the policy's too. Either way the cascade below the action, the
estimators and the commander are the product's own, untouched.

- Action: ``Box(-1, 1, (4,))``: roll, pitch and yaw rate as fractions of ``max_rate_rad_s`` (body FRD), or roll,
  pitch and yaw torque in the mixer's own units (-1..1: one unit moves each motor's thrust fraction by one); then
  the collective thrust mapped from -1..1 to the mixer's 0..1.
- Observation: ``Box((13,))`` float32, all from the estimator as the vehicle publishes it on the bus, never the
  simulator's truth: position minus target (local NED, m), velocity (NED, m/s), attitude quaternion (w, x, y, z,
  body to NED), body rates (FRD, rad/s). ``OBS_NAMES`` names them.
- Reward: ``reward_fn(obs, action, info) -> float``, the caller's; ``hover_reward`` by default. ``info`` has the
  truth (``info["truth"]``, a ``VehicleTruth``), which a reward may judge by; the policy's input never does.
- Episodes: ``terminated`` when the vehicle touches the ground, disarms, leaves OFFBOARD (a failsafe) or its
  estimate is ``max_distance_m`` from the target; ``truncated`` after ``episode_s`` of simulated time.

Resets are a copy, not a rebuild: the environment flies the vehicle once (ground, gyro calibration, take-off,
hover at the hover point, OFFBOARD), then keeps that moment (``autopilot.runtime.snapshot.FlightSnapshot``: the
whole flight stack and sensor models pickled, the JSBSim executive left out, beside JSBSim's state). ``reset()``
unpickles the flight stack (~1-2 ms), puts JSBSim back through its ResetToInitialConditions
(``JSBSimQuad.restore_state``), restarts the sensors' noise on a stream drawn from the seed
(``SensorSuite.reseed_noise``: the turn-on errors, which the calibrations know, stay) and draws the target. The same
seed gives the same episode, bit for bit, and the same on the optional compiled build (``tools/build_compiled.py``)
as in pure Python.

Registered as ``pyquad/Hover-v0`` (a target within about a metre of the hover point, 10 s),
``pyquad/HoverTorque-v0`` (the same task on torques) and ``pyquad/Waypoint-v0`` (a target up to 4 m away, 15 s)
by importing this module, or ``autopilot`` after gymnasium;
``gymnasium.make("autopilot.runtime.gym_env:pyquad/Hover-v0")`` works from a bare shell.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import autopilot
from autopilot.control.mixer import MixerSaturation
from autopilot.control.rate import RateController
from autopilot.core.frames import GRAVITY_M_S2
from autopilot.core.messages import FlightMode, RateSetpoint, TorqueSetpoint, VehicleTruth
from autopilot.core.params import Params
from autopilot.core.topics import T_ATTITUDE, T_LOCAL_POSITION, T_STATUS
from autopilot.runtime.sil import Sil, profile_params
from autopilot.runtime.snapshot import FlightSnapshot

OBS_NAMES = ("ex_m", "ey_m", "ez_m", "vx_m_s", "vy_m_s", "vz_m_s", "qw", "qx", "qy", "qz", "p_rad_s", "q_rad_s",
             "r_rad_s")
# Bounds of the observation space: the episode ends long before the position error reaches them (max_distance_m);
# the rest are well beyond what the airframe reaches. Observations are clipped to them.
_OBS_HIGH = np.array([50.0] * 3 + [30.0] * 3 + [1.0] * 4 + [20.0] * 3, dtype=np.float32)

Info = dict[str, Any]  # gymnasium's info: truth, target_ned_m, time_s, reason
RewardFn = Callable[[np.ndarray, np.ndarray, Info], float]
ACTION_MODES = ("rates", "torque")
NAN = math.nan


def hover_reward(obs: np.ndarray, action: np.ndarray, info: Info) -> float:
    """1 per step at the target at rest, less half the true distance to it (m), a twentieth of the true speed
    (m/s) and a fiftieth of the true body rate (rad/s); an episode that ends early loses the steps it would have
    earned, which is the penalty for a crash."""
    t: VehicleTruth = info["truth"]
    tx, ty, tz = info["target_ned_m"]
    distance = math.sqrt((t.x_m - tx) ** 2 + (t.y_m - ty) ** 2 + (t.z_m - tz) ** 2)
    speed = math.sqrt(t.vx_m_s**2 + t.vy_m_s**2 + t.vz_m_s**2)
    rate = math.sqrt(t.p_rad_s**2 + t.q_rad_s**2 + t.r_rad_s**2)
    return 1.0 - 0.5 * distance - 0.05 * speed - 0.02 * rate


class TorqueAction:
    """The rate controller slot (``autopilot.core.slots.RateController``) of the torque action: the built-in PID
    flies the warm-up; once the environment hands over (``torque`` set) the policy's torques are the output, the
    rate setpoint ignored. A plug-in in the slot, not a change to the cascade: the vehicle flies it as any other
    (its motor-failure checks, which read the built-in's trim and the mixer's commands, then off)."""

    def __init__(self, params: Params) -> None:
        self.builtin = RateController.from_params(params)
        self.torque: TorqueSetpoint | None = None

    def update(self, sp: RateSetpoint, p: float, q: float, r: float, dt: float,
               saturation: MixerSaturation | None = None) -> TorqueSetpoint:
        if self.torque is None:
            return self.builtin.update(sp, p, q, r, dt, saturation)
        return self.torque

    def reset(self) -> None:
        self.builtin.reset()

    def params_updated(self, params: Params) -> None:
        self.builtin.params_updated(params)


class PyquadEnv(gym.Env):
    """The vehicle in lockstep SIL, flown through its rate controller or its mixer (see the module's docstring)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        reward_fn: RewardFn | None = None,
        target_offset_m: tuple[float, float, float] = (1.0, 1.0, 0.5),
        hover_alt_m: float = 2.0,
        episode_s: float = 10.0,
        action_hz: int = 50,
        max_rate_rad_s: float = 3.0,
        max_distance_m: float = 8.0,
        action_mode: str = "rates",
        world_seed: int = 0,
        position_profile: str = "mocap",
        sensors: str = "legacy",
        params: Params | None = None,
        render_mode: str | None = None,
    ) -> None:
        """``target_offset_m``: each episode's target is the hover point (``hover_alt_m`` above the take-off point)
        plus a uniform draw within +-these (north, east, down). ``world_seed``: the airframe's sensors (turn-on
        errors) and the warm-up flight; the episodes' seeds draw their targets and sensor noise. ``params``: the
        vehicle's parameters (default: the table's, for ``position_profile``). ``action_mode``: "rates" (the
        rate controller's input) or "torque" (the mixer's); ``max_rate_rad_s`` scales the rates only."""
        if render_mode is not None:
            raise ValueError(f"no render modes (got {render_mode!r}): the flight log and the truth in info show it")
        params = params if params is not None else profile_params(position_profile)
        loop_hz = int(params["LOOP_HZ"])
        if action_hz <= 0 or loop_hz % action_hz:
            raise ValueError(f"action_hz {action_hz} must divide LOOP_HZ {loop_hz}")
        if not (hover_alt_m > 0.5 and episode_s > 0.0 and max_rate_rad_s > 0.0 and max_distance_m > 0.0):
            raise ValueError("hover_alt_m > 0.5 m, episode_s, max_rate_rad_s and max_distance_m > 0 are needed")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode {action_mode!r}: one of {', '.join(ACTION_MODES)}")
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.reward_fn: RewardFn = reward_fn or hover_reward
        self.target_offset_m = tuple(float(v) for v in target_offset_m)
        self.hover_point_ned_m = (0.0, 0.0, -float(hover_alt_m))
        self.episode_s = float(episode_s)
        self.ticks_per_step = loop_hz // action_hz
        self.max_rate_rad_s = float(max_rate_rad_s)
        self.max_distance_m = float(max_distance_m)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = spaces.Box(-_OBS_HIGH, _OBS_HIGH, dtype=np.float32)

        plugins = {"rate_controller": TorqueAction} if action_mode == "torque" else None
        self.sil = Sil(params, seed=world_seed, position_profile=position_profile, sensors=sensors, plugins=plugins)
        self._warm_up()
        # The collective the vehicle hovered with when the snapshot was taken: a policy's feed-forward.
        assert self.sil.vehicle.torque_sp is not None  # it has flown: warmed up in the hover
        self.hover_thrust = float(self.sil.vehicle.torque_sp.thrust)
        self._snapshot = FlightSnapshot(self.sil)
        self._target: tuple[float, ...] = self.hover_point_ned_m
        self._start_s = self.sil.now_s
        self._ended = True  # until the first reset

    # --- the one flight every episode starts from ---

    def _warm_up(self) -> None:
        sil = self.sil
        c = sil.commands
        bus = sil.bus
        if not sil.run_until(lambda: bus.latest(T_STATUS).prearm_ok, timeout_s=60.0):
            raise RuntimeError(f"gym warm-up: never ready to arm ({bus.latest(T_STATUS).prearm_reason})")
        for result in (c.takeoff(-self.hover_point_ned_m[2]), c.arm()):
            if not result.ok:
                raise RuntimeError(f"gym warm-up: {result.reason}")
        # Take-off, then hold the hover point until the vehicle is still over it.
        sil.run_for(3.0)
        x, y, z = self.hover_point_ned_m
        if not (result := c.goto(x, y, z, 0.0)).ok:
            raise RuntimeError(f"gym warm-up: {result.reason}")

        def still() -> bool:
            p, a = bus.latest(T_LOCAL_POSITION), bus.latest(T_ATTITUDE)
            return (math.dist((p.x_m, p.y_m, p.z_m), self.hover_point_ned_m) < 0.05
                    and math.sqrt(p.vx_m_s**2 + p.vy_m_s**2 + p.vz_m_s**2) < 0.05
                    and math.sqrt(a.rollspeed_rad_s**2 + a.pitchspeed_rad_s**2 + a.yawspeed_rad_s**2) < 0.05)

        if not sil.run_until(still, timeout_s=30.0):
            raise RuntimeError("gym warm-up: the vehicle did not settle at the hover point")
        # Into OFFBOARD on a rate setpoint holding the collective the position loops found.
        assert self.sil.vehicle.torque_sp is not None  # it has flown: settled in the hover
        thrust = self.sil.vehicle.torque_sp.thrust
        c.set_offboard_setpoint(RateSetpoint(sil.now_s, 0.0, 0.0, 0.0, thrust), sil.now_s)
        if not (result := c.set_mode(FlightMode.OFFBOARD)).ok:
            raise RuntimeError(f"gym warm-up: OFFBOARD refused: {result.reason}")
        sil.step()

    # --- gymnasium ---

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, Info]:
        """``options``: ``{"target_ned_m": (x, y, z)}`` flies to that target instead of a drawn one."""
        super().reset(seed=seed)
        rng = self.np_random
        episode = int(rng.integers(0, 2**31 - 1))
        offset = tuple(float(rng.uniform(-h, h)) if h > 0.0 else 0.0 for h in self.target_offset_m)
        self.sil = self._snapshot.restore()
        self.sil.suite.reseed_noise(episode)
        if options and "target_ned_m" in options:
            self._target = tuple(float(v) for v in options["target_ned_m"])
        else:
            self._target = tuple(h + o for h, o in zip(self.hover_point_ned_m, offset, strict=True))
        self._start_s = self.sil.now_s
        self._ended = False
        obs = self._observation()
        return obs, self._info(obs, "")

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, Info]:
        if self._ended:
            raise RuntimeError("step() after the episode ended: call reset()")
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        sil = self.sil
        thrust = 0.5 * (float(a[3]) + 1.0)
        if self.action_mode == "torque":
            rc = sil.vehicle.rate_control
            assert isinstance(rc, TorqueAction)  # the torque mode's vehicle is built with it
            rc.torque = TorqueSetpoint(sil.now_s, float(a[0]), float(a[1]), float(a[2]), thrust)
            # OFFBOARD still wants its stream (COM_OF_LOSS_T): a rate setpoint whose rates are NaN, not
            # controlled (the torques fly them), and whose thrust is the action's, so no altitude hold.
            sp = RateSetpoint(sil.now_s, NAN, NAN, NAN, thrust)
        else:
            k = self.max_rate_rad_s
            sp = RateSetpoint(sil.now_s, float(a[0]) * k, float(a[1]) * k, float(a[2]) * k, thrust)
        result = sil.commands.set_offboard_setpoint(sp, sil.now_s)
        if not result.ok:
            raise RuntimeError(f"rate setpoint refused: {result.reason}")
        reason = ""
        for _ in range(self.ticks_per_step):
            sil.step()
            reason = self._ended_why()
            if reason:
                break
        obs = self._observation()
        info = self._info(obs, reason)
        reward = float(self.reward_fn(obs, a.astype(np.float32), info))
        terminated = bool(reason)
        truncated = not terminated and sil.now_s - self._start_s >= self.episode_s - 0.5 * sil.dt_s
        self._ended = terminated or truncated
        return obs, reward, terminated, truncated, info

    # --- what the policy sees, what the episode's judge sees ---

    def _observation(self) -> np.ndarray:
        bus = self.sil.bus
        att, pos = bus.latest(T_ATTITUDE), bus.latest(T_LOCAL_POSITION)
        tx, ty, tz = self._target
        obs = np.array((pos.x_m - tx, pos.y_m - ty, pos.z_m - tz, pos.vx_m_s, pos.vy_m_s, pos.vz_m_s,
                        att.qw, att.qx, att.qy, att.qz, att.rollspeed_rad_s, att.pitchspeed_rad_s,
                        att.yawspeed_rad_s), dtype=np.float32)
        return np.clip(obs, -_OBS_HIGH, _OBS_HIGH)

    def _ended_why(self) -> str:
        sil = self.sil
        if sil.truth.on_ground:
            return "touched the ground"
        status = sil.bus.latest(T_STATUS)
        if not status.armed:
            return "disarmed"
        if status.mode != FlightMode.OFFBOARD.name:
            return f"left OFFBOARD for {status.mode}"
        pos = sil.bus.latest(T_LOCAL_POSITION)
        if math.dist((pos.x_m, pos.y_m, pos.z_m), self._target) > self.max_distance_m:
            return f"more than {self.max_distance_m:g} m from the target"
        return ""

    def _info(self, obs: np.ndarray, reason: str) -> Info:
        return {"truth": self.sil.truth, "target_ned_m": self._target, "time_s": self.sil.now_s - self._start_s,
                "reason": reason}


class PdHoverPolicy:
    """A baseline: a PD position loop on the observation, its tilt and collective turned into the action (rates
    toward the tilt, thrust from the hover collective and the tilt). What a learned policy should beat.

    ``action_mode="torque"`` closes the rate loop too, as a P on the estimated body rates with the built-in's
    proportional gains (MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P defaults): torque = ``rate_p`` x (rate asked
    - rate seen), in the mixer's units."""

    def __init__(self, hover_thrust: float, max_rate_rad_s: float, max_tilt_rad: float = 0.35,
                 action_mode: str = "rates", rate_p: tuple[float, float, float] = (0.15, 0.15, 0.6)) -> None:
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode {action_mode!r}: one of {', '.join(ACTION_MODES)}")
        self.hover_thrust, self.max_rate_rad_s, self.max_tilt_rad = hover_thrust, max_rate_rad_s, max_tilt_rad
        self.action_mode, self.rate_p = action_mode, rate_p

    @classmethod
    def for_env(cls, env: PyquadEnv) -> PdHoverPolicy:
        """The baseline for ``env``'s action mode, with its hover collective and rate scale."""
        return cls(env.hover_thrust, env.max_rate_rad_s, action_mode=env.action_mode)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        ex, ey, ez, vx, vy, vz, qw, qx, qy, qz, p, q, r = (float(v) for v in obs)
        roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qz * qx))))
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        ax, ay = -1.0 * ex - 1.6 * vx, -1.0 * ey - 1.6 * vy  # the acceleration asked, NED
        c, s = math.cos(yaw), math.sin(yaw)
        forward, right = c * ax + s * ay, -s * ax + c * ay
        lim = self.max_tilt_rad
        pitch_sp = max(-lim, min(lim, -forward / GRAVITY_M_S2))  # nose down to go forward
        roll_sp = max(-lim, min(lim, right / GRAVITY_M_S2))
        k = self.max_rate_rad_s
        rates = tuple(max(-k, min(k, w)) for w in (6.0 * (roll_sp - roll), 6.0 * (pitch_sp - pitch), -2.0 * yaw))
        tilt = max(0.5, math.cos(roll) * math.cos(pitch))
        thrust = self.hover_thrust * (1.0 + (1.5 * ez + 1.2 * vz) / GRAVITY_M_S2) / tilt  # z down: below, more
        if self.action_mode == "torque":
            axes = tuple(g * (w - seen) for g, w, seen in zip(self.rate_p, rates, (p, q, r), strict=True))
        else:
            axes = tuple(w / k for w in rates)
        return np.array([*(max(-1.0, min(1.0, v)) for v in axes), 2.0 * min(1.0, max(0.0, thrust)) - 1.0],
                        dtype=np.float32)


def make_env(**kwargs: Any) -> PyquadEnv:
    """The registered entry point (kept a function so the registry's kwargs name the task's defaults)."""
    return PyquadEnv(**kwargs)


autopilot.register_gym_envs()
