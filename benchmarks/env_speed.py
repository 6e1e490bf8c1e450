"""Environment steps per second with random actions, no rendering, one process.

Method: for each id, ``gymnasium.make(id)`` (with its standard wrappers), a warm-up,
then ``--steps`` steps with pre-drawn uniform random actions, resetting on episode end
(resets included in the time). The physics-only figure runs ``mj_step`` with the same
frame skip on the same model; the environment's overhead is the difference. ``vs reach``
is each environment's steps/s over ``JacoReach-v0``'s in the same run (the cost of the
simulated user and the joystick on top of the reaching task).

    python -m benchmarks.env_speed [--steps 20000] [--repeats 3] [--ids ID ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import jaco_env
from benchmarks._machine import machine_info, machine_line

#: The id every other one's speed is compared with.
REFERENCE_ID = "JacoReach-v0"


def measure_env(env_id: str, steps: int, seed: int = 0, repeats: int = 3) -> dict[str, float]:
    """Best-of-``repeats`` steps/s of one environment and of its bare physics."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(steps, low.size)).astype(np.float32)
    for a in actions[:200]:  # warm-up (also lets the passive checker run once)
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    env_rates = []
    for _ in range(repeats):
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        env_rates.append(steps / (time.perf_counter() - t0))

    base = env.unwrapped
    model, data = base.model, base.data
    phys_rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in actions:
            data.ctrl[:6] = a[:6]
            mujoco.mj_step(model, data, nstep=base.frame_skip)
        phys_rates.append(steps / (time.perf_counter() - t0))
    env.close()
    env_sps, phys_sps = max(env_rates), max(phys_rates)
    return {
        "steps_per_s": env_sps,
        "real_time_factor": env_sps * base.dt,
        "control_dt_s": base.dt,
        "frame_skip": base.frame_skip,
        "physics_steps_per_s": phys_sps,
        "overhead_fraction_of_physics": (1.0 / env_sps - 1.0 / phys_sps) * phys_sps,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20000, help="timed steps per env")
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="timed runs per env; the best counts (on a machine with noisy neighbours, "
        "many short runs: --steps 300 --repeats 30)",
    )
    parser.add_argument("--ids", nargs="*", default=list(jaco_env.ENV_IDS), help="env ids")
    parser.add_argument("--out", type=Path, default=None, help="directory for env_speed.json")
    args = parser.parse_args(argv)
    for name in ("steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1, got {getattr(args, name)}")

    results = {env_id: measure_env(env_id, args.steps, repeats=args.repeats) for env_id in args.ids}
    reach = results.get(REFERENCE_ID)
    for r in results.values():
        r["ratio_to_reach"] = r["steps_per_s"] / reach["steps_per_s"] if reach else None
    print(f"Environment speed, one process, random actions, no rendering; {args.steps} steps")
    print(f"Machine: {machine_line()}")
    print(
        f"{'env':28s} {'steps/s':>9s} {'x real time':>12s} {'physics/s':>10s} {'overhead':>9s} "
        f"{'vs reach':>9s}"
    )
    for env_id, r in results.items():
        ratio = "-" if r["ratio_to_reach"] is None else f"{r['ratio_to_reach']:.2f}"
        print(
            f"{env_id:28s} {r['steps_per_s']:9.0f} {r['real_time_factor']:12.0f} "
            f"{r['physics_steps_per_s']:10.0f} {100 * r['overhead_fraction_of_physics']:8.1f}% "
            f"{ratio:>9s}"
        )
    report = {
        "machine": machine_info(),
        "steps": args.steps,
        "repeats": args.repeats,
        "results": results,
    }
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "env_speed.json").write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
