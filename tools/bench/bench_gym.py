"""The Gymnasium environment's speed: env steps per second (``pyquad/Hover-v0``, the PD baseline flying, a reset
every episode), pure Python beside the optional compiled build, measured in the same run.

    python -m tools.bench.bench_gym [--steps 2000] [--repeats 3] [--task ID] [--json FILE]
    python -m tools.bench.bench_gym --one [--steps N]      (one measurement in this interpreter, as JSON)

The comparison runs ``--one`` in subprocesses, pure and compiled (``PYTHONPATH=build/compiled``) taking turns, so
that a change in the machine's load falls on both; a missing or stale build is refused
(``python -m tools.build_compiled``). Per run: env steps per second (the steps' wall time only, the policy and
the resets not counted) and what that is in simulated time (x real time at the task's 50 Hz action rate), the CPU
time of the whole loop per step (policy and resets included), and the resets' median. The ratio is compiled over
pure, of the medians over the repeats. The load average before and after goes beside the table (two cores shared:
the ratio is the figure to read, not the speeds).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def measure(task: str, steps: int, seed: int = 0) -> dict[str, float | str]:
    """One run in this interpreter: ``steps`` env steps, a reset at the start of each episode."""
    import gymnasium as gym

    import autopilot
    from autopilot.runtime.gym_env import PdHoverPolicy, PyquadEnv

    env = gym.make(task)
    u = env.unwrapped
    assert isinstance(u, PyquadEnv)
    policy = PdHoverPolicy.for_env(u)
    step_s = 0.0
    resets: list[float] = []
    n = episode = 0
    cpu0 = time.process_time()
    while n < steps:
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=seed + episode)
        resets.append(time.perf_counter() - t0)
        episode += 1
        done = False
        while not done and n < steps:
            action = policy(obs)
            t0 = time.perf_counter()
            obs, _, terminated, truncated, _ = env.step(action)
            step_s += time.perf_counter() - t0
            done = terminated or truncated
            n += 1
    cpu_s = time.process_time() - cpu0
    action_hz = 1.0 / (u.ticks_per_step * u.sil.dt_s)
    env.close()
    compiled = (autopilot.vehicle.__file__ or "").endswith(".so")  # (autopilot.vehicle: imported by the env)
    return {"build": "compiled" if compiled else "pure", "steps": n, "episodes": episode,
            "steps_per_s": n / step_s, "x_real_time": n / step_s / action_hz,
            "cpu_us_per_step": 1e6 * cpu_s / n, "reset_ms": 1e3 * statistics.median(resets)}


def _one(compiled: bool, task: str, steps: int) -> dict[str, float | str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if compiled:
        from tools.build_compiled import DEFAULT_OUT

        env["PYTHONPATH"] = str(DEFAULT_OUT)
    done = subprocess.run([sys.executable, "-m", "tools.bench.bench_gym", "--one", "--task", task, "--steps",
                           str(steps)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise RuntimeError(f"bench_gym --one ({'compiled' if compiled else 'pure'}) failed: {done.stderr[-2000:]}")
    result: dict[str, float | str] = json.loads(done.stdout.strip().splitlines()[-1])
    if result["build"] != ("compiled" if compiled else "pure"):
        raise RuntimeError(f"asked for the {'compiled' if compiled else 'pure'} build, measured {result['build']}")
    return result


def compare(task: str, steps: int, repeats: int) -> dict[str, object]:
    from tools.build_compiled import stale

    if (why := stale()) is not None:
        raise SystemExit(f"bench_gym: {why}")
    load_before = os.getloadavg()
    runs: dict[str, list[dict[str, float | str]]] = {"pure": [], "compiled": []}
    for _ in range(repeats):
        for build in ("pure", "compiled"):
            runs[build].append(_one(build == "compiled", task, steps))
            print(f"bench_gym: {build} {runs[build][-1]['steps_per_s']:.0f} steps/s", file=sys.stderr, flush=True)
    load_after = os.getloadavg()

    def med(build: str, key: str) -> float:
        return statistics.median(float(r[key]) for r in runs[build])

    keys = ("steps_per_s", "x_real_time", "cpu_us_per_step", "reset_ms")
    summary = {b: {k: med(b, k) for k in keys} for b in runs}
    return {"task": task, "steps": steps, "repeats": repeats, "runs": runs, "median": summary,
            "compiled_over_pure_steps_per_s": summary["compiled"]["steps_per_s"] / summary["pure"]["steps_per_s"],
            "pure_over_compiled_cpu_per_step": summary["pure"]["cpu_us_per_step"]
            / summary["compiled"]["cpu_us_per_step"],
            "load_average_before": load_before, "load_average_after": load_after}


def table(result: dict[str, object]) -> str:
    m = result["median"]
    assert isinstance(m, dict)
    lines = [f"{result['task']}: {result['steps']} env steps a run, median of {result['repeats']} runs each, "
             "pure and compiled taking turns",
             "",
             "| build | env steps/s | x real time | CPU us/step (policy, resets in) | reset ms |",
             "|---|---|---|---|---|"]
    for build in ("pure", "compiled"):
        r = m[build]
        lines.append(f"| {build} | {r['steps_per_s']:.0f} | {r['x_real_time']:.1f} | {r['cpu_us_per_step']:.0f} | "
                     f"{r['reset_ms']:.2f} |")
    lines += ["", f"compiled / pure, env steps/s: {result['compiled_over_pure_steps_per_s']:.2f}; "
              f"pure / compiled, CPU per step: {result['pure_over_compiled_cpu_per_step']:.2f}",
              "load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f}, after: {:.2f} {:.2f} {:.2f}".format(
                  *result["load_average_before"], *result["load_average_after"])]  # type: ignore[misc]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.bench_gym", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pyquad/Hover-v0")
    parser.add_argument("--steps", type=int, default=2000, help="env steps a run (default 2000: 4 episodes)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each build (default 3)")
    parser.add_argument("--one", action="store_true", help="one run in this interpreter, printed as JSON")
    parser.add_argument("--json", type=Path, help="also write the comparison as JSON")
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(measure(args.task, args.steps)))
        return 0
    result = compare(args.task, args.steps, args.repeats)
    print(table(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
