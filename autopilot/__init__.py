"""A quadcopter autopilot in Python: Madgwick filter, PID cascade, flight modes, MAVLink."""

import sys as _sys

__version__ = "0.1.0"

# The Gymnasium tasks (``autopilot.runtime.gym_env``): id -> the environment's keyword arguments.
GYM_ENVS = {
    "pyquad/Hover-v0": {"target_offset_m": (1.0, 1.0, 0.5), "episode_s": 10.0},
    "pyquad/HoverTorque-v0": {"target_offset_m": (1.0, 1.0, 0.5), "episode_s": 10.0, "action_mode": "torque"},
    "pyquad/Waypoint-v0": {"target_offset_m": (4.0, 4.0, 1.0), "episode_s": 15.0, "max_distance_m": 12.0},
}


def register_gym_envs() -> None:
    """Register the tasks with gymnasium (lazily: the environment's module loads at ``gymnasium.make``). Done when
    ``autopilot`` is imported after gymnasium, and by ``autopilot.runtime.gym_env`` itself; importing gymnasium
    here unasked would cost every command a fifth of a second, and a Pi has no gymnasium."""
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in GYM_ENVS.items():
        if env_id not in registry:
            register(id=env_id, entry_point="autopilot.runtime.gym_env:make_env", kwargs=kwargs,
                     disable_env_checker=False)


if "gymnasium" in _sys.modules:
    register_gym_envs()
