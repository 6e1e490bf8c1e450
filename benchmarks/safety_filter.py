"""The predictive safety filter behind every shipped learned policy and the expert.

For each policy, the same seeded episodes run twice, unfiltered and behind
``policies.safety.SafetyFilter``; the report gives success, the steps that raised a
safety flag (EE speed, ground, joint limits), the filter's intervention rate, the
steps whose proposal passed bitwise unchanged, the size of the changes, the
constraints named, and the filter's step time (median, one core) beside the NMPC
expert's own.

    python -m benchmarks.safety_filter                     # 50 episodes per policy
    python -m benchmarks.safety_filter --episodes 5 --policies sac_her_reach_position
    python -m benchmarks.safety_filter --policies dagger_assist@laggy+noisy

A name ``policy@user`` runs a shared-autonomy checkpoint with that simulated user
(``jaco_env.users.USER_MODELS``) in place of the one it was trained with.

Seeds: ``--seed`` (default 70000, a range no training, tuning or other benchmark
uses) to ``--seed + episodes - 1``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

import jaco_env  # noqa: F401
from benchmarks._machine import machine_line
from jaco_env.users import USER_MODELS
from policies.learning.learned import OTHER_CHECKPOINTS, SHIPPED_CHECKPOINTS, load_policy
from policies.nmpc_expert import NMPCExpert
from policies.safety import SafetyFilter, SafetyFilterConfig, filter_nmpc_config

METHOD = (
    "policies.safety.SafetyFilter: the NMPC (Gauss-Newton RTI, Riccati QP) with the "
    "cost ||u_k - u_proposed||^2 over a {n}-step horizon of {ts} s, every constraint "
    "of the expert (joint boxes and speeds, EE speeds, ground, line of sight, objects "
    "as obstacles, the joint acceleration limit on the applied command), then the "
    "expert's filter on the applied command; a result within 1e-6 rad/s of the "
    "proposal is the proposal"
)
#: Policies measured by default: the shipped checkpoints (``dagger_assist`` also with
#: the hardest user, where it broke the ground and speed limits unfiltered) and the
#: autonomous expert.
DEFAULT_POLICIES = (
    *SHIPPED_CHECKPOINTS,
    *OTHER_CHECKPOINTS,
    "dagger_assist@laggy+noisy",
    "nmpc_expert",
)
_FLAGS = ("violation_speed", "violation_ground", "violation_joint_limits")
#: What must hold behind the filter (issue 21): no violation step, success within
#: 2 points of the unfiltered policy, the expert's own commands unchanged in 95 % of
#: its steps, the filter's median step at most 0.5 ms.
TARGETS = {
    "success_drop_max": 0.02,
    "expert_unchanged_min": 0.95,
    "filter_step_median_max_ms": 0.5,
}


def _env_for(name: str):
    if name == "nmpc_expert":
        return "JacoReach-v0", {}, NMPCExpert()
    base, _, user = name.partition("@")
    policy = load_policy(base)
    meta = getattr(policy, "meta", {}) or {}
    env_id = meta.get("env_id", "JacoReach-v0")
    kwargs = dict(meta.get("env_kwargs", {}))
    if user:
        if env_id != "JacoSharedAutonomy-v0" and env_id != "JacoTeleop-v0":
            raise ValueError(f"{name!r}: {base!r} runs on {env_id}, which has no user")
        if user not in USER_MODELS:
            raise ValueError(f"{name!r}: unknown user model {user!r}; known: {sorted(USER_MODELS)}")
        kwargs["user"] = user
    return env_id, kwargs, policy


def run_policy(name: str, episodes: int, seed: int, filtered: bool, horizon: int) -> dict:
    """Episodes of one policy, filtered or not: per-episode success and counts."""
    env_id, kwargs, policy = _env_for(name)
    env = gym.make(env_id, **kwargs)
    sf = None
    if filtered:
        cfg = SafetyFilterConfig(nmpc=filter_nmpc_config(horizon=horizon))
        sf = SafetyFilter(policy, cfg, control_dt_s=env.unwrapped.dt)
    rows, times, active = [], [], Counter()
    changes = []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        start = True
        flags = dict.fromkeys(_FLAGS, 0)
        steps = interventions = touch_steps = 0
        done = False
        while not done:
            agent = sf if sf is not None else policy
            action, _ = agent.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            if sf is not None:
                rec = sf.last_record
                times.append(rec.solve_s)
                if rec.intervened:
                    interventions += 1
                    changes.append(rec.change_radps)
                    active.update(rec.active)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            for k in _FLAGS:
                flags[k] += bool(info[k])
            goal = info.get("goal_object")
            touch_steps += any(o != goal for o in info.get("objects_touched", ()))
            done = terminated or truncated
        rows.append(
            {
                "seed": seed + ep,
                "success": bool(info.get("is_success", False)),
                "steps": steps,
                "interventions": interventions,
                "other_object_touch_steps": touch_steps,
                **{f"{k}_steps": v for k, v in flags.items()},
            }
        )
    env.close()
    steps = sum(r["steps"] for r in rows)
    out = {
        "policy": name,
        "env_id": env_id,
        "env_kwargs": kwargs,
        "filtered": filtered,
        "episodes": episodes,
        "success": float(np.mean([r["success"] for r in rows])),
        "violation_steps": int(sum(sum(r[f"{k}_steps"] for k in _FLAGS) for r in rows)),
        **{f"{k}_steps": int(sum(r[f"{k}_steps"] for r in rows)) for k in _FLAGS},
        "steps": steps,
        "episodes_with_violation": int(sum(any(r[f"{k}_steps"] for k in _FLAGS) for r in rows)),
        "other_object_touch_steps": int(sum(r["other_object_touch_steps"] for r in rows)),
        "episodes_touching_other_object": int(sum(r["other_object_touch_steps"] > 0 for r in rows)),
    }
    if filtered:
        out |= {
            "intervention_rate": sum(r["interventions"] for r in rows) / steps,
            "passed_unchanged": 1.0 - sum(r["interventions"] for r in rows) / steps,
            "change_median_radps": float(np.median(changes)) if changes else 0.0,
            "active": dict(active.most_common()),
            "filter_step_median_ms": float(np.median(times) * 1e3),
            "filter_step_p99_ms": float(np.percentile(times, 99) * 1e3),
        }
    return out


def expert_step_ms(steps: int = 400) -> float:
    """Median wall time of the NMPC expert's own ``predict`` on ``JacoReach-v0`` (ms)."""
    env = gym.make("JacoReach-v0")
    expert = NMPCExpert()
    obs, _ = env.reset(seed=1)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        a, _ = expert.predict(obs)
        times.append(time.perf_counter() - t0)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset()
            expert.reset()
    return float(np.median(times) * 1e3)


def targets(results: list[dict]) -> list[dict]:
    """The figures that must hold, each with its value, goal and whether it is met."""
    by = {(r["policy"], r["filtered"]): r for r in results}
    out = []
    for (name, filtered), r in by.items():
        if not filtered or (name, False) not in by:
            continue
        plain = by[(name, False)]
        out.append(
            {
                "target": f"{name}: 0 violation steps behind the filter",
                "value": r["violation_steps"],
                "goal": "== 0",
                "met": r["violation_steps"] == 0,
            }
        )
        drop = plain["success"] - r["success"]
        out.append(
            {
                "target": f"{name}: success within 2 points of unfiltered "
                f"({plain['success']:.2f} -> {r['success']:.2f})",
                "value": round(drop, 4),
                "goal": f"<= {TARGETS['success_drop_max']}",
                "met": drop <= TARGETS["success_drop_max"] + 1e-9,
            }
        )
        out.append(
            {
                "target": f"{name}: filter step median (ms)",
                "value": round(r["filter_step_median_ms"], 4),
                "goal": f"<= {TARGETS['filter_step_median_max_ms']}",
                "met": r["filter_step_median_ms"] <= TARGETS["filter_step_median_max_ms"],
            }
        )
        if name == "nmpc_expert":
            out.append(
                {
                    "target": "nmpc_expert: own commands passed unchanged (share of steps)",
                    "value": round(r["passed_unchanged"], 4),
                    "goal": f">= {TARGETS['expert_unchanged_min']}",
                    "met": r["passed_unchanged"] >= TARGETS["expert_unchanged_min"],
                }
            )
    return out


def report(results: list[dict], args, expert_ms: float) -> str:
    lines = [
        "# The safety filter behind every policy",
        "",
        f"Method: {METHOD.format(n=args.horizon, ts=0.05)}.",
        f"Machine: {machine_line()}.",
        f"Seeds: {args.seed}-{args.seed + args.episodes - 1} ({args.episodes} episodes per "
        "policy, the same with and without the filter).",
        f"NMPC expert step (predict, median): {expert_ms:.3f} ms.",
        "",
        "| policy | env | filter | success | violation steps (speed/ground/joint) | "
        "episodes with one | steps touching another object (episodes) | intervention rate | "
        "change median rad/s | step median ms | constraints named |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        viol = (
            f"{r['violation_steps']} ({r['violation_speed_steps']}/"
            f"{r['violation_ground_steps']}/{r['violation_joint_limits_steps']})"
        )
        if r["filtered"]:
            extra = (
                f"{r['intervention_rate']:.3f} | {r['change_median_radps']:.3f} | "
                f"{r['filter_step_median_ms']:.3f} | "
                + ", ".join(f"{k} {v}" for k, v in r["active"].items())
            )
        else:
            extra = "- | - | - | -"
        lines.append(
            f"| {r['policy']} | {r['env_id']} | {'on' if r['filtered'] else 'off'} | "
            f"{r['success']:.2f} | {viol} | {r['episodes_with_violation']} | "
            f"{r['other_object_touch_steps']} ({r['episodes_touching_other_object']}) | {extra} |"
        )
    tg = targets(results)
    lines += [
        "",
        f"## Targets: {sum(t['met'] for t in tg)} of {len(tg)} met",
        "",
        "| target | value | goal | met |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {t['target']} | {t['value']} | {t['goal']} | {'yes' if t['met'] else 'NO'} |"
        for t in tg
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=70000)
    p.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES))
    p.add_argument("--horizon", type=int, default=filter_nmpc_config().horizon)
    p.add_argument("--out", default="results/safety_filter")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.horizon < 1:
        p.error(f"--horizon must be >= 1, got {args.horizon}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for name in args.policies:
        for filtered in (False, True):
            r = run_policy(name, args.episodes, args.seed, filtered, args.horizon)
            results.append(r)
            print(json.dumps(r), flush=True)
    expert_ms = expert_step_ms()
    doc = {"machine": machine_line(), "seed": args.seed, "results": results}
    doc["expert_step_median_ms"] = expert_ms
    doc["targets"] = targets(results)
    doc["targets_met"] = sum(t["met"] for t in doc["targets"])
    (out / "summary.json").write_text(json.dumps(doc, indent=2))
    text = report(results, args, expert_ms)
    (out / "report.md").write_text(text)
    print(text)
    return doc


if __name__ == "__main__":
    main()
