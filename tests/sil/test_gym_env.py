"""The Gymnasium environment (autopilot.runtime.gym_env): gymnasium's own checker, the registered tasks, what the
policy sees (the estimator, never the truth), seeded episodes bit-identical, and a PD policy that hovers; the same
for the torque action (pyquad/HoverTorque-v0: the mixer's input in place of the rate controller's output).

One environment is built per module and action mode (its warm-up flight: ~2 s of wall time); resets are what the
tests exercise.
"""

from __future__ import annotations

import math
import statistics
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import autopilot
from autopilot.core.messages import TorqueSetpoint
from autopilot.core.topics import T_ATTITUDE, T_LOCAL_POSITION, T_RATE_SP, T_STATUS, T_TORQUE_SP
from autopilot.runtime.gym_env import OBS_NAMES, PdHoverPolicy, PyquadEnv, TorqueAction, hover_reward


@pytest.fixture(scope="module")
def env():
    e = gym.make("pyquad/Hover-v0")
    yield e.unwrapped
    e.close()


@pytest.fixture(scope="module")
def torque_env():
    e = gym.make("pyquad/HoverTorque-v0")
    yield e.unwrapped
    e.close()


def fly(env: PyquadEnv, seed: int, policy=None, steps: int | None = None):
    """One episode: (observations, rewards, truths, the last step's terminated, truncated, info)."""
    policy = policy or PdHoverPolicy.for_env(env)
    obs, info = env.reset(seed=seed)
    observations, rewards, truths = [obs], [], [info["truth"]]
    terminated = truncated = False
    n = 0
    while not (terminated or truncated) and (steps is None or n < steps):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        observations.append(obs)
        rewards.append(reward)
        truths.append(info["truth"])
        n += 1
    return observations, rewards, truths, terminated, truncated, info


def test_gymnasium_check_env_passes_without_warnings(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


def test_the_tasks_are_registered_with_their_defaults():
    for env_id in ("pyquad/Hover-v0", "pyquad/HoverTorque-v0", "pyquad/Waypoint-v0"):
        spec = gym.spec(env_id)
        assert spec.entry_point == "autopilot.runtime.gym_env:make_env"
        assert spec.kwargs == autopilot.GYM_ENVS[env_id]
    assert gym.spec("pyquad/Waypoint-v0").kwargs["target_offset_m"] == (4.0, 4.0, 1.0)
    assert gym.spec("pyquad/HoverTorque-v0").kwargs["action_mode"] == "torque"
    assert "action_mode" not in gym.spec("pyquad/Hover-v0").kwargs  # the default: rates


def test_the_policy_sees_the_estimator_and_the_truth_is_only_in_info(env):
    obs, info = env.reset(seed=4)
    for _ in range(10):
        obs, _, terminated, _, info = env.step(np.array([0.1, -0.1, 0.05, 2 * env.hover_thrust - 1], np.float32))
        assert not terminated
    bus = env.sil.bus
    att, pos = bus.latest(T_ATTITUDE), bus.latest(T_LOCAL_POSITION)
    tx, ty, tz = info["target_ned_m"]
    estimate = np.array((pos.x_m - tx, pos.y_m - ty, pos.z_m - tz, pos.vx_m_s, pos.vy_m_s, pos.vz_m_s, att.qw,
                         att.qx, att.qy, att.qz, att.rollspeed_rad_s, att.pitchspeed_rad_s, att.yawspeed_rad_s),
                        dtype=np.float32)
    assert len(OBS_NAMES) == obs.shape[0] == 13
    np.testing.assert_array_equal(obs, estimate)
    t = info["truth"]
    truth = np.array((t.x_m - tx, t.y_m - ty, t.z_m - tz, t.vx_m_s, t.vy_m_s, t.vz_m_s, t.qw, t.qx, t.qy, t.qz,
                      t.p_rad_s, t.q_rad_s, t.r_rad_s), dtype=np.float32)
    # Close (the estimator works) but not the same numbers (it is not the truth): noise, biases, delays.
    assert np.max(np.abs(obs[:3] - truth[:3])) < 0.1
    assert np.count_nonzero(obs != truth) >= 10
    # The action reached the rate controller through OFFBOARD.
    assert bus.latest(T_STATUS).mode == "OFFBOARD"
    assert env.sil.vehicle.rate_sp.roll_rad_s == pytest.approx(0.1 * env.max_rate_rad_s, rel=1e-6)


def test_a_seed_gives_the_same_episode_bit_for_bit_also_in_a_fresh_environment(env):
    first = fly(env, seed=11, steps=150)
    other = fly(env, seed=12, steps=150)
    again = fly(env, seed=11, steps=150)
    assert again[2] == first[2]  # every truth, every field, exactly
    assert all(np.array_equal(a, b) for a, b in zip(again[0], first[0], strict=True))
    assert again[1] == first[1]
    assert other[2][-1] != first[2][-1]  # another seed: another target and other noise
    fresh = PyquadEnv(**autopilot.GYM_ENVS["pyquad/Hover-v0"])
    assert fly(fresh, seed=11, steps=150)[2] == first[2]


def test_reset_is_a_copy_not_a_rebuild_and_takes_milliseconds(env):
    times = []
    for seed in range(30):
        start = time.perf_counter()
        env.reset(seed=seed)
        times.append(time.perf_counter() - start)
    # Reported, not asserted (the machine is shared): the median, in ms.
    print(f"\nreset: median {1e3 * statistics.median(times):.2f} ms, max {1e3 * max(times):.2f} ms over 30")
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    sil = env.sil
    old_remaining = sil.vehicle.commander.battery_remaining
    env.reset(seed=0)
    assert env.sil is not sil and env.sil.sim is sil.sim  # a new flight stack, the same JSBSim executive
    assert env.sil.vehicle.commander is not sil.vehicle.commander
    # The copy's subscribers are the copy's: the battery it publishes reaches its own commander, not the old one.
    for _ in range(25):
        env.step(np.zeros(4, np.float32))
    new = env.sil.vehicle.commander.battery_remaining
    assert new == env.sil.battery.state().remaining and new < old_remaining
    assert sil.vehicle.commander.battery_remaining == old_remaining


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_pd_policy_on_the_estimator_hovers_at_the_drawn_target(env, seed):
    observations, rewards, truths, terminated, truncated, info = fly(env, seed)
    assert not terminated and truncated, info["reason"]
    assert info["time_s"] == pytest.approx(10.0, abs=1e-6)
    target = info["target_ned_m"]
    errors = [math.dist((t.x_m, t.y_m, t.z_m), target) for t in truths]
    assert errors[0] > 0.3  # it started away from the target (drawn within +-1, +-1, +-0.5 m)
    assert max(errors[-100:]) < 0.15  # the last 2 s (100 steps at 50 Hz) within 15 cm, by the truth
    assert sum(rewards) > 400  # of at most 500
    assert all(abs(t.roll_rad) < 0.4 and abs(t.pitch_rad) < 0.4 for t in truths)


def test_a_user_reward_is_called_with_obs_action_and_the_truth(env):
    seen = []

    def reward(obs, action, info):
        seen.append((obs.shape, action.dtype, type(info["truth"]).__name__))
        return -1.5

    custom = env.reward_fn
    env.reward_fn = reward
    try:
        env.reset(seed=3)
        _, r, _, _, info = env.step(np.zeros(4, np.float32))
    finally:
        env.reward_fn = custom
    assert r == -1.5
    assert seen == [((13,), np.float32, "VehicleTruth")]
    assert hover_reward(np.zeros(13), np.zeros(4), info) < 1.0  # not at the target: less than the best


def test_cutting_the_thrust_ends_the_episode_on_the_ground(env):
    _, rewards, truths, terminated, truncated, info = fly(env, seed=5, policy=lambda obs: np.array([0, 0, 0, -1.0]))
    assert terminated and not truncated
    assert info["reason"] == "touched the ground"
    assert info["time_s"] < 2.0  # 2 m of free fall and a bounce, not the episode's 10 s
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, np.float32))


def test_the_waypoint_task_reaches_a_target_metres_away():
    env = gym.make("autopilot.runtime.gym_env:pyquad/Waypoint-v0")  # the module:id form, from a bare shell
    u = env.unwrapped
    obs, info = env.reset(seed=1)
    policy = PdHoverPolicy(u.hover_thrust, u.max_rate_rad_s)
    errors = []
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        t = info["truth"]
        errors.append(math.dist((t.x_m, t.y_m, t.z_m), info["target_ned_m"]))
    env.close()
    assert truncated and not terminated, info["reason"]
    assert errors[0] > 2.0 and len(errors) == 750  # 15 s at 50 Hz, started metres away
    assert max(errors[-100:]) < 0.15


# --- the torque action: pyquad/HoverTorque-v0 ---


def test_the_torque_task_passes_check_env_without_warnings(torque_env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(torque_env)
    assert [str(w.message) for w in caught] == []


def test_the_torque_action_is_the_mixers_input_and_the_policy_sees_the_estimator(torque_env):
    env = torque_env
    assert env.action_mode == "torque" and isinstance(env.sil.vehicle.rate_control, TorqueAction)
    obs, info = env.reset(seed=4)
    action = np.array([0.02, -0.01, 0.005, 2 * env.hover_thrust - 1], np.float32)
    for _ in range(3):
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
    bus = env.sil.bus
    roll, pitch, yaw, a3 = (float(v) for v in action)
    # The mixer got the action itself, not a rate loop's answer to it: every tick of the step, the same torques.
    torque = bus.latest(T_TORQUE_SP)
    assert isinstance(torque, TorqueSetpoint)
    assert (torque.roll, torque.pitch, torque.yaw, torque.thrust) == (roll, pitch, yaw, 0.5 * (a3 + 1.0))
    # OFFBOARD's stream goes on with the rates not controlled (NaN) and the action's thrust (no altitude hold).
    rate_sp = bus.latest(T_RATE_SP)
    assert all(math.isnan(v) for v in (rate_sp.roll_rad_s, rate_sp.pitch_rad_s, rate_sp.yaw_rad_s))
    assert rate_sp.thrust == torque.thrust
    assert bus.latest(T_STATUS).mode == "OFFBOARD"
    # The observation is the estimator's, as in the rate task.
    att, pos = bus.latest(T_ATTITUDE), bus.latest(T_LOCAL_POSITION)
    tx, ty, tz = info["target_ned_m"]
    assert obs[0] == np.float32(pos.x_m - tx) and obs[6] == np.float32(att.qw)
    assert obs[10] == np.float32(att.rollspeed_rad_s) != np.float32(info["truth"].p_rad_s)
    # A positive roll torque rolls it right (FRD): the body roll rate grew from the hover's ~0.
    assert info["truth"].p_rad_s > 0.02


def test_a_torque_seed_gives_the_same_episode_bit_for_bit(torque_env):
    first = fly(torque_env, seed=11, steps=100)
    again = fly(torque_env, seed=11, steps=100)
    other = fly(torque_env, seed=12, steps=100)
    assert again[2] == first[2] and again[1] == first[1]
    assert other[2][-1] != first[2][-1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_pd_policy_on_torques_hovers_at_the_drawn_target(torque_env, seed):
    """The baseline on torques (a P rate loop under the rate task's PD): within 15 cm of the target by the truth
    over the last 2 s of the 10 s episode (measured 7-9 cm), started 0.3 m or more away, tilt under 0.4 rad."""
    observations, rewards, truths, terminated, truncated, info = fly(torque_env, seed)
    assert not terminated and truncated, info["reason"]
    assert info["time_s"] == pytest.approx(10.0, abs=1e-6)
    errors = [math.dist((t.x_m, t.y_m, t.z_m), info["target_ned_m"]) for t in truths]
    assert errors[0] > 0.3
    assert max(errors[-100:]) < 0.15
    assert sum(rewards) > 400
    assert all(abs(t.roll_rad) < 0.4 and abs(t.pitch_rad) < 0.4 for t in truths)


def test_a_zero_torque_action_does_not_hover(torque_env):
    """Zero action: thrust 0.5, below the hover's (~0.61): on the ground within 2 s. Zero torques at the hover
    thrust: nothing holds the attitude, it drifts off and does not end within the hover policy's 15 cm."""
    _, _, _, terminated, _, info = fly(torque_env, seed=0, policy=lambda obs: np.zeros(4, np.float32))
    assert terminated and info["reason"] == "touched the ground" and info["time_s"] < 2.0
    hover = np.array([0.0, 0.0, 0.0, 2 * torque_env.hover_thrust - 1], np.float32)
    _, _, truths, terminated, _, info = fly(torque_env, seed=0, policy=lambda obs: hover)
    errors = [math.dist((t.x_m, t.y_m, t.z_m), info["target_ned_m"]) for t in truths]
    assert terminated or max(errors[-100:]) > 0.5, info["reason"]
