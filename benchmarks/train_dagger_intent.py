"""DAgger with intent: the shared-autonomy learner sees the goal predictor's belief.

On ``JacoSharedAutonomy-v0`` (hidden goal) the NMPC expert labels every visited state
with the true goal (``info["true_goal_index"]``; ``--expert nmpc``, the default), and
the learner sees the robot state, the candidates, the user's command and, through
``policies.learning.intent_obs.IntentObservation``, the belief of the arbitration's goal
predictor with the errors to the most likely goal and the belief-weighted ones. The
saved learner (``policies.learning.intent_obs.IntentPolicy`` through
``policies.learning.learned.load_policy``) runs the predictor itself on raw env observations.

    python -m benchmarks.train_dagger_intent                       # goal_directed user
    python -m benchmarks.train_dagger_intent --env-kwargs '{"user": "laggy+noisy"}'
    python -m benchmarks.train_dagger_intent --train-users goal_directed laggy+noisy
    python -m benchmarks.train_dagger_intent --export policies/checkpoints/dagger_assist.pt
    python -m benchmarks.train_dagger_intent --expert hindsight --rationality-per-s 8 \
        --train-users goal_directed laggy+noisy      # labels the user can correct

With ``--expert hindsight`` the hindsight arbitration labels the learner's own
observations (no goal revealed); over every user of ``USER_MODELS`` (320k labels, 17 min
of one core) it reached 0.82-0.98 success, laggy+noisy 0.82 (README, DAgger with intent).

With ``--train-users`` each training episode draws its user from its reset seed
(:class:`UserMix`). After each iteration the learner (through the loader's path, on
raw observations) is evaluated for every training user on ``--curve-episodes``
held-out seeds from ``--curve-seed``; at the end on
``--final-episodes`` held-out seeds from ``--eval-seed`` for every ``--eval-users``
user, beside NMPC teleoperation on the same seeds. Training resets come from
``policies.learning.dataset.episode_seeds`` (SeedSequence draws), never these seeds.

Outputs under ``runs/<env>__train_dagger_intent__<seed>__<time>/``: ``args.json``,
``progress.csv`` (one row per iteration: labels, loss, held-out success and wrong-goal
rate, wall and CPU time), ``learning_curve.png``, ``checkpoints/iter_<i>.pt``,
``policy.pt`` (+ ``policy.json``) and ``results.json``.
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._args import make_run_dir, parse_args, run_name
from benchmarks._machine import machine_line
from benchmarks.train_dagger import stateless_nmpc
from policies.blending import NMPCTeleopPolicy
from policies.learning.dataset import Recipe, reveal_true_goal
from policies.learning.imitation import DAggerConfig, MLPPolicy, TrainConfig, dagger, evaluate
from policies.learning.intent_obs import BeliefFeatures, IntentObservation, IntentPolicy
from policies.registry import nmpc_expert


@dataclass(frozen=True)
class Args:
    env_id: str = "JacoSharedAutonomy-v0"
    """Environment id (a hidden-goal env with candidate_goals and user_command)."""
    env_kwargs: str = "{}"
    """JSON dict of keyword arguments for gym.make (e.g. {"user": "laggy+noisy"})."""
    train_users: tuple[str, ...] = ()
    """Users of the training episodes, one per episode from its reset seed (default:
    the user of --env-kwargs)."""
    seed: int = 0
    """Seed of the rollouts, the weights and the minibatches."""
    expert: Literal["nmpc", "hindsight"] = "nmpc"
    """Who labels: ``nmpc``, the NMPC toward the true goal (privileged: it sees the goal
    the learner must infer), or ``hindsight``, the reaching benchmark's hindsight
    arbitration (user twist + belief-weighted twist; it sees what the learner sees, so
    its labels are ones the user can correct)."""
    expert_mode: str = "autonomous_fast"
    """NMPC weight mode of the ``nmpc`` expert."""
    expert_rti_iterations: int = 1
    """RTI iterations of the expert per label, from a reset guess (stateless expert)."""
    initial_steps: int = 20_000
    """Expert-driven steps of the behaviour-cloning iteration."""
    iterations: int = 6
    """DAgger iterations after behaviour cloning (0: behaviour cloning only)."""
    steps_per_iteration: int = 10_000
    """Environment steps rolled out and relabelled per DAgger iteration."""
    beta0: float = 0.5
    """Probability that the expert acts in the first DAgger iteration."""
    beta_decay: float = 0.5
    """Factor applied to beta at each further iteration."""
    initial_epochs: int = 30
    """Training epochs on the behaviour-cloning data."""
    epochs_per_iteration: int = 10
    """Training epochs on the aggregated data after each DAgger iteration."""
    final_epochs: int = 20
    """Extra training epochs on the final aggregated data."""
    action_noise: float = 0.05
    """DART noise on executed actions during collection (fraction of the action half range)."""
    lr_final_fraction: float = 0.1
    """Cosine decay of the learning rate within each training call to this fraction."""
    fine_goal_scales: tuple[float, ...] = (0.02, 0.05)
    """Squashing scales tanh(error / scale) of the fine goal features: position m,
    quaternion (candidates and most likely goal)."""
    batch_size: int = 256
    """Minibatch size."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the MLP."""
    rationality_per_s: float | None = None
    """Goal predictor's beta (1/s; default: the predictor's default)."""
    curve_episodes: int = 20
    """Held-out evaluation episodes after each iteration (the learning curve; 0: none)."""
    curve_seed: int = 20_000
    """First reset seed of the learning-curve evaluations."""
    final_episodes: int = 50
    """Held-out evaluation episodes of the final learner and of teleoperation per user."""
    eval_seed: int = 10_000
    """First reset seed of the final evaluation."""
    eval_users: tuple[str, ...] = ("goal_directed", "laggy+noisy")
    """Users of the final evaluation (the training user's env keywords otherwise)."""
    teleop_baseline: bool = True
    """Also evaluate NMPC teleoperation (no assistance) on the final seeds."""
    export: str | None = None
    """Also copy the final policy (.pt + .json) here, e.g. policies/checkpoints/dagger_assist.pt."""
    torch_threads: int = 1
    """Torch CPU threads (the machine is shared)."""
    progress: bool = True
    """Show progress bars."""


def hindsight_expert(control_dt_s: float):
    """The hindsight arbitration of the reaching benchmark (``policies.registry``), a
    stateful expert on the learner's own (hidden-goal) observations."""
    from policies.registry import POLICIES

    return POLICIES["hindsight"].make(control_dt_s)


def teleop(control_dt_s: float) -> NMPCTeleopPolicy:
    """NMPC teleoperation (the user's twist tracked, no assistance), as the reaching
    benchmark's ``teleop``: the baseline."""
    return NMPCTeleopPolicy(nmpc_expert(control_dt_s))


class UserMix(gym.Env):
    """One env per user; each ``reset(seed=s)`` runs the user ``s mod len(users)`` (the
    training resets' seeds are SeedSequence draws, so the users come in a seeded
    random order), and ``step`` goes to that env."""

    def __init__(self, env_id: str, env_kwargs: dict, users: tuple[str, ...]):
        self.users = tuple(users)
        self.envs = [gym.make(env_id, **{**env_kwargs, "user": u}) for u in self.users]
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self._active = self.envs[0]

    def reset(self, *, seed=None, options=None):
        k = 0 if seed is None else int(seed) % len(self.envs)
        self._active = self.envs[k]
        return self._active.reset(seed=seed, options=options)

    def step(self, action):
        return self._active.step(action)

    @property
    def unwrapped(self):
        return self._active.unwrapped


def plot_curve(csv_path: Path, png: Path, title: str) -> Path | None:
    """Held-out success and wrong-goal rate vs labels from ``progress.csv``."""
    with csv_path.open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("success_rate", "") != ""]
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = np.array([float(r["samples"]) for r in rows])
    users = [k[: -len("__success_rate")] for k in rows[0] if k.endswith("__success_rate")]
    series = [(u, f"{u}__success_rate", f"{u}__wrong_goal_rate") for u in users] or [
        ("", "success_rate", "wrong_goal_rate")
    ]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for i, (user, ok, wrong) in enumerate(series):
        tag = f", {user}" if user else ""
        ax.plot(labels, [float(r[ok]) for r in rows], "o-", color=f"C{i}", label="success" + tag)
        ax.plot(
            labels,
            [float(r[wrong]) for r in rows],
            "s--",
            color=f"C{i}",
            alpha=0.7,
            label="wrong goal" + tag,
        )
    ax.axhline(0.9, color="grey", lw=0.8, ls=":", label="goal: 0.90 success")
    ax.axhline(0.05, color="grey", lw=0.8, ls="-.", label="limit: 0.05 wrong goal")
    ax.set_xlabel("expert labels (aggregated dataset)")
    ax.set_ylabel(f"rate on {rows[0]['episodes']} held-out episodes")
    ax.set_ylim(-0.03, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(Args, argv)
    torch.set_num_threads(args.torch_threads)
    env_kwargs = json.loads(args.env_kwargs)
    name = run_name(args.env_id, Path(__file__).stem, args.seed)
    run_dir = make_run_dir(name, args)
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    raw_env = gym.make(args.env_id, **env_kwargs)
    train_users = args.train_users or (env_kwargs.get("user", "goal_directed"),)
    if "desired_goal" in raw_env.observation_space.spaces:
        raise SystemExit(f"{args.env_id} reveals the goal: DAgger with intent is for hidden goals")
    predictor = None
    if args.rationality_per_s is not None:
        from policies.assist.intent import PredictorConfig

        predictor = PredictorConfig(rationality_per_s=args.rationality_per_s)
    features = BeliefFeatures(predictor, dt_s=raw_env.unwrapped.control_dt, seed=0)
    if args.train_users:
        env = IntentObservation(UserMix(args.env_id, env_kwargs, train_users), features)
    else:
        env = IntentObservation(raw_env, features)
    curve_envs = {u: gym.make(args.env_id, **{**env_kwargs, "user": u}) for u in train_users}
    if args.expert == "hindsight":
        expert = Recipe(hindsight_expert, (float(raw_env.unwrapped.control_dt),))
        expert_name, expert_obs_fn = "hindsight arbitration (policies.registry), hidden goal", None
    else:
        expert = Recipe(stateless_nmpc, (args.expert_mode, args.expert_rti_iterations, True))
        expert_name = (
            f"StatelessExpert(NMPCExpert(default_mode={args.expert_mode!r}, "
            f"cold_start_iterations={args.expert_rti_iterations}), soft_reset=True), true goal"
        )
        expert_obs_fn = reveal_true_goal
    config = DAggerConfig(
        initial_steps=args.initial_steps,
        iterations=args.iterations,
        steps_per_iteration=args.steps_per_iteration,
        beta0=args.beta0,
        beta_decay=args.beta_decay,
        initial_epochs=args.initial_epochs,
        epochs_per_iteration=args.epochs_per_iteration,
        eval_episodes=0,
        action_noise=args.action_noise,
        final_epochs=args.final_epochs,
    )
    train = TrainConfig(
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        lr_final_fraction=args.lr_final_fraction,
        seed=args.seed,
    )
    meta = {
        "env_id": args.env_id,
        "env_kwargs": env_kwargs,
        "algorithm": "BC" if args.iterations == 0 else "DAgger",
        "expert": expert_name,
        "privileged_expert": args.expert == "nmpc",
        "intent": features.meta(),
        "train_users": list(train_users),
        "seed": args.seed,
        "run_name": name,
        "dagger": asdict(config),
        "budget_labels": args.initial_steps + args.iterations * args.steps_per_iteration,
        "command": "python -m benchmarks.train_dagger_intent "
        + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    fine = tuple(args.fine_goal_scales) if any(args.fine_goal_scales) else None
    torch.manual_seed(args.seed)
    policy = MLPPolicy.for_env(
        env, hidden_sizes=args.hidden_sizes, meta=meta, fine_goal_scales=fine
    )
    csv_path = run_dir / "progress.csv"
    t_start, c_start = time.perf_counter(), time.process_time()
    eval_s = 0.0

    def log(it: int, pol: MLPPolicy, record: dict) -> None:
        nonlocal eval_s
        record = {**record, "wall_s": time.perf_counter() - t_start - eval_s}
        record["cpu_s"] = time.process_time() - c_start
        if args.curve_episodes:
            t0 = time.perf_counter()
            n = args.curve_episodes
            curves = {
                u: evaluate(e, IntentPolicy(pol), n, args.curve_seed) for u, e in curve_envs.items()
            }
            eval_s += time.perf_counter() - t0
            record["episodes"] = n
            for key in ("success_rate", "wrong_goal_rate"):  # mean over the users
                record[key] = float(np.mean([c[key] for c in curves.values()]))
            for u, c in curves.items():
                record[f"{u}__success_rate"] = c["success_rate"]
                record[f"{u}__wrong_goal_rate"] = c["wrong_goal_rate"]
                record[f"{u}__mean_steps"] = c["steps"] / n
        new = not csv_path.exists()
        with csv_path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(record))
            if new:
                writer.writeheader()
            writer.writerow(record)
        pol.save(run_dir / "checkpoints" / f"iter_{it}.pt", sidecar=False)
        print(
            json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in record.items()}),
            flush=True,
        )

    policy, data, history = dagger(
        env,
        expert,
        config,
        train,
        policy=policy,
        expert_obs_fn=expert_obs_fn,
        seed=args.seed,
        progress=args.progress,
        on_iteration=log,
    )
    train_wall_s = time.perf_counter() - t_start - eval_s
    train_cpu_s = time.process_time() - c_start
    labels_per_s = len(data) / train_wall_s
    user = " / ".join(train_users)
    plot_curve(
        csv_path,
        run_dir / "learning_curve.png",
        f"DAgger with intent, {args.env_id}, trained with {user}, seed {args.seed}\n"
        f"held-out seeds {args.curve_seed}-{args.curve_seed + args.curve_episodes - 1}",
    )

    # The final learner through the loader's path (raw observations), per user, beside
    # teleoperation on the same seeds.
    deployed = IntentPolicy(policy)
    evaluation: dict = {
        "held_out_seeds": [args.eval_seed, args.eval_seed + args.final_episodes - 1],
        "episodes": args.final_episodes,
        "users": {},
    }
    for eval_user in args.eval_users:
        kwargs = {**env_kwargs, "user": eval_user}
        user_env = gym.make(args.env_id, **kwargs)
        row = {"learner": evaluate(user_env, deployed, args.final_episodes, args.eval_seed)}
        if args.teleop_baseline:
            base = teleop(user_env.unwrapped.control_dt)
            row["teleop"] = evaluate(user_env, base, args.final_episodes, args.eval_seed)
        evaluation["users"][eval_user] = row
        print(
            f"{eval_user}: learner success {row['learner']['success_rate']:.2f}, wrong goal "
            f"{row['learner']['wrong_goal_rate']:.2f}, steps/episode "
            f"{row['learner']['steps'] / args.final_episodes:.0f}"
            + (
                f"; teleop {row['teleop']['success_rate']:.2f} / "
                f"{row['teleop']['wrong_goal_rate']:.2f}, steps/episode "
                f"{row['teleop']['steps'] / args.final_episodes:.0f}"
                if "teleop" in row
                else ""
            ),
            flush=True,
        )
    policy.meta.update(
        samples=len(data),
        train_wall_s=train_wall_s,
        train_cpu_s=train_cpu_s,
        labels_per_s=labels_per_s,
        evaluation=evaluation,
    )
    policy.save(run_dir / "policy.pt")
    results = {
        "run_name": name,
        "machine": machine_line(),
        "train_wall_s": train_wall_s,
        "train_cpu_s": train_cpu_s,
        "curve_eval_s": eval_s,
        "samples": len(data),
        "labels_per_s": labels_per_s,
        "evaluation": evaluation,
        "history": history,
    }
    (run_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    if args.export:
        target = Path(args.export)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(run_dir / "policy.pt", target)
        shutil.copy(run_dir / "policy.json", target.with_suffix(".json"))
    print(f"Machine: {results['machine']}")
    print(
        f"{args.env_id} ({user}): {len(data)} labels in {train_wall_s:.0f} s "
        f"({labels_per_s:.0f} labels/s, {train_cpu_s:.0f} s CPU, without {eval_s:.0f} s of "
        f"curve evaluations); run {run_dir}",
        flush=True,
    )
    results["run_dir"] = str(run_dir)
    return results


if __name__ == "__main__":
    main()
