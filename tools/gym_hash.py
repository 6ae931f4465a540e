"""``python -m tools.gym_hash [--task ID] [--seeds 0,1] [--steps N]``: seeded Gymnasium episodes' fingerprint, the
observations, rewards and ends hashed step by step (``autopilot.runtime.gym_env``, the PD baseline flying).

The gym's ``tools.trajectory_hash``: the same line pure and on the compiled build (``tools/build_compiled.py``)
means the snapshot the resets restore and the flights from it are the same to the bit; each seed's episode starts
with a reset, so several seeds exercise the restore several times from the same snapshot.
"""

from __future__ import annotations

import argparse
import hashlib
import struct

import gymnasium as gym
import numpy as np

from autopilot.runtime.gym_env import PdHoverPolicy, PyquadEnv


def fingerprint(task: str, seeds: list[int], steps: int) -> tuple[int, str, np.ndarray]:
    """(steps flown, sha256 hex of every observation, reward and end, the last observation)."""
    env = gym.make(task)
    u = env.unwrapped
    assert isinstance(u, PyquadEnv)
    policy = PdHoverPolicy.for_env(u)
    digest = hashlib.sha256()
    flown = 0
    obs = np.zeros(13, np.float32)
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        digest.update(obs.tobytes())
        for _ in range(steps):
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            digest.update(obs.tobytes() + struct.pack("<d??", reward, terminated, truncated))
            flown += 1
            if terminated or truncated:
                break
    env.close()
    return flown, digest.hexdigest(), obs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.gym_hash", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pyquad/Hover-v0")
    parser.add_argument("--seeds", default="0,1", help="comma-separated episode seeds (default 0,1)")
    parser.add_argument("--steps", type=int, default=250, help="at most this many steps an episode (default 250)")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    flown, digest, obs = fingerprint(args.task, seeds, args.steps)
    print(f"{args.task} seeds {args.seeds}: {flown} steps, sha256 {digest[:16]}, last obs "
          + " ".join(f"{v:.6f}" for v in obs[:6]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
