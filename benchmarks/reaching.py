"""Reaching benchmark: autonomous vs teleoperated vs assisted, for every simulated user.

Runs ``JacoSharedAutonomy-v0`` (three candidate objects, hidden goal) with each policy
and each user model in ``jaco_env.users.USER_MODELS``, the same seeds (so the same
scenes and goals) for every policy, and writes into ``--out``: per-episode CSV,
``summary.json`` (mean and 95 % bootstrap CI per policy x user x metric), ``report.md``
(tables, targets met or missed) and PNG figures (thesis figures 5-1 to 5-8, belief and
alpha over time, intent accuracy).

    python -m benchmarks.reaching --quick          # about half a minute on 2 cores
    python -m benchmarks.reaching                  # about four minutes on 2 cores
    python -m benchmarks.reaching --policy runs/x/model.zip --episodes 30 --out results
    python -m benchmarks.reaching --backend ray --address auto   # on a Ray cluster

Every backend gives the same ``episodes.csv`` outside its timing columns: each episode
is a function of its job (policy, user, seed), and the rows are sorted before writing.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import ClassVar, Literal

import gymnasium as gym
from tqdm import tqdm

from benchmarks import _args
from benchmarks._backends import Backend, cli_backend
from benchmarks._machine import machine_info, machine_line
from benchmarks.reaching_episode import Job, Result, run_job
from benchmarks.reaching_report import (
    check_targets,
    method_text,
    report_markdown,
    summarise,
    target_intervals,
)
from jaco_env.users import USER_MODELS
from policies.registry import (
    POLICIES,
    PolicySpec,
    filtered_spec,
    learned_name,
    learned_spec,
    shipped_learned,
)

#: The environment of every episode.
ENV_ID = "JacoSharedAutonomy-v0"
#: Episodes per policy x user of the default run and of ``--quick``.
DEFAULT_EPISODES = 50
QUICK_EPISODES = 2
#: Users whose first-seed traces are kept for the belief and alpha figures, besides
#: the user of the thesis figures.
TRACED_USERS = ("noisy",)
#: Prefixes of the ``episodes.csv`` columns that measure this machine's speed, not the
#: episode: the only ones that differ between two runs of the same seeds.
TIMING_COLUMNS = ("solver_time", "feedback_time", "policy_time")


@dataclass(frozen=True)
class Args:
    """Command-line arguments of the reaching benchmark."""

    #: Least value of each numeric option (checked by ``_args.parse_args``).
    MINIMUMS: ClassVar[dict[str, float]] = {"episodes": 1, "max_steps": 1, "workers": 0}

    quick: bool = False
    """Short run: 2 episodes per policy x user (about half a minute)."""
    episodes: int | None = None
    """Episodes per policy x user (default 50; 2 with --quick)."""
    seed: int = 0
    """First seed; episode i uses seed + i for every policy."""
    users: tuple[str, ...] = ()
    """User models (default: every model in USER_MODELS)."""
    policies: tuple[str, ...] = ()
    """Built-in policies to run (default: all; an unknown name lists them)."""
    policy: tuple[str, ...] = ()
    """Learned checkpoints (SB3 .zip, DAgger .pt or a shipped name) for
    policies.learning.learned.load_policy; repeatable (default: the shipped ones)."""
    learned: bool = True
    """Add the shipped checkpoints when no --policy is given."""
    max_steps: int = 400
    """Step limit of an episode (400 steps: 20 s at the env's 20 Hz)."""
    workers: int = 0
    """Worker processes of the local backend, CPUs of a local Ray instance (0: one per
    CPU core)."""
    backend: Literal["local", "ray"] = "local"
    """Where the episodes run: local (this machine's process pool) or ray (one Ray task
    per episode; pip install 'jaco-env[cluster]')."""
    address: str | None = None
    """Ray cluster address for --backend ray (auto: the cluster started with ray start
    on this machine; default: a local Ray instance of --workers CPUs)."""
    goal_source: Literal["ground_truth", "camera"] = "ground_truth"
    """Where the observed goals come from: the simulator (ground_truth) or the
    simulated D435 and the perception pipeline (camera; success stays judged against
    the true objects)."""
    calibration_seed: int = 0
    """Seed of the four-point camera calibration made at env construction (camera)."""
    trust_checkpoint: bool = False
    """Load --policy SB3 archives with SB3's own load, which unpickles (runs) the
    objects stored in them: only for files you trust (by default they are rebuilt from
    their readable fields and weights, running nothing)."""
    safety_filter: bool = False
    """Run every policy behind the predictive safety filter (policies.safety); the
    table names gain "+filter"."""
    out: str = "results/reaching"
    """Output directory."""
    plots: bool = True
    """Write the PNG figures."""

    @property
    def n_episodes(self) -> int:
        """``episodes``, or its default for a quick or a full run."""
        if self.episodes is not None:
            return self.episodes
        return QUICK_EPISODES if self.quick else DEFAULT_EPISODES


def parse_args(argv: list[str] | None = None) -> Args:
    """The command line as :class:`Args`, defaults filled in (users, policies, the
    shipped checkpoints); ``--help`` comes from the field docstrings."""
    # argparse keeps only the last of repeated ``nargs="+"`` options: gather --policy.
    gather = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    gather.add_argument("--policy", action="extend", nargs="+", default=[])
    repeated, rest = gather.parse_known_args(argv)
    args = replace(_args.parse_args(Args, rest), policy=tuple(repeated.policy))
    bad = [x for x in args.policies if x not in POLICIES]
    if bad:
        raise SystemExit(f"unknown policy {bad[0]!r}; choose from {', '.join(POLICIES)}")
    learned = args.policy or (shipped_learned() if args.learned else ())
    return replace(
        args,
        users=args.users or USER_MODELS,
        policies=args.policies or tuple(POLICIES),
        policy=learned,
    )


def policy_specs(args: Args) -> dict[str, PolicySpec]:
    """Table name -> entry of every policy to run: the built-ins, then the learned."""
    specs = {name: POLICIES[name] for name in args.policies}
    specs.update(
        {learned_name(p): learned_spec(p, trusted=args.trust_checkpoint) for p in args.policy}
    )
    if args.safety_filter:
        specs = {f"{name}+filter": filtered_spec(spec) for name, spec in specs.items()}
    return specs


def env_kwargs(user: str, oracle: bool, args: Args) -> dict:
    """``gym.make`` keyword arguments of one user; ``oracle`` reveals the true goal."""
    kwargs = {"user": user, "reveal_goal": oracle, "max_episode_steps": args.max_steps}
    if args.goal_source != "ground_truth":
        kwargs.update(goal_source=args.goal_source, calibration_seed=args.calibration_seed)
    return kwargs


def env_facts(args: Args) -> tuple[str, float]:
    """The report's method paragraph and the episode limit (s), read from the env."""
    probe = gym.make(ENV_ID, **env_kwargs(args.users[0], False, args))
    env = probe.unwrapped
    facts = method_text(env), args.max_steps * env.control_dt
    probe.close()
    return facts


def make_jobs(args: Args, specs: dict[str, PolicySpec], seeds: list[int], plot_user: str):
    """Every episode, seed-major; the first seed's traces of ``plot_user`` and
    :data:`TRACED_USERS` are kept for the figures."""
    return [
        Job(
            policy=name,
            spec=spec,
            seed=s,
            env_id=ENV_ID,
            env_kwargs=env_kwargs(user, spec.oracle, args),
            keep_trace=s == seeds[0] and user in (plot_user, *TRACED_USERS),
        )
        for s in seeds
        for user in args.users
        for name, spec in specs.items()
    ]


def run_jobs(jobs: list[Job], backend: Backend) -> list[Result]:
    """Run the jobs on ``backend``, the progress bar advancing as each completes; the
    results in the order of ``jobs``, each counted once (keyed by its job's index,
    whatever a retried worker sends)."""
    results: dict[int, Result] = {}
    for i, result in tqdm(backend.map_unordered(run_job, jobs), total=len(jobs), desc="episodes"):
        results[i] = result
    return [results[i] for i in range(len(jobs))]


def sort_results(results: list[Result], names: list[str], users: tuple[str, ...]):
    """The results sorted by policy and user in the order given, then by seed."""
    order = {n: i for i, n in enumerate(names)}
    uorder = {u: i for i, u in enumerate(users)}
    return sorted(results, key=lambda r: (order[r.job.policy], uorder[r.job.user], r.job.seed))


def episode_row(result: Result) -> dict:
    """One row of ``episodes.csv``: ``policy, user, seed``, then the metrics."""
    job = result.job
    return {"policy": job.policy, "user": job.user, "seed": job.seed, **result.metrics}


def write_csv(path: Path, rows: list[dict]) -> None:
    """The episode rows as CSV, one column per key of the first row."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark and write its outputs; returns the ``summary.json`` document."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    backend = cli_backend(args.backend, args.workers, args.address)
    episodes = args.n_episodes
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    specs = policy_specs(args)
    names = list(specs)
    seeds = [args.seed + i for i in range(episodes)]
    plot_user = "goal_directed" if "goal_directed" in args.users else args.users[0]
    method, limit_s = env_facts(args)
    jobs = make_jobs(args, specs, seeds, plot_user)
    print(
        f"reaching benchmark: {len(names)} policies x {len(args.users)} users x "
        f"{episodes} episodes on {machine_line()}, {backend}"
    )
    t0 = time.perf_counter()
    with backend:
        results = run_jobs(jobs, backend)
        workers = backend.workers
    wall = time.perf_counter() - t0
    results = sort_results(results, names, args.users)
    rows = [episode_row(r) for r in results]
    write_csv(out / "episodes.csv", rows)
    summary = summarise(rows)
    candidates = [n for n in names if specs[n].arbitration]
    checks = check_targets(summary, args.users, candidates, limit_s)
    target_intervals(rows, checks, args.users, limit_s)
    meta = {
        "command": " ".join(["python -m benchmarks.reaching", *argv]),
        "machine": machine_line(),
        "episodes": episodes,
        "seeds": f"{seeds[0]}..{seeds[-1]}",
        "backend": args.backend,
        "workers": workers,
        "wall_s": wall,
        "candidates": candidates,
    }
    descriptions = {n: spec.description for n, spec in specs.items()}
    doc = {
        "method": method,
        "machine": machine_info(),
        "args": asdict(args),
        "meta": meta,
        "policies": descriptions,
        "targets": checks,
        "results": summary,
    }
    (out / "summary.json").write_text(json.dumps(doc, indent=1, allow_nan=True), encoding="utf-8")
    report = report_markdown(summary, checks, meta, descriptions, method, rows)
    (out / "report.md").write_text(report, encoding="utf-8")
    if args.plots:
        from benchmarks import plots

        traces = {(r.job.policy, r.job.user): r.trace for r in results if r.trace is not None}
        plots.write_all(out, traces, rows, plot_user)
    met = sum(c["met"] for c in checks)
    print(
        f"wrote {out}/episodes.csv, summary.json, report.md ({met}/{len(checks)} targets "
        f"met) in {wall:.0f} s"
    )
    return doc


if __name__ == "__main__":
    main()
