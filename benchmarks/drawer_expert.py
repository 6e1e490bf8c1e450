"""The autonomous drawer expert on ``JacoDrawer-v0``: success, constraint violations,
force-bound breaches and time to success over a range of seeds, one episode per seed.

Method: per seed, ``gymnasium.make("JacoDrawer-v0")`` reset with it and a
:class:`policies.assist.drawer.DrawerExpert` run until the time limit (600 steps, 30
s); an episode succeeds when ``info["is_success"]`` holds at its last step. Counted
per episode: the steps with ``violation_ground``, ``violation_joint_limits`` or
``violation_speed`` (every step, the reset's included), whether
``pull_force_exceeded`` latched, the largest ``pull_force_n`` (N), the first time
``is_success`` held (s), the grasp attempts and the phases in order.

    python -m benchmarks.drawer_expert [--seed 210000] [--episodes 50]
        [--goal-source ground_truth|camera] [--out DIR]

Tuning used seeds 310000-310019 only; the reported evaluation uses 210000-210049.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import gymnasium as gym

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._machine import machine_info, machine_line
from policies.assist.drawer import DrawerExpert

VIOLATIONS = ("violation_ground", "violation_joint_limits", "violation_speed")


def run_episode(env, expert: DrawerExpert, seed: int) -> dict:
    """One expert episode under ``seed``: its counts (module docstring)."""
    obs, info = env.reset(seed=seed)
    expert.reset()
    violations = sum(bool(info[k]) for k in VIOLATIONS)
    first, max_force, steps = None, 0.0, 0
    wall = time.perf_counter()
    done = False
    while not done:
        action, _ = expert.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        violations += any(bool(info[k]) for k in VIOLATIONS)
        max_force = max(max_force, abs(float(info["pull_force_n"])))
        if first is None and info["is_success"]:
            first = float(info["time_s"])
        done = terminated or truncated
    log = expert.phase_log
    phases = [p for i, p in enumerate(log) if i == 0 or log[i - 1] != p]
    return {
        "seed": seed,
        "success": bool(info["is_success"]),
        "time_to_success_s": first,
        "violation_steps": violations,
        "force_exceeded": bool(info["pull_force_exceeded"]),
        "max_pull_force_n": max_force,
        "final_opening_m": float(info["drawer_opening_m"]),
        "attempts": expert.attempt,
        "phases": phases,
        "steps": steps,
        "wall_s": time.perf_counter() - wall,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=210000, help="first seed")
    parser.add_argument("--episodes", type=int, default=50, help="episodes (one per seed)")
    parser.add_argument(
        "--goal-source",
        choices=("ground_truth", "camera"),
        default="ground_truth",
        help="where the handle's goal comes from (camera: perceived at each reset)",
    )
    parser.add_argument("--out", type=Path, default=None, help="directory for drawer_expert.json")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    env = gym.make("JacoDrawer-v0", goal_source=args.goal_source)
    expert = DrawerExpert(env.unwrapped.control_dt)
    rows = [run_episode(env, expert, args.seed + k) for k in range(args.episodes)]
    env.close()
    times = [r["time_to_success_s"] for r in rows if r["success"]]
    summary = {
        "seeds": [args.seed, args.seed + args.episodes - 1],
        "goal_source": args.goal_source,
        "episodes": len(rows),
        "success_rate": sum(r["success"] for r in rows) / len(rows),
        "violation_steps": sum(r["violation_steps"] for r in rows),
        "force_exceeded_episodes": sum(r["force_exceeded"] for r in rows),
        "max_pull_force_n": max(r["max_pull_force_n"] for r in rows),
        "median_time_to_success_s": statistics.median(times) if times else None,
        "failed_seeds": [r["seed"] for r in rows if not r["success"]],
        "regrasp_episodes": sum(r["attempts"] > 1 for r in rows),
    }
    first, last = summary["seeds"]
    print(f"JacoDrawer-v0 ({args.goal_source}), DrawerExpert, seeds {first}-{last}")
    print(f"Machine: {machine_line()}")
    for key, value in summary.items():
        print(f"  {key}: {value}")
    report = {"machine": machine_info(), "summary": summary, "episodes": rows}
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "drawer_expert.json").write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
