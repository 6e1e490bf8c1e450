"""Training seeds of a recipe, reported as the field reports them (Agarwal et al. 2021,
"Deep RL at the edge of the statistical precipice", with their ``rliable``).

Each seed trains the recipe from scratch; every trained model is then evaluated on the
same held-out seeds for every user (the scores are paired across runs), and the runs x
users matrix of success rates is aggregated: the interquartile mean (IQM) and the mean
over runs and users, each with a 95 % stratified bootstrap CI (runs resampled within
each user), beside every user's mean and min-max over the runs. The wrong-goal rate
gets the same. The recipe today is ``assist_net`` (``benchmarks/train_assist_net.py``,
the shipped ``assist_net`` checkpoint's).

    python -m benchmarks.seed_sweep                      # seeds 0 1 2, one after another
    python -m benchmarks.seed_sweep --runs runs/<seed-0 run> --seeds 1 2   # reuse a trained run
    python -m benchmarks.seed_sweep --backend ray        # one Ray task per training

``--backend ray`` runs each training as one Ray task (``--train-workers`` rollout
processes in it); the task returns the trained weights with the run directory it wrote
on its node, and the evaluation runs here. Outputs in ``--out``: ``summary.json`` (the
per-run figures, the aggregates, the machine, the seeds of every stage) and
``report.md``. Needs ``pip install 'jaco-env[stats]'`` (``rliable``).
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from benchmarks import train_assist_net as recipe
from benchmarks._args import parse_args
from benchmarks._backends import make_backend
from benchmarks._machine import machine_line
from jaco_env.users import USER_MODELS


@dataclass(frozen=True)
class Args:
    recipe: Literal[
        "assist_net",
        "dagger_assist",
        "dagger_reach",
        "residual_laggy_noisy",
        "sac_her_reach_position",
        "ppo_reach_position",
    ] = "assist_net"
    """The training recipe swept: a shipped checkpoint's (``assist_net``, or a training
    script of :data:`benchmarks._sweep_recipes.SCRIPT_RECIPES`)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds (the recipe's ``--seed``); those of ``--runs`` are not retrained."""
    runs: tuple[str, ...] = ()
    """Run directories of the recipe already trained (their seed from ``args.json``)."""
    train_args: str = "{}"
    """JSON overrides of the recipe's arguments (e.g. {"iterations": 2})."""
    eval_seed: int = 166_000
    """First reset seed of the evaluation (episode i of every user: eval_seed + i)."""
    episodes: int = 30
    """Evaluation episodes per user and run."""
    users: tuple[str, ...] = USER_MODELS
    """Users of the evaluation (``assist_net``; a script recipe evaluates its own)."""
    workers: int = 2
    """Evaluation processes, and the rollout processes of a local training."""
    backend: Literal["local", "ray"] = "local"
    """Where the trainings run: here one after another, or one Ray task each."""
    address: str | None = None
    """Ray cluster address (default: a local instance of --workers CPUs)."""
    train_workers: int = 1
    """Rollout processes inside each Ray training task."""
    reps: int = 20_000
    """Bootstrap resamples of the CIs."""
    out: str = "results/seed_sweep"
    """Output directory."""


def _train_one(job: dict) -> dict:
    """Train one seed (a backend job): its run directory and network."""
    return _read_run(recipe.train(recipe.Args(**job["args"]), Path(job["root"])))


def _read_run(run_dir: Path) -> dict:
    """A trained run's directory and network (its checkpoint, checked as it is read)."""
    from policies.learning.assist_net import AssistNet

    return {"run_dir": str(run_dir), "net": AssistNet.load(Path(run_dir) / "policy.pt")}


def aggregate(scores: np.ndarray, reps: int, seed: int = 0) -> dict:
    """IQM and mean of a runs x tasks score matrix with 95 % stratified bootstrap CIs
    (``rliable``); ``{"iqm": [point, lo, hi], "mean": [...]}``."""
    from rliable import library as rly
    from rliable import metrics

    def func(x):
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    with warnings.catch_warnings():  # arch's notice that it will drop RandomState
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates(
            {"m": scores}, func, reps=reps, random_state=np.random.RandomState(seed)
        )
    return {
        "iqm": [float(point["m"][0]), float(ci["m"][0, 0]), float(ci["m"][1, 0])],
        "mean": [float(point["m"][1]), float(ci["m"][0, 1]), float(ci["m"][1, 1])],
    }


def sweep(args: Args) -> dict:
    """Train, evaluate and aggregate (see the module doc); returns the summary."""
    if args.recipe != "assist_net":
        return _sweep_script(args)
    recipe.check_users(args.users)
    base = {**json.loads(args.train_args)}
    if "seed" in base:
        raise ValueError("give the training seeds with --seeds, not in --train-args")
    runs = [_read_run(Path(r)) for r in args.runs]
    have = {r["net"].meta["seed"] for r in runs}
    todo = [s for s in args.seeds if s not in have]
    root = Path(args.out) / "runs"
    t0 = time.perf_counter()
    if todo:
        workers = args.workers if args.backend == "local" else args.train_workers
        jobs = [
            {"args": {**base, "seed": s, "val_episodes": 0, "workers": workers}, "root": str(root)}
            for s in todo
        ]
        if args.backend == "local":
            runs += [_train_one(job) for job in jobs]
        else:
            with make_backend("ray", args.workers, args.address) as backend:
                runs += [r for _, r in sorted(backend.map_unordered(_train_one, jobs))]
    train_s = time.perf_counter() - t0
    runs.sort(key=lambda r: r["net"].meta["seed"])
    eval_args = recipe.Args(
        users=args.users,
        val_seed=args.eval_seed,
        val_episodes=args.episodes,
        workers=args.workers,
        **{k: v for k, v in base.items() if k in ("n_goals", "rationality_per_s", "max_steps")},
    )
    per_run = []
    with recipe._pool(args.workers) as pool:
        for r in runs:
            figures = recipe.validate(pool, eval_args, r["net"].state(), "learner")
            meta = r["net"].meta
            per_run.append(
                {
                    "seed": meta["seed"],
                    "run_dir": r["run_dir"],
                    "budget_labels": meta["budget_labels"],
                    "train_wall_s": meta["train_wall_s"],
                    "users": figures,
                }
            )
            print(
                json.dumps(
                    {"seed": meta["seed"], **{u: f["success_rate"] for u, f in figures.items()}}
                )
            )
    return _summary(args, per_run, list(args.users), train_s)


def _train_script(job: dict) -> dict:
    """Train one seed of a script recipe (a backend job)."""
    from benchmarks._sweep_recipes import SCRIPT_RECIPES, train_script

    return train_script(SCRIPT_RECIPES[job["recipe"]], job["seed"], job["overrides"])


def _wall(run_dir: str) -> float | None:
    """The training wall time (s) a run of a training script recorded in its
    ``results.json``, None if it did not."""
    path = Path(run_dir) / "results.json"
    if not path.is_file():
        return None
    wall = json.loads(path.read_text()).get("train_wall_s")
    return None if wall is None else round(float(wall), 1)


def _sweep_script(args: Args) -> dict:
    """:func:`sweep` for a training script of :data:`SCRIPT_RECIPES`."""
    from benchmarks._sweep_recipes import SCRIPT_RECIPES, evaluate_script, run_seed

    spec = SCRIPT_RECIPES[args.recipe]
    overrides = json.loads(args.train_args)
    if "seed" in overrides:
        raise ValueError("give the training seeds with --seeds, not in --train-args")
    runs = [{"run_dir": r, "seed": run_seed(r), "train_wall_s": _wall(r)} for r in args.runs]
    have = {r["seed"] for r in runs}
    jobs = [
        {"recipe": args.recipe, "seed": s, "overrides": overrides}
        for s in args.seeds
        if s not in have
    ]
    t0 = time.perf_counter()
    if args.backend == "local":
        runs += [_train_script(job) for job in jobs]
    elif jobs:
        with make_backend("ray", args.workers, args.address) as backend:
            runs += [r for _, r in sorted(backend.map_unordered(_train_script, jobs))]
    train_s = time.perf_counter() - t0
    per_run = []
    for r in sorted(runs, key=lambda r: r["seed"]):
        figures = evaluate_script(spec, r["run_dir"], args.episodes, args.eval_seed)
        per_run.append({**r, "budget": spec.budget, "users": figures})
        print(json.dumps({"seed": r["seed"], **{u: f["success_rate"] for u, f in figures.items()}}))
    return _summary(args, per_run, list(spec.tasks()), train_s)


def _summary(args: Args, per_run: list[dict], users: list[str], train_s: float) -> dict:
    """The summary of evaluated runs: per-run figures and the aggregates."""
    summary = {
        "recipe": args.recipe,
        "command": "python -m benchmarks.seed_sweep " + " ".join(sys.argv[1:]),
        "machine": machine_line(),
        "backend": args.backend,
        "eval_seeds": [args.eval_seed, args.eval_seed + args.episodes - 1],
        "episodes_per_user": args.episodes,
        "train_s_here": round(train_s, 1),
        "runs": per_run,
        "aggregate": {},
    }
    for key in ("success_rate", "wrong_goal_rate"):
        m = np.array([[r["users"][u][key] for u in users] for r in per_run])
        summary["aggregate"][key] = {
            **aggregate(m, args.reps),
            "per_user": {
                u: {
                    "mean": float(m[:, j].mean()),
                    "min": float(m[:, j].min()),
                    "max": float(m[:, j].max()),
                }
                for j, u in enumerate(users)
            },
        }
    return summary


def report(summary: dict) -> str:
    """``report.md`` of a summary."""
    lines = [
        f"# Seed sweep: {summary['recipe']}",
        "",
        f"- Machine: {summary['machine']}; backend {summary['backend']}.",
        f"- Runs (training seeds): {', '.join(str(r['seed']) for r in summary['runs'])}.",
        f"- Evaluation: seeds {summary['eval_seeds'][0]}-{summary['eval_seeds'][1]}, "
        f"{summary['episodes_per_user']} episodes per user and run (the same for every run).",
        f"- Command: `{summary['command']}`",
        "",
        "| metric | IQM [95 % CI] | mean [95 % CI] |",
        "|---|---|---|",
    ]
    for key, agg in summary["aggregate"].items():
        iqm, mean = agg["iqm"], agg["mean"]
        lines.append(
            f"| {key} | {iqm[0]:.3f} [{iqm[1]:.3f}, {iqm[2]:.3f}] | "
            f"{mean[0]:.3f} [{mean[1]:.3f}, {mean[2]:.3f}] |"
        )
    seeds = [r["seed"] for r in summary["runs"]]
    lines += [
        "",
        "| user | "
        + " | ".join(f"seed {s}" for s in seeds)
        + " | mean (min-max) | wrong goal, mean (max) |",
        "|---|" + "---|" * len(seeds) + "---|---|",
    ]
    succ = summary["aggregate"]["success_rate"]["per_user"]
    wrong = summary["aggregate"]["wrong_goal_rate"]["per_user"]
    for u in succ:
        cells = " | ".join(f"{r['users'][u]['success_rate']:.2f}" for r in summary["runs"])
        lines.append(
            f"| {u} | {cells} | {succ[u]['mean']:.2f} ({succ[u]['min']:.2f}-{succ[u]['max']:.2f}) "
            f"| {wrong[u]['mean']:.2f} ({wrong[u]['max']:.2f}) |"
        )
    lines += ["", "| seed | budget | train wall (s) | run |", "|---|---|---|---|"]
    for r in summary["runs"]:
        lines.append(
            f"| {r['seed']} | {r.get('budget', r.get('budget_labels'))} | {r['train_wall_s']} "
            f"| `{r['run_dir']}` |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv)
    try:
        summary = sweep(args)
    except ValueError as exc:
        raise SystemExit(str(exc)) from exc
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    text = report(summary)
    (out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
