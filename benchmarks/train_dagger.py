"""DAgger: an MLP imitates the NMPC expert, which relabels the states the learner visits.

Iteration 0 is behaviour cloning on expert rollouts; each further iteration rolls out
a mixture (the expert acts with probability beta), the expert labels every visited
state, the data are aggregated and the MLP retrained (Ross et al. 2011). On
``JacoSharedAutonomy-v0`` the learner sees the candidates and the user's command, the
expert the true goal (``info["true_goal_index"]``).

    python -m benchmarks.train_dagger --env-id JacoReach-v0 --seed 0
    python -m benchmarks.train_dagger --iterations 0            # behaviour cloning only
    python -m benchmarks.train_dagger --env-id JacoSharedAutonomy-v0
    python -m benchmarks.train_dagger --backend ray --address auto   # labels on a Ray cluster

The expert labelling of every iteration can run on several processes or a Ray cluster
(``--backend``, ``--workers``, ``--address``); every backend gives the same dataset
(``policies.learning.dataset.collect``), so the same run.

Outputs under ``runs/<env>__train_dagger__<seed>__<time>/``: ``args.json``,
``progress.csv`` (one row per iteration), ``checkpoints/iter_<i>.pt``, ``policy.pt``
(+ ``policy.json``), ``dataset.npz`` (aggregated, ``policies.learning.dataset`` format) and
``results.json`` (expert vs learner: success rate, predict time per step).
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
import torch

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._args import make_run_dir, parse_args, run_name
from benchmarks._backends import cli_backend
from benchmarks._machine import machine_line
from policies.learning.dataset import Recipe
from policies.learning.imitation import (
    DAggerConfig,
    MLPPolicy,
    StatelessExpert,
    TrainConfig,
    dagger,
    evaluate,
    reveal_true_goal,
)
from policies.nmpc_expert import NMPCConfig, NMPCExpert


def stateless_nmpc(mode: str, rti_iterations: int, soft_reset: bool) -> StatelessExpert:
    """The labelling expert: an NMPC in weight mode ``mode``, restarted before every
    label with ``rti_iterations`` real-time iterations (``StatelessExpert``)."""
    nmpc = NMPCExpert(NMPCConfig(default_mode=mode, cold_start_iterations=rti_iterations))
    return StatelessExpert(nmpc, soft_reset=soft_reset)


class GoalView:
    """An expert acting on the oracle env's observation through the labelling view
    (robot state and ``desired_goal`` only, as ``reveal_true_goal`` builds it)."""

    def __init__(self, expert):
        self.expert = expert

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        view = {k: observation[k] for k in ("observation", "desired_goal")}
        return self.expert.predict(view, state, episode_start, deterministic)


@dataclass(frozen=True)
class Args:
    env_id: str = "JacoReach-v0"
    """Environment id."""
    env_kwargs: str = "{}"
    """JSON dict of keyword arguments for gym.make."""
    seed: int = 0
    """Seed of the rollouts, the weights and the minibatches."""
    expert_mode: str = "autonomous_fast"
    """NMPC weight mode of the expert."""
    expert_rti_iterations: int = 1
    """RTI iterations of the expert per label, from a reset guess (stateless expert)."""
    expert_soft_reset: bool = True
    """Soft expert reset: keep the QP solver, last command = measured qvel (see StatelessExpert)."""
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
    """Also feed tanh(goal error / scale) features: position m, quaternion (0 0: off)."""
    batch_size: int = 256
    """Minibatch size."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the MLP."""
    eval_episodes: int = 10
    """Evaluation episodes after each iteration (0: none)."""
    final_eval_episodes: int = 50
    """Evaluation episodes of the final learner and of the expert (same seeds)."""
    export: str | None = None
    """Also copy the final policy (.pt + .json) here, e.g. policies/checkpoints/dagger_reach.pt."""
    torch_threads: int = 1
    """Torch CPU threads (the machine is shared)."""
    backend: Literal["local", "ray"] = "local"
    """Where the expert labels the rollouts: local (--workers processes) or ray (one Ray
    task per episode; pip install 'jaco-env[cluster]'); the dataset is the same."""
    workers: int = 1
    """Labelling processes of the local backend, CPUs of a local Ray instance (1: in
    this process; 0: one per core)."""
    address: str | None = None
    """Ray cluster address for --backend ray (default: a local Ray instance)."""
    progress: bool = True
    """Show progress bars."""


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(Args, argv)
    backend = cli_backend(args.backend, args.workers, args.address)
    torch.set_num_threads(args.torch_threads)
    env_kwargs = json.loads(args.env_kwargs)
    name = run_name(args.env_id, Path(__file__).stem, args.seed)
    run_dir = make_run_dir(name, args)
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    env = gym.make(args.env_id, **env_kwargs)
    privileged = "desired_goal" not in env.observation_space.spaces
    expert = Recipe(
        stateless_nmpc, (args.expert_mode, args.expert_rti_iterations, args.expert_soft_reset)
    )
    config = DAggerConfig(
        initial_steps=args.initial_steps,
        iterations=args.iterations,
        steps_per_iteration=args.steps_per_iteration,
        beta0=args.beta0,
        beta_decay=args.beta_decay,
        initial_epochs=args.initial_epochs,
        epochs_per_iteration=args.epochs_per_iteration,
        eval_episodes=args.eval_episodes,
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
        "expert": (
            f"StatelessExpert(NMPCExpert(default_mode={args.expert_mode!r}, "
            f"cold_start_iterations={args.expert_rti_iterations}), "
            f"soft_reset={args.expert_soft_reset})"
        ),
        "privileged_expert": privileged,
        "run_name": name,
        "dagger": asdict(config),
    }
    meta["command"] = "python -m benchmarks.train_dagger " + " ".join(
        argv if argv else sys.argv[1:]
    )
    fine = tuple(args.fine_goal_scales) if any(args.fine_goal_scales) else None
    torch.manual_seed(args.seed)  # the initial weights (``dagger`` seeds only what it builds)
    policy = MLPPolicy.for_env(
        env, hidden_sizes=args.hidden_sizes, meta=meta, fine_goal_scales=fine
    )
    csv_path = run_dir / "progress.csv"
    t_start, c_start = time.perf_counter(), time.process_time()

    def log(it: int, pol: MLPPolicy, record: dict) -> None:
        record = {
            **record,
            "wall_s": time.perf_counter() - t_start,
            "cpu_s": time.process_time() - c_start,
        }
        new = not csv_path.exists()
        with csv_path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(record))
            if new:
                writer.writeheader()
            writer.writerow(record)
        pol.save(run_dir / "checkpoints" / f"iter_{it}.pt", sidecar=False)
        print(
            json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in record.items()})
        )

    with backend:
        policy, data, history = dagger(
            env,
            expert,
            config,
            train,
            policy=policy,
            expert_obs_fn=reveal_true_goal if privileged else None,
            seed=args.seed,
            progress=args.progress,
            on_iteration=log,
            backend=backend,
        )
    train_wall_s = time.perf_counter() - t_start
    train_cpu_s = time.process_time() - c_start
    policy.meta["samples"] = len(data)
    policy.meta["train_wall_s"] = train_wall_s
    policy.meta["train_cpu_s"] = train_cpu_s
    data.save(run_dir / "dataset.npz")

    eval_seed = 100_000 + args.seed
    learner = evaluate(env, policy, args.final_eval_episodes, seed=eval_seed)
    # The experts on the same seeds. Where the learner does not see the goal, they act
    # on the oracle env (the same episodes with the goal revealed) through the view the
    # labels came from: robot state and true goal only.
    if privileged:
        expert_env = gym.make(args.env_id, **{**env_kwargs, "reveal_goal": True})
        view = GoalView
    else:
        expert_env, view = env, lambda policy: policy
    n_eval = args.final_eval_episodes
    expert_eval = evaluate(expert_env, view(expert), n_eval, seed=eval_seed)
    # The NMPC as deployed: warm-started from its previous solution, default RTI settings.
    warm = NMPCExpert(NMPCConfig(default_mode=args.expert_mode))
    warm_eval = evaluate(expert_env, view(warm), n_eval, seed=eval_seed)
    evaluation = {
        "learner": learner,
        "expert": expert_eval,
        "expert_warm_started": warm_eval,
        "seed": eval_seed,
        "episodes": n_eval,
        # Against the expert as a user runs it (warm-started), and the stateless one.
        "success_ratio": learner["success_rate"] / max(warm_eval["success_rate"], 1e-9),
        "success_ratio_vs_stateless": learner["success_rate"]
        / max(expert_eval["success_rate"], 1e-9),
        "speedup_per_step": warm_eval["predict_ms"] / max(learner["predict_ms"], 1e-9),
    }
    if privileged:
        # The oracle NMPC of the shared-autonomy benchmark: true goal and user command.
        oracle = NMPCExpert(NMPCConfig(default_mode=args.expert_mode))
        evaluation["oracle_nmpc_with_user"] = evaluate(expert_env, oracle, n_eval, seed=eval_seed)
    policy.meta["evaluation"] = evaluation
    policy.save(run_dir / "policy.pt")
    results = {
        "run_name": name,
        "machine": machine_line(),
        "train_wall_s": train_wall_s,
        "train_cpu_s": train_cpu_s,
        "samples": len(data),
        **evaluation,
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
        f"{args.env_id}: learner success {learner['success_rate']:.2f} vs warm-started NMPC "
        f"{warm_eval['success_rate']:.2f} (ratio {results['success_ratio']:.2f}) and stateless "
        f"expert {expert_eval['success_rate']:.2f} ({n_eval} episodes); predict "
        f"{learner['predict_ms']:.3f} ms vs {warm_eval['predict_ms']:.3f} ms per step "
        f"({results['speedup_per_step']:.1f}x); training {train_wall_s:.0f} s; run {run_dir}"
    )
    return results


if __name__ == "__main__":
    main()
