"""SAC + HER (stable-baselines3), or TQC + HER (sb3-contrib), on the reach tasks:
the position reach ``JacoReachPosition-v0`` by default, the full pose ``JacoReach-v0``
with ``--env-id``.

The RL baseline of the suite, the FetchReach / PandaReach recipe (Plappert et al.
2018, "Multi-goal reinforcement learning"; rl-baselines3-zoo): ``MultiInputPolicy`` on
the Dict observation, ``HerReplayBuffer`` relabelling 4 "future" goals per transition
with the env's vectorised ``compute_reward``, gamma 0.95, tau 0.05, batch 256, one
gradient step per env step. The reward is the dense one (-distance to the target
point, m) by default: with joint-velocity actions a reach takes about 60 steps, and
the sparse reward (-1 until within 3 cm) had learnt 2 % success after 25,000 steps
where the dense one had 18 % after 15,000 (``--env-kwargs '{"reward_type":
"sparse"}'`` runs the sparse task). Success is judged the same way for both: within
3 cm at the episode's last step. Actions are rescaled to [-1, 1] (Gymnasium
``RescaleAction``); observations are left raw (joint angles up to ~6.3 rad, the rest
O(1); no ``VecNormalize``), so the saved agent acts on raw env observations without
normalisation statistics.

    taskset -c 0 python -m benchmarks.train_sac_her                  # seed 0, 100k steps
    taskset -c 0 python -m benchmarks.train_sac_her --seeds 0 1 2    # one run per seed
    taskset -c 0 python -m benchmarks.train_sac_her \
        --export policies/checkpoints/sac_her_reach_position.zip   # the shipped one
    taskset -c 0 python -m benchmarks.train_sac_her --algo TQC --env-id JacoReach-v0 \
        --total-timesteps 100000 --eval-freq 10000                 # the full pose
    taskset -c 1 python -m benchmarks.train_sac_her --safety-filter \
        --baseline runs/<the unfiltered run>                       # behind the filter

Behind the filter (``--safety-filter``) every action the agent proposes passes
:class:`policies.safety.SafetyFilterWrapper` before the env applies it, in training and
in the evaluations; the replay buffer keeps the proposals, so the agent learns what its
proposals lead to through the filter. ``eval.csv`` counts the violation steps (ground,
joint boxes, EE speed) of every evaluation and of the training so far, and the share of
evaluation steps the filter changed; ``--baseline DIR`` plots this run beside another
(``learning_curve_vs_baseline.png``).

Every ``--eval-freq`` environment steps the deterministic policy is evaluated on
held-out reset seeds (``--eval-seed`` ...; training resets only from ``--seeds``).
Outputs under ``runs/<env>__train_sac_her__<seed>__<time>/`` per seed: ``args.json``,
``progress.csv`` (SB3 logger), ``eval.csv`` (env steps, success rate, mean return,
final distance, wall time), ``learning_curve.png``, ``model.zip`` + ``model.json``
(sidecar: env, keywords, seed, budget, hyperparameters, evaluation; loadable with
``policies.learning.learned.load_policy``) and ``results.json`` (the final model through
``load_policy`` beside random actions, same held-out seeds). With several seeds,
``runs/<env>__train_sac_her__seeds_<a-b>__<time>/learning_curve.png`` shows their
mean and spread.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from gymnasium.wrappers import RescaleAction
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._args import make_run_dir, parse_args, run_name
from benchmarks._goal_eval import (
    EvalCallback,
    RandomPolicy,
    export_small,
    first_at,
    goal_sidecar,
    plot_compare,
    plot_curves,
    read_curve,
    run_seeds,
)
from benchmarks._machine import machine_line
from benchmarks._sb3 import configure_logger
from policies.learning.evaluation import evaluate
from policies.learning.learned import load_policy
from policies.learning.residual import write_sidecar


@dataclass(frozen=True)
class Args:
    env_id: str = "JacoReachPosition-v0"
    """Environment id (a goal-conditioned Dict env with compute_reward)."""
    env_kwargs: str = '{"reward_type": "dense"}'
    """JSON dict of keyword arguments for gym.make (training and evaluation)."""
    algo: str = "SAC"
    """SAC (stable-baselines3) or TQC (sb3-contrib: SAC with truncated quantile critics,
    the zoo's choice for the Panda tasks)."""
    top_quantiles_to_drop_per_net: int = 2
    """TQC only: quantiles dropped per critic (of 25)."""
    seeds: tuple[int, ...] = (0,)
    """Seeds (envs, networks, exploration); one run per seed, one after the other."""
    total_timesteps: int = 100_000
    """Environment steps per run."""
    learning_rate: float = 1e-3
    """Adam learning rate (actor, critics, entropy coefficient)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (transitions)."""
    learning_starts: int = 1_000
    """Steps of uniform random actions before the first update."""
    batch_size: int = 256
    """Minibatch size."""
    gamma: float = 0.95
    """Discount factor (0.95 for 100-step goal reaching, as in the zoo's FetchReach)."""
    tau: float = 0.05
    """Target network soft-update rate (Plappert et al. 2018: polyak 0.95)."""
    train_freq: int = 1
    """Environment steps between updates."""
    gradient_steps: int = 1
    """Gradient steps per update (the update-to-data ratio is gradient_steps / train_freq)."""
    ent_coef: str = "auto"
    """SAC entropy coefficient: a float, or auto (tuned) with auto_<initial value>."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layer widths of actor and critics."""
    n_sampled_goal: int = 4
    """HER: relabelled goals per real transition (ratio 4/5 virtual)."""
    goal_selection_strategy: str = "future"
    """HER goal selection: future, final or episode."""
    eval_freq: int = 5_000
    """Evaluate every this many environment steps (0: only at the end)."""
    eval_episodes: int = 50
    """Held-out evaluation episodes (reset seeds eval_seed, eval_seed + 1, ...)."""
    eval_seed: int = 10_000
    """First held-out reset seed (training resets come from --seeds only)."""
    export: str | None = None
    """Also write the first seed's final model, without its optimiser moments
    (inference only, < 2 MB), and its sidecar to this .zip path."""
    torch_threads: int = 1
    """Torch CPU threads (the machine is shared)."""
    safety_filter: bool = False
    """Train and evaluate behind the predictive safety filter
    (``policies.safety.SafetyFilterWrapper``, inside the action rescaling): the agent
    proposes, the filter's action is what the env applies. The saved model is the
    agent alone: load it behind ``SafetyFilter`` to act as it trained."""
    intervention_penalty: float = 0.0
    """With --safety-filter: reward subtracted per rad/s of the filter's change."""
    baseline: str | None = None
    """A run directory (or its eval.csv) to plot beside this run's curve:
    ``learning_curve_vs_baseline.png`` (success, evaluation and training violations)."""


def make_env(
    env_id: str, env_kwargs: dict[str, Any], safety_filter: bool = False, penalty: float = 0.0
) -> gym.Env:
    """The training env: actions rescaled to [-1, 1] (behind the safety filter with
    ``safety_filter``), episode returns and ``is_success`` logged by ``Monitor``; the
    observation stays the raw Dict."""
    return Monitor(
        RescaleAction(base_env(env_id, env_kwargs, safety_filter, penalty), -1.0, 1.0),
        info_keywords=("is_success",),
    )


def base_env(
    env_id: str, env_kwargs: dict[str, Any], safety_filter: bool = False, penalty: float = 0.0
) -> gym.Env:
    """``gym.make(env_id)``, behind ``SafetyFilterWrapper`` with ``safety_filter``."""
    env = gym.make(env_id, **env_kwargs)
    if safety_filter:
        from policies.safety import SafetyFilterWrapper

        env = SafetyFilterWrapper(env, intervention_penalty=penalty)
    return env


def sidecar(env: gym.Env, args: Args, env_kwargs: dict[str, Any], seed: int) -> dict[str, Any]:
    """What ``load_policy`` needs, and the run's provenance (:func:`goal_sidecar`)."""
    hyper = {
        k: v
        for k, v in asdict(args).items()
        if k
        not in ("seeds", "export", "env_id", "env_kwargs", "total_timesteps", "algo", "baseline")
    }
    return goal_sidecar(
        env,
        args.algo,
        args.env_id,
        env_kwargs,
        seed,
        hyper,
        args.total_timesteps,
        replay_buffer="HerReplayBuffer",
    )


def train_one(args: Args, seed: int) -> dict[str, Any]:
    """One run: train, evaluate along the way and at the end, save; returns results."""
    env_kwargs = json.loads(args.env_kwargs)
    run_dir = make_run_dir(run_name(args.env_id, Path(__file__).stem, seed), args)
    filt, pen = args.safety_filter, args.intervention_penalty
    if pen and not filt:
        raise ValueError("--intervention-penalty needs --safety-filter")
    envs = DummyVecEnv([lambda: make_env(args.env_id, env_kwargs, filt, pen)])
    envs.seed(seed)
    eval_env = RescaleAction(base_env(args.env_id, env_kwargs, filt), -1.0, 1.0)
    ent = args.ent_coef if args.ent_coef.startswith("auto") else float(args.ent_coef)
    algo, extra = SAC, {}
    if args.algo == "TQC":
        from sb3_contrib import TQC

        algo = TQC
        extra = {"top_quantiles_to_drop_per_net": args.top_quantiles_to_drop_per_net}
    elif args.algo != "SAC":
        raise ValueError(f"--algo must be SAC or TQC, got {args.algo!r}")
    model = algo(
        "MultiInputPolicy",
        envs,
        learning_rate=args.learning_rate,
        buffer_size=min(args.buffer_size, args.total_timesteps),
        learning_starts=args.learning_starts,
        batch_size=args.batch_size,
        tau=args.tau,
        gamma=args.gamma,
        train_freq=args.train_freq,
        gradient_steps=args.gradient_steps,
        ent_coef=ent,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={
            "n_sampled_goal": args.n_sampled_goal,
            "goal_selection_strategy": args.goal_selection_strategy,
        },
        policy_kwargs={"net_arch": list(args.net_arch)},
        seed=seed,
        device="cpu",
        **extra,
    )
    configure_logger(model, run_dir)
    callback = EvalCallback(
        eval_env, run_dir / "eval.csv", args.eval_freq, args.eval_episodes, args.eval_seed
    )
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=args.total_timesteps, callback=callback, log_interval=10)
    callback.finish()
    model.logger.dump(model.num_timesteps)  # the last updates (fewer than log_interval)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    train_wall = wall - callback.eval_s
    envs.close()
    behind = " behind the safety filter" if filt else ""
    plot_curves(
        [run_dir / "eval.csv"],
        run_dir / "learning_curve.png",
        f"{args.algo} + HER{behind}, {run_dir.name}",
    )
    if args.baseline:
        base_csv = Path(args.baseline)
        base_csv = base_csv / "eval.csv" if base_csv.is_dir() else base_csv
        plot_compare(
            {f"{args.algo} + HER{behind}": run_dir / "eval.csv", base_csv.parent.name: base_csv},
            run_dir / "learning_curve_vs_baseline.png",
            f"{args.algo} + HER on {args.env_id}, seed {seed}",
        )

    spec = sidecar(eval_env, args, env_kwargs, seed)
    spec.update(train_wall_s=wall, train_cpu_s=cpu, total_timesteps=int(model.num_timesteps))
    path = run_dir / "model.zip"
    model.save(str(path))
    write_sidecar(path, spec)
    # The saved file, through the loader, on raw env observations (behind the filter
    # when it trained behind it), beside random actions.
    raw = gym.make(args.env_id, **env_kwargs)
    loaded = load_policy(path)
    if filt:
        from policies.safety import SafetyFilter

        loaded = SafetyFilter(loaded, control_dt_s=raw.unwrapped.dt)
    agent = evaluate(raw, loaded, args.eval_episodes, seed=args.eval_seed)
    random = evaluate(raw, RandomPolicy(raw.action_space), args.eval_episodes, seed=args.eval_seed)
    final = read_curve(run_dir / "eval.csv")
    evaluation = {
        "held_out_seeds": [args.eval_seed, args.eval_seed + args.eval_episodes - 1],
        "success_rate": agent["success_rate"],
        "final_position_error_m": agent["final_position_error_m"],
        "mean_return": float(final["mean_return"][-1]),
        "safety_filter": filt,
        "violation_steps": int(final["violation_steps"][-1]),
        "train_violation_steps": int(final["train_violation_steps"][-1]),
        "random_success_rate": random["success_rate"],
        "random_final_position_error_m": random["final_position_error_m"],
    }
    spec["evaluation"] = evaluation
    write_sidecar(path, spec)
    results = {
        "run_name": run_dir.name,
        "machine": machine_line(),
        "seed": seed,
        "total_timesteps": int(model.num_timesteps),
        "wall_s": wall,
        "train_wall_s_without_evals": train_wall,
        "cpu_s": cpu,
        "steps_per_s": model.num_timesteps / wall,
        "train_steps_per_s": model.num_timesteps / train_wall,
        "evaluation": evaluation,
        "agent": agent,
        "random_baseline": random,
        "first_step_at_0.9": first_at(final, 0.9),
    }
    (run_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    if args.export and seed == args.seeds[0]:
        results["exported"] = str(export_small(model, spec, Path(args.export)))
    print(
        f"{run_dir.name}: {results['total_timesteps']} steps in {wall:.0f} s "
        f"({results['steps_per_s']:.0f} steps/s, {train_wall:.0f} s without the evaluations); "
        f"held-out success {agent['success_rate']:.2f} (random {random['success_rate']:.2f}), "
        f"final error {agent['final_position_error_m'] * 100:.1f} cm",
        flush=True,
    )
    results["run_dir"] = str(run_dir)
    return results


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(Args, argv)
    torch.set_num_threads(args.torch_threads)
    return run_seeds(train_one, args, Path(__file__).stem, f"{args.algo} + HER")


if __name__ == "__main__":
    main()
