"""The assistance half of the daily-living tasks benchmark (:mod:`benchmarks.tasks`):
every simulated user of ``jaco_env.users.USER_MODELS`` on ``JacoSharedAutonomy-v0``
with the task (three candidates, the goal hidden), under the teleoperation baselines
(``teleop``, ``thesis_teleop``: the NMPC tracking the user's twist) and every
arbitration of the pick-up benchmark (``fixed``, ``ramp``, ``predict_then_act``,
``hindsight``, ``cost_blend``) with the task's assistance
(:data:`policies.assist.tasks.TASK_ASSISTS`), on the same reset seeds.

The targets are the pick-up benchmark's (:func:`benchmarks.pickup_report.user_targets`,
judged on the point estimate, each with a 95 % bootstrap interval over the seeds, the
cells paired): each user's best arbitration succeeds in >= 90 % of the episodes, is
>= 40 % faster and takes >= 50 % less user effort than the stronger teleoperation
baseline (higher success, then faster), and finishes with another object in <= 5 %;
and, the safety promise, no assisted episode breaks a constraint and no arbitration
knocks an object over in more than 2 % of its episodes (all users pooled).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from benchmarks.metrics import mean_ci
from benchmarks.pickup_report import ARBITRATIONS, TARGETS, TELEOP_BASELINES, user_targets
from policies.trace import VIOLATIONS

#: The joystick env of the assistance runs (the goal hidden among three candidates).
ASSIST_ENV_ID = "JacoSharedAutonomy-v0"
#: The policies of the assistance runs: the baselines, then the arbitrations.
ASSIST_POLICIES = (*TELEOP_BASELINES, *ARBITRATIONS)
_METRICS = ("success", "wrong_goal", "time_to_success_s", "user_effort_s")
_CACHE: dict[tuple, Any] = {}


def assist_jobs(
    tasks, users, policies, seed: int, episodes: int, max_steps: dict[str, int]
) -> list[dict]:
    """The jobs of the assistance runs: every task x user x policy x episode (reset
    seed ``seed + i``, the same for every cell)."""
    return [
        {
            "task": task,
            "mode": "assist",
            "user": user,
            "policy": policy,
            "seed": seed + i,
            "max_steps": max_steps[task],
        }
        for task in tasks
        for user in users
        for policy in policies
        for i in range(episodes)
    ]


def _env_and_policy(job: dict):
    import gymnasium as gym

    import jaco_env  # noqa: F401  (registers the environments)
    from policies.registry import POLICIES

    task, policy = job["task"], job["policy"]
    oracle = POLICIES[policy].oracle
    key = ("env", task, job["user"], oracle, job["max_steps"])
    if key not in _CACHE:
        kw = {"task": task, "user": job["user"], "reveal_goal": oracle}
        _CACHE[key] = gym.make(ASSIST_ENV_ID, max_episode_steps=job["max_steps"], **kw)
    env = _CACHE[key]
    pkey = ("policy", task, policy)
    if pkey not in _CACHE:
        _CACHE[pkey] = POLICIES[policy].make(env.unwrapped.control_dt, task=task)
    return env, _CACHE[pkey]


#: The tasks' own safety flags in ``info`` (the drink's near-face speed and contact
#: with the person), counted as violations where a task has them.
TASK_VIOLATIONS = ("violation_face_speed", "violation_head_contact")


def rollout(env, policy, seed: int) -> dict[str, Any]:
    """One deterministic episode of ``policy`` on ``env`` from reset seed ``seed``:
    the last step's ``info``, the steps, the step at which success first held (None:
    never), the steps with a constraint violated (:data:`policies.trace.VIOLATIONS` or
    a task's own, :data:`TASK_VIOLATIONS`; those also counted apart), whether an object
    was knocked over, and the wall time (s)."""
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    start = np.ones(1, dtype=bool)
    steps, first, violations, knocked, done = 0, None, 0, False, False
    task_steps = dict.fromkeys(TASK_VIOLATIONS, 0)
    while not done:
        action, _ = policy.predict(obs, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
        own = [k for k in TASK_VIOLATIONS if info.get(k, False)]
        for k in own:
            task_steps[k] += 1
        violations += int(bool(own) or any(info[k] for k in VIOLATIONS))
        knocked = knocked or bool(info.get("objects_knocked_over", ()))  # none in play: ()
        if first is None and info["is_success"]:
            first = steps
    return {
        "info": info,
        "steps": steps,
        "first_success_step": first,
        "violation_steps": violations,
        "task_violation_steps": task_steps,
        "knocked_over": knocked,
        "wall_s": time.perf_counter() - t0,
    }


def run_assist_episode(job: dict) -> dict:
    """One episode of a user under a policy (a backend job): its row."""
    from policies.registry import nmpc_experts

    env, policy = _env_and_policy(job)
    for expert in nmpc_experts(policy):
        expert.set_camera_position(env.unwrapped.camera_position_m)
    run = rollout(env, policy, int(job["seed"]))
    info = run["info"]
    success = bool(info["is_success"])
    return {
        "task": job["task"],
        "mode": "assist",
        "user": job["user"],
        "policy": job["policy"],
        "seed": int(job["seed"]),
        "kind": info.get("goal_object"),
        "success": success,
        "wrong_goal": bool(info.get("is_wrong_goal", False)),
        "first_success_s": float(info["time_s"]) if success else math.nan,
        "steps": run["steps"],
        "user_effort_s": float(info.get("user_effort_s", math.nan)),
        "placement_error_m": float(info.get("placement_error_m", math.nan)),
        "knocked_over": run["knocked_over"],
        "dropped": bool(info["object_dropped"]),
        "violation_steps": run["violation_steps"],
        "wall_s": run["wall_s"],
    }


def _cells(rows: list[dict]) -> dict:
    """``{policy: {user: {metric: mean_ci}}}`` of the rows (the pick-up report's
    layout, ``time_to_success_s`` over the successful episodes)."""
    out: dict = {}
    for r in rows:
        out.setdefault(r["policy"], {}).setdefault(r["user"], []).append(r)
    return {
        p: {
            u: {
                "success": mean_ci([r["success"] for r in cell]),
                "wrong_goal": mean_ci([r["wrong_goal"] for r in cell]),
                "time_to_success_s": mean_ci([r["first_success_s"] for r in cell]),
                "user_effort_s": mean_ci([r["user_effort_s"] for r in cell]),
                "knocked_over": mean_ci([r["knocked_over"] for r in cell]),
                "violation_steps": int(sum(r["violation_steps"] for r in cell)),
                "episodes": len(cell),
            }
            for u, cell in users.items()
        }
        for p, users in out.items()
    }


def _figures(best_rows: dict, base_rows: dict, seeds: np.ndarray) -> list[float]:
    """The four user targets' figures (success, time cut, effort cut, wrong goal) of
    the seeds ``seeds`` (with repeats): the best arbitration's against the baseline."""

    def mean(cell, key):
        x = np.array([cell[s][key] for s in seeds], dtype=float)
        x = x[np.isfinite(x)]
        return float(x.mean()) if x.size else math.nan

    b, a = base_rows, best_rows
    return [
        mean(a, "success"),
        1 - mean(a, "first_success_s") / mean(b, "first_success_s"),
        1 - mean(a, "user_effort_s") / mean(b, "user_effort_s"),
        mean(a, "wrong_goal"),
    ]


def assist_summary(rows: list[dict], resamples: int, seed: int = 0) -> dict:
    """The assistance half of a task's summary: per cell figures, each user's best
    arbitration and baseline, and the targets (each with ``ci``)."""
    users = list(dict.fromkeys(r["user"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    cells = _cells(rows)
    best, checks = user_targets(cells, users, policies)
    checks = [c for c in checks if not c["target"].startswith("goal_directed teleop")]
    for c in checks:  # the pick-up's wording: here a wrong object is one done, not lifted
        c["target"] = c["target"].replace("wrong object lifted", "wrong object done")
    rng = np.random.default_rng(seed)
    by_cell: dict = {}
    for r in rows:
        by_cell.setdefault((r["policy"], r["user"]), {})[r["seed"]] = r
    for user, pick in best.items():
        a, b = by_cell[(pick["best"], user)], by_cell[(pick["baseline"], user)]
        seeds = np.array(sorted(set(a) & set(b)))
        draws = np.array([_figures(a, b, rng.choice(seeds, seeds.size)) for _ in range(resamples)])
        lo, hi = np.nanpercentile(draws, [2.5, 97.5], axis=0)
        mine = [c for c in checks if c["target"].startswith(f"{user} {pick['best']}:")]
        for c, low, high in zip(mine, lo, hi, strict=True):
            c["ci"] = [float(low), float(high)]
    assisted = [r for r in rows if r["policy"] in ARBITRATIONS]
    violations = int(sum(r["violation_steps"] for r in assisted))
    checks.append(
        {
            "target": "assisted episodes: 0 constraint violation steps",
            "value": violations,
            "threshold": 0,
            "met": violations == 0,
        }
    )
    limit = TARGETS["knock_max"]
    for p in policies:
        if p not in ARBITRATIONS:
            continue
        x = np.array([r["knocked_over"] for r in rows if r["policy"] == p], dtype=float)
        share = float(x.mean())
        checks.append(
            {
                "target": f"{p}: knocked over <= 2 % (all users)",
                "value": share,
                "threshold": limit,
                "met": share <= limit,
            }
        )
    return {
        "env_id": ASSIST_ENV_ID,
        "users": users,
        "policies": policies,
        "episodes_per_cell": max(c["episodes"] for u in cells.values() for c in u.values()),
        "seeds": [min(r["seed"] for r in rows), max(r["seed"] for r in rows)],
        "cells": cells,
        "best": best,
        "targets": checks,
    }


def assist_report(a: dict) -> list[str]:
    """The lines of ``report.md`` for the assistance half of one task."""
    s0, s1 = a["seeds"]
    lines = [
        f"Assistance (`{a['env_id']}`, the goal hidden among three, seeds {s0}-{s1}, "
        f"{a['episodes_per_cell']} episodes per cell): each user's stronger "
        "teleoperation baseline -> best arbitration.",
        "",
        "| user | baseline | best | success % | time to success (s) | effort (s) | wrong % |",
        "|---|---|---|---|---|---|---|",
    ]
    cells = a["cells"]
    for user, pick in a["best"].items():
        b, p = cells[pick["baseline"]][user], cells[pick["best"]][user]

        def pair(key, scale=1.0, fmt="{:.1f}", b=b, p=p):
            return f"{fmt.format(scale * b[key]['mean'])} -> {fmt.format(scale * p[key]['mean'])}"

        lines.append(
            f"| {user} | {pick['baseline']} | {pick['best']} | "
            f"{pair('success', 100, '{:.0f}')} | {pair('time_to_success_s')} | "
            f"{pair('user_effort_s')} | {pair('wrong_goal', 100, '{:.0f}')} |"
        )
    lines.append("")
    return lines


__all__ = [
    "ASSIST_ENV_ID",
    "ASSIST_POLICIES",
    "assist_jobs",
    "assist_report",
    "assist_summary",
    "rollout",
    "run_assist_episode",
]
