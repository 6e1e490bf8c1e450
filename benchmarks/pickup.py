"""The pick-up benchmark: autonomous vs teleoperated vs assisted grasp and lift.

Two parts, one command:

1. **Autonomous**: ``JacoPickUp-v0`` (three objects, the goal among them) with the NMPC
   pick-up expert (:class:`policies.grasping.PickUpExpert`), from ``--auto-seed`` on
   until every object kind has ``--auto-per-kind`` episodes as the goal: success, no
   object knocked over, time to success (lifted 0.10 m and held 1 s), drops.
2. **Joystick users**: ``JacoSharedAutonomy-v0`` with ``task="pickup"`` (three
   candidates, hidden goal, 30 s) for every policy x user model: the oracle
   (``autonomous``: the pick-up expert on the revealed goal), the teleoperation
   baselines (``teleop``, ``thesis_teleop``: the user reaches, closes the hand in mode
   3, lifts in mode 1) and every arbitration of the reaching benchmark with the
   pick-up assistance (:class:`policies.grasping.PickUpAssist`: it closes the hand when
   the belief is confident and the hand is around the predicted object, and lifts a
   grasped one with the robot's share).

Safety (every policy, all users pooled): the share of episodes in which an object was
knocked over, the violation steps and, with ``--safety-filter`` (every policy behind
:class:`policies.safety.SafetyFilter`), the share of steps the filter changed.

    python -m benchmarks.pickup                      # defaults -> results/pickup/
    python -m benchmarks.pickup --quick --out /tmp/pq  # a minute or two

Outputs: ``episodes.csv`` (the joystick part, one row per episode), ``autonomous.csv``,
``summary.json`` (means with 95 % bootstrap CIs, targets, machine), ``report.md`` and
``pickup.png`` (success, time to success and user effort per policy and user).
The targets, ``report.md`` and ``pickup.png`` are written by ``benchmarks.pickup_report``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks import _args
from benchmarks._backends import cli_backend
from benchmarks._machine import machine_info, machine_line
from benchmarks.metrics import mean_ci
from benchmarks.pickup_report import (
    ARBITRATIONS,
    AUTO_ENV_ID,
    ENV_ID,
    SAFETY_COLUMNS,
    TARGETS,
    TELEOP_BASELINES,
    VIOLATIONS,
    auto_targets,
    baseline,
    count_met,
    knock_targets,
    plot,
    report_markdown,
    target_intervals,
    user_targets,
)
from benchmarks.reaching import write_csv
from benchmarks.reaching_report import summarise
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.users import USER_MODELS
from policies.assist.grasping import PickUpExpert
from policies.registry import POLICIES, nmpc_experts
from policies.safety import SafetyFilter

#: The policies of the joystick part: the oracle, two teleoperation baselines and the
#: reaching benchmark's arbitrations (with the pick-up assistance).
POLICY_NAMES = (
    "autonomous",
    "teleop",
    "thesis_teleop",
    "fixed",
    "ramp",
    "predict_then_act",
    "hindsight",
    "cost_blend",
)


@dataclass(frozen=True)
class Args:
    """Command-line arguments of the pick-up benchmark."""

    #: Least value of each numeric option (checked by ``_args.parse_args``).
    MINIMUMS: ClassVar[dict[str, float]] = {
        "episodes": 1,
        "auto_per_kind": 0,
        "max_steps": 1,
        "workers": 0,
    }

    quick: bool = False
    """Two episodes per cell, two users, 4 autonomous episodes per object kind."""
    episodes: int = 50
    """Episodes per policy x user (seeds ``seed`` .. ``seed + episodes - 1``; 50 as in
    the reaching benchmark: a 20-episode cell is +-20 points)."""
    seed: int = 0
    """First seed of the joystick part."""
    auto_per_kind: int = 50
    """Autonomous episodes per goal object kind."""
    auto_seed: int = 1000
    """First seed of the autonomous part (the expert was tuned on seeds 0-23)."""
    users: tuple[str, ...] = ()
    """User models (default: all of ``jaco_env.users.USER_MODELS``)."""
    policies: tuple[str, ...] = ()
    """Policies of the joystick part (default: ``POLICY_NAMES``)."""
    max_steps: int = 600
    """Step limit of an episode (600 x 0.05 s = 30 s)."""
    workers: int = 0
    """Worker processes (0: one per CPU)."""
    backend: Literal["local", "ray"] = "local"
    """Execution backend (``docs/cluster.md``)."""
    address: str | None = None
    """Ray cluster address (``--backend ray``)."""
    out: str = "results/pickup"
    """Output directory."""
    plots: bool = True
    """Write ``pickup.png``."""
    safety_filter: bool = False
    """Run every policy, the autonomous expert included, behind the predictive safety
    filter (``policies.safety``); the rows gain the share of steps it changed."""

    def resolved(self) -> Args:
        """Defaults filled in and ``--quick`` applied; unknown names rejected."""
        users = self.users or USER_MODELS
        policies = self.policies or POLICY_NAMES
        bad = [p for p in policies if p not in POLICY_NAMES]
        if bad:
            raise SystemExit(f"unknown policy {bad[0]!r}; known: {', '.join(POLICY_NAMES)}")
        bad = [u for u in users if u not in USER_MODELS]
        if bad:
            raise SystemExit(f"unknown user model {bad[0]!r}; known: {', '.join(USER_MODELS)}")
        if self.quick:
            q = {"episodes": 2, "auto_per_kind": 4, "users": tuple(users[:2])}
            return Args(**{**asdict(self), **q, "policies": tuple(policies), "quick": False})
        return Args(**{**asdict(self), "users": tuple(users), "policies": tuple(policies)})


@dataclass(frozen=True)
class Job:
    """One episode: ``policy`` x ``user`` (None: the autonomous part) x ``seed``."""

    policy: str
    user: str | None
    seed: int
    max_steps: int
    safety_filter: bool = False


# -- one episode (module level: workers unpickle it) --------------------------------------
_CACHE: dict[tuple, Any] = {}


def _oracle(policy: str) -> bool:
    """The policy sees the user's goal (``reveal_goal``)."""
    return policy == "autonomous" or POLICIES[policy].oracle


def _env(job: Job):
    key = ("env", job.user, _oracle(job.policy), job.max_steps)
    if key not in _CACHE:
        if job.user is None:
            kw = {"n_objects": 3, "terminate_on_success": True}
            _CACHE[key] = gym.make(AUTO_ENV_ID, max_episode_steps=job.max_steps, **kw)
        else:
            kw = {"task": "pickup", "user": job.user, "reveal_goal": _oracle(job.policy)}
            _CACHE[key] = gym.make(ENV_ID, max_episode_steps=job.max_steps, **kw)
    return _CACHE[key]


def _policy(job: Job, dt: float):
    key = ("policy", job.policy, dt, job.safety_filter)
    if key not in _CACHE:
        auto = job.policy == "autonomous"
        policy = PickUpExpert(dt) if auto else POLICIES[job.policy].make(dt, task="pickup")
        _CACHE[key] = SafetyFilter(policy, control_dt_s=dt) if job.safety_filter else policy
    return _CACHE[key]


def run_pickup_job(job: Job) -> dict[str, Any]:
    """Run one episode and return its metrics row."""
    env = _env(job)
    policy = _policy(job, env.unwrapped.dt)
    for expert in nmpc_experts(policy):  # PickUpExpert's ``expert`` included
        expert.set_camera_position(env.unwrapped.camera_position_m)
    obs, info = env.reset(seed=job.seed)
    start, grasp_t, violations = True, math.nan, dict.fromkeys(VIOLATIONS, 0)
    t0 = time.perf_counter()
    steps = changed = 0
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if job.safety_filter:
            changed += policy.last_record.intervened
        if info["is_grasped"] and math.isnan(grasp_t):
            grasp_t = info["time_s"]
        for k in VIOLATIONS:
            violations[k] += bool(info[k])
        if terminated or truncated:
            break
    success = bool(info["is_success"])
    row = {
        "policy": job.policy,
        "user": job.user or "none",
        "seed": job.seed,
        "goal_object": info["goal_object"],
        "success": float(success),
        "wrong_goal": float(info.get("is_wrong_goal", False)),
        "timeout": float(not success and not info.get("is_wrong_goal", False)),
        "time_to_success_s": info["time_s"] if success else math.nan,
        "grasp_time_s": grasp_t,
        "episode_time_s": info["time_s"],
        "dropped": float(info["object_dropped"]),
        "knocked_over": float(len(info["objects_knocked_over"])),
        "any_knocked_over": float(bool(info["objects_knocked_over"])),
        "mode_switches": float(info.get("mode_switches", 0)),
        "user_effort_s": float(info.get("user_effort_s", 0.0)),
        **{k.replace("violation_", "violation_steps_"): float(v) for k, v in violations.items()},
        "policy_time_mean_ms": 1e3 * (time.perf_counter() - t0) / steps,
        "filter_intervention_share": changed / steps if job.safety_filter else math.nan,
    }
    return row


# -- the runs -------------------------------------------------------------------------
def auto_jobs(args: Args):
    """Autonomous jobs from ``auto_seed`` until every kind has ``auto_per_kind``."""
    probe = gym.make(AUTO_ENV_ID, n_objects=3).unwrapped
    counts = dict.fromkeys(OBJECT_NAMES, 0)
    seed = args.auto_seed
    while min(counts.values()) < args.auto_per_kind:
        probe.reset(seed=seed)
        kind = probe.target_object
        if counts[kind] < args.auto_per_kind:
            counts[kind] += 1
            yield Job("autonomous", None, seed, args.max_steps, args.safety_filter)
        seed += 1


def user_jobs(args: Args) -> list[Job]:
    return [
        Job(p, u, args.seed + i, args.max_steps, args.safety_filter)
        for p in args.policies
        for u in args.users
        for i in range(args.episodes)
    ]


def run(jobs, backend, total: int, desc: str) -> list[dict]:
    rows: dict[int, dict] = {}
    for i, row in tqdm(backend.map_unordered(run_pickup_job, jobs), total=total, desc=desc):
        rows[i] = row
    return [rows[i] for i in sorted(rows)]


def pooled_safety(auto_rows: list[dict], rows: list[dict], policies) -> dict[str, dict]:
    """Per policy over every user and seed (and the autonomous part as
    ``autonomous (JacoPickUp-v0)``): :data:`SAFETY_COLUMNS` as mean and 95 % CI."""
    groups = {f"autonomous ({AUTO_ENV_ID})": auto_rows}
    groups.update({p: [r for r in rows if r["policy"] == p] for p in policies})
    out = {}
    for name, sel in groups.items():
        if not sel:
            continue
        stats = {"episodes": len(sel)}
        for key in SAFETY_COLUMNS:
            if key == "any_violation":
                values = [
                    float(any(r[k.replace("violation_", "violation_steps_")] for k in VIOLATIONS))
                    for r in sel
                ]
            else:
                values = [float(r.get(key, math.nan)) for r in sel]
            stats[key] = mean_ci(values)
        out[name] = stats
    return out


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark and write its outputs; returns the ``summary.json`` document."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _args.parse_args(Args, argv).resolved()
    backend = cli_backend(args.backend, args.workers, args.address)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = user_jobs(args)
    n_auto = args.auto_per_kind * len(OBJECT_NAMES)
    print(
        f"pick-up benchmark: {len(args.policies)} policies x {len(args.users)} users x "
        f"{args.episodes} episodes + {n_auto} autonomous on {machine_line()}, {backend}"
    )
    t0 = time.perf_counter()
    with backend:
        auto_rows = run(auto_jobs(args), backend, n_auto, "autonomous")
        rows = run(jobs, backend, len(jobs), "episodes")
        workers = backend.workers
    wall = time.perf_counter() - t0
    for name, table in (("autonomous.csv", auto_rows), ("episodes.csv", rows)):
        if table:
            write_csv(out / name, table)
    numeric = [{k: v for k, v in r.items() if k != "goal_object"} for r in rows]
    summary = summarise(numeric)
    per_kind, auto_checks = auto_targets(auto_rows)
    best, user_checks = user_targets(summary, args.users, args.policies)
    auto_all = {k: mean_ci([r[k] for r in auto_rows]) for k in ("success", "any_knocked_over")}
    pooled = pooled_safety(auto_rows, rows, args.policies)
    if not rows:
        raise SystemExit("no joystick episodes to run (--episodes, --users, --policies)")
    doc = {
        "method": {"env_id": ENV_ID, "autonomous_env_id": AUTO_ENV_ID, "targets": TARGETS},
        "machine": machine_info(),
        "meta": {
            "command": " ".join(["python -m benchmarks.pickup", *argv]),
            "machine": machine_line(),
            "episodes": args.episodes,
            "seeds": f"{args.seed}..{args.seed + args.episodes - 1}",
            "auto_per_kind": args.auto_per_kind,
            "auto_seed": args.auto_seed,
            "limit_s": args.max_steps * gym.make(ENV_ID, task="pickup").unwrapped.dt,
            "workers": workers,
            "wall_s": wall,
            "users": list(args.users),
            "policies": list(args.policies),
        },
        "autonomous": per_kind,
        "autonomous_all": auto_all,
        "best": best,
        "summary": summary,
        "safety": pooled,
        "targets": auto_checks + user_checks + knock_targets(pooled),
    }
    target_intervals(auto_rows, rows, doc["targets"], best)
    (out / "summary.json").write_text(json.dumps(doc, indent=1, default=float))
    (out / "report.md").write_text(report_markdown(doc))
    if args.plots:
        plot(doc, out / "pickup.png")
    n_met, n_judged, n_open = count_met(doc["targets"])
    print(
        f"wrote {out}/episodes.csv, autonomous.csv, summary.json, report.md "
        f"({n_met}/{n_judged} targets met, {n_open} not comparable) in {wall:.0f} s"
    )
    return doc


#: The public names, those of ``benchmarks.pickup_report`` included (defined here
#: before the report moved out).
__all__ = [
    "ARBITRATIONS",
    "AUTO_ENV_ID",
    "ENV_ID",
    "POLICY_NAMES",
    "SAFETY_COLUMNS",
    "TARGETS",
    "TELEOP_BASELINES",
    "VIOLATIONS",
    "Args",
    "Job",
    "auto_jobs",
    "auto_targets",
    "baseline",
    "knock_targets",
    "main",
    "plot",
    "pooled_safety",
    "report_markdown",
    "run",
    "run_pickup_job",
    "user_jobs",
    "user_targets",
]


if __name__ == "__main__":
    main()
