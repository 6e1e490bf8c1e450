"""DAgger of a learned assistance in twist space (:mod:`policies.learning.assist_net`).

The learner is an MLP that outputs the twist the robot adds to the user's; the NMPC
tracks the sum with every constraint. The hindsight rule of the reaching benchmark
labels the states the mixture visits (its clipped reference minus the user's twist:
labels the user can correct, no goal revealed). Training episodes draw their user from
``--users`` in turn (every model of ``USER_MODELS`` by default) and their reset seeds
from ``SeedSequence(seed + 1000 * iteration)`` (:func:`episode_seeds`), never the
validation seeds; the rollouts run in ``--workers`` processes.

    python -m benchmarks.train_assist_net                       # every user, ~12 min on 2 cores
    python -m benchmarks.train_assist_net --export policies/checkpoints/assist_net.pt

After the last iteration the learner and, with ``--eval-expert``, the hindsight rule are
evaluated on ``--val-episodes`` validation seeds from ``--val-seed`` per user (the
report's seeds are the reaching benchmark's: ``python -m benchmarks.reaching --policy
assist_net --seed S``). Outputs under ``runs/JacoSharedAutonomy-v0__train_assist_net__
<seed>__<time>/``: ``args.json``, ``progress.csv`` (one row per iteration),
``validation.json`` and ``policy.pt`` + ``policy.json`` (the sidecar: seeds, budget,
validation figures).
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from benchmarks._args import RUNS_DIR, make_run_dir, parse_args, run_name
from benchmarks._machine import machine_line
from jaco_env.users import USER_MODELS
from policies.learning.dataset import episode_seeds
from policies.trace import VIOLATIONS

ENV_ID = "JacoSharedAutonomy-v0"


@dataclass(frozen=True)
class Args:
    users: tuple[str, ...] = USER_MODELS
    """Users of the training episodes, in turn (and of the validation)."""
    seed: int = 0
    """Seed of the rollouts (SeedSequence entropy), the weights and the minibatches."""
    initial_steps: int = 40_000
    """Labels of the behaviour-cloning iteration (the expert acts)."""
    iterations: int = 4
    """DAgger iterations after behaviour cloning."""
    steps_per_iteration: int = 25_000
    """Labels rolled out per DAgger iteration."""
    beta0: float = 0.5
    """Probability that the expert acts at the first DAgger iteration."""
    beta_decay: float = 0.5
    """Factor of beta per further iteration."""
    noise: float = 0.1
    """DART noise on the executed reference (fraction of the stick's full scale)."""
    initial_epochs: int = 40
    """Epochs on the behaviour-cloning data."""
    epochs_per_iteration: int = 15
    """Epochs on the aggregated data after each DAgger iteration."""
    final_epochs: int = 30
    """Extra epochs after the last iteration."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden widths of the MLP."""
    n_goals: int = 3
    """Candidates the network sees (the likeliest)."""
    rationality_per_s: float = 8.0
    """Goal predictor's beta (1/s): the hindsight rule's in the registry."""
    max_steps: int = 400
    """Step limit of an episode (the reaching benchmark's)."""
    val_seed: int = 160_000
    """First reset seed of the validation after training."""
    val_episodes: int = 30
    """Validation episodes per user (0: none)."""
    eval_expert: bool = False
    """Also validate the hindsight rule on the same seeds."""
    workers: int = 2
    """Rollout processes."""
    export: str | None = None
    """Also copy the policy (.pt + .json) here."""
    torch_threads: int = 1
    """Torch CPU threads of the training."""


# -- rollouts (in worker processes) -------------------------------------------------
_ENVS: dict[str, object] = {}


def _env(user: str, max_steps: int):
    import gymnasium as gym

    import jaco_env  # noqa: F401  (registers the ids)

    key = f"{user}/{max_steps}"
    if key not in _ENVS:
        _ENVS[key] = gym.make(ENV_ID, user=user, max_episode_steps=max_steps)
    return _ENVS[key]


def run_episodes(task: dict) -> dict:
    """Roll out ``task["episodes"]`` (indices) with the labelling rule (``mode``
    ``"label"``) or the learner alone (``"learner"``) or the expert alone
    (``"expert"``); returns the features and labels, or per-episode outcomes."""
    from policies.assist.arbitration import HindsightAssist
    from policies.blending import GoalPredictor, PredictorConfig, SharedAutonomyPolicy
    from policies.learning.assist_net import AssistNet, LabellingAssist, LearnedAssist
    from policies.nmpc import nmpc_expert

    torch.set_num_threads(1)
    net = None if task["net"] is None else AssistNet.from_state(task["net"])
    feats, labels, outcomes = [], [], []
    for ep, job in enumerate(task["episodes"]):
        if task["mode"] == "label":  # an episode index of the collection
            user = task["users"][job % len(task["users"])]
            reset_seed, rng = episode_seeds(task["entropy"], job)
        else:  # (user, reset seed)
            (user, reset_seed), rng = job, np.random.default_rng(ep)
        env = _env(user, task["max_steps"])
        dt = env.unwrapped.control_dt
        learner = None if net is None else LearnedAssist(net)
        if task["mode"] == "label":
            rule = LabellingAssist(
                HindsightAssist(), learner, task["beta"], rng, task["n_goals"], task["noise"]
            )
        else:
            rule = learner if task["mode"] == "learner" else HindsightAssist()
        predictor = GoalPredictor(PredictorConfig(rationality_per_s=task["rationality_per_s"]))
        policy = SharedAutonomyPolicy(nmpc_expert(dt), rule, predictor, dt_s=dt)
        obs, info = env.reset(seed=reset_seed)
        policy.reset()
        steps, violations, done = 0, 0, False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            violations += int(any(bool(info.get(k, False)) for k in VIOLATIONS))
            done = terminated or truncated
        if task["mode"] == "label":
            feats += rule.features
            labels += rule.labels
        outcomes.append(
            {
                "episode": job if task["mode"] == "label" else ep,
                "user": user,
                "seed": reset_seed,
                "success": bool(info.get("is_success", False)),
                "wrong_goal": bool(info.get("is_wrong_goal", False)),
                "steps": steps,
                "violation_steps": violations,
            }
        )
    out = {"outcomes": outcomes}
    if task["mode"] == "label":
        out["features"] = np.asarray(feats)
        out["labels"] = np.asarray(labels)
    return out


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))


def collect(pool, args: Args, net_state, it: int, target: int, beta: float):
    """Label episodes of iteration ``it`` until ``target`` labels (chunks of 4 episodes
    across the pool): features, labels, episode count."""
    base = dict(
        net=net_state,
        entropy=args.seed + 1000 * it,
        users=args.users,
        beta=beta,
        noise=args.noise,
        n_goals=args.n_goals,
        rationality_per_s=args.rationality_per_s,
        max_steps=args.max_steps,
        mode="label",
    )
    feats, labels, n_labels, next_ep, pending = [], [], 0, 0, []
    while n_labels < target or pending:
        while n_labels < target and len(pending) < args.workers:
            eps = list(range(next_ep, next_ep + 4))
            next_ep += 4
            pending.append(pool.submit(run_episodes, {**base, "episodes": eps}))
        done = pending.pop(0).result()
        feats.append(done["features"])
        labels.append(done["labels"])
        n_labels += len(done["labels"])
    return np.concatenate(feats), np.concatenate(labels), next_ep


def validate(pool, args: Args, net_state, mode: str) -> dict:
    """Success, wrong-goal rate and violation steps per user on the validation seeds
    (episode i of user k: seed ``val_seed + i``, the same seeds for every user)."""
    users = args.users
    tasks = []
    for user in users:
        jobs = [(user, args.val_seed + i) for i in range(args.val_episodes)]
        for start in range(0, len(jobs), 5):
            tasks.append(
                dict(
                    net=net_state,
                    users=users,
                    episodes=jobs[start : start + 5],
                    rationality_per_s=args.rationality_per_s,
                    max_steps=args.max_steps,
                    n_goals=args.n_goals,
                    mode=mode,
                )
            )
    rows = [o for r in pool.map(run_episodes, tasks) for o in r["outcomes"]]
    out = {}
    for user in users:
        mine = [r for r in rows if r["user"] == user]
        out[user] = {
            "episodes": len(mine),
            "success_rate": float(np.mean([r["success"] for r in mine])),
            "wrong_goal_rate": float(np.mean([r["wrong_goal"] for r in mine])),
            "violation_steps_per_episode": float(np.mean([r["violation_steps"] for r in mine])),
            "steps": int(sum(r["steps"] for r in mine)),
        }
    return out


def _val_seeds(args: Args) -> dict:
    return {"first": args.val_seed, "episodes_per_user": args.val_episodes}


def command(args: Args) -> str:
    """The command line that trains with ``args`` (the arguments off their defaults)."""
    parts = ["python -m benchmarks.train_assist_net"]
    for f in fields(Args):
        value, default = getattr(args, f.name), f.default
        if value == default:
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, tuple):
            parts.append(" ".join([flag, *map(str, value)]))
        else:
            parts.append(f"{flag} {value}")
    return " ".join(parts)


def check_users(users) -> None:
    """Refuse user names that are neither in ``USER_MODELS`` nor a ``+``-join.

    Raises:
        ValueError: naming the unknown users and the known ones.
    """
    bad = [u for u in users if u not in USER_MODELS and "+" not in u]
    if bad:
        raise ValueError(f"unknown user model(s) {bad}; known: {', '.join(USER_MODELS)}")


def train(args: Args, root: Path = RUNS_DIR) -> Path:
    """DAgger with ``args``, the validation and the checkpoint with its sidecar, in a
    new run directory under ``root``; returns that directory."""
    from policies.learning.assist_net import AssistNet

    check_users(args.users)
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    run_dir = make_run_dir(run_name(ENV_ID, "train_assist_net", args.seed), args, root)
    print(f"run directory: {run_dir}\nmachine: {machine_line()}", flush=True)
    net = AssistNet(args.n_goals, args.hidden_sizes)
    t0, cpu0 = time.perf_counter(), time.process_time()
    rows, feats, labels = [], None, None
    with _pool(args.workers) as pool:
        for it in range(args.iterations + 1):
            beta = 1.0 if it == 0 else args.beta0 * args.beta_decay ** (it - 1)
            state = None if it == 0 else net.state()
            target = args.initial_steps if it == 0 else args.steps_per_iteration
            tc = time.perf_counter()
            f, y, episodes = collect(pool, args, state, it, target, beta)
            collect_s = time.perf_counter() - tc
            feats = f if feats is None else np.concatenate([feats, f])
            labels = y if labels is None else np.concatenate([labels, y])
            if it == 0:
                net.fit_normaliser(feats)
            epochs = args.initial_epochs if it == 0 else args.epochs_per_iteration
            epochs += args.final_epochs if it == args.iterations else 0
            tt = time.perf_counter()
            losses = net.fit(feats, labels, epochs, seed=args.seed + it)
            row = {
                "iteration": it,
                "beta": beta,
                "episodes": episodes,
                "samples": len(labels),
                "loss": losses[-1],
                "collect_s": round(collect_s, 1),
                "train_s": round(time.perf_counter() - tt, 1),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
        train_wall = time.perf_counter() - t0
        val = {"seeds": _val_seeds(args)}
        if args.val_episodes:
            val["learner"] = validate(pool, args, net.state(), "learner")
            if args.eval_expert:
                val["hindsight"] = validate(pool, args, None, "expert")
    with (run_dir / "progress.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (run_dir / "validation.json").write_text(json.dumps(val, indent=2) + "\n")
    net.meta = {
        "env_id": ENV_ID,
        "algorithm": "DAgger (twist-space assistance, labels of the hindsight rule)",
        "expert": "policies.registry hindsight (HindsightAssist defaults, beta 8/s)",
        "privileged_expert": False,
        "control_dt_s": 0.05,
        "rationality_per_s": args.rationality_per_s,
        "train_users": list(args.users),
        "seed": args.seed,
        "training_seeds": "SeedSequence(seed + 1000 * iteration) draws (episode_seeds)",
        "budget_labels": len(labels),
        "train_wall_s": round(train_wall, 1),
        "train_process_cpu_s": round(time.process_time() - cpu0, 1),
        "workers": args.workers,
        "machine": machine_line(),
        "command": command(args),
        "dagger": {k: v for k, v in asdict(args).items() if k not in ("export", "users")},
        "validation": val,
    }
    path = net.save(run_dir / "policy.pt")
    if args.export:
        dest = Path(args.export)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, dest)
        shutil.copyfile(path.with_suffix(".json"), dest.with_suffix(".json"))
    for who in ("learner", "hindsight"):
        for user, r in val.get(who, {}).items():
            print(
                f"{who:9s} {user:15s} success {r['success_rate']:.2f}  wrong "
                f"{r['wrong_goal_rate']:.2f}  violation steps/ep "
                f"{r['violation_steps_per_episode']:.2f}"
            )
    print(f"trained in {train_wall:.0f} s on {args.workers} workers; {path}")
    return run_dir


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv)
    try:
        train(args)
    except ValueError as exc:
        raise SystemExit(str(exc)) from exc
    return 0


if __name__ == "__main__":
    sys.exit(main())
