"""PPO (stable-baselines3) with vectorised envs on the position reach ``JacoReachPosition-v0``.

The on-policy baseline beside ``train_sac_her.py``, on the same task, held-out seeds and
curve format: ``MultiInputPolicy`` on the Dict observation, ``--num-envs`` copies of the
env stepped in ``SubprocVecEnv`` workers (``--no-subprocess``: ``DummyVecEnv``), actions
rescaled to [-1, 1] (``RescaleAction``), the dense reward (-distance, m), no
``VecNormalize`` (the saved agent acts on raw env observations). The default rollout is
8 envs x 250 steps = 2,000 transitions (20 episodes of 100 steps), then 10 epochs of
minibatches of 500.

    taskset -c 1 python -m benchmarks.train_ppo_reach                 # seed 0, 1M steps
    taskset -c 1 python -m benchmarks.train_ppo_reach --seeds 0 1 2   # one run per seed
    python -m benchmarks.train_ppo_reach \
        --export policies/checkpoints/ppo_reach_position.zip         # the shipped one

Every ``--eval-freq`` environment steps (over all envs) the deterministic policy is
evaluated on held-out reset seeds (``--eval-seed`` ...). Outputs under
``runs/<env>__train_ppo_reach__<seed>__<time>/``: ``args.json``, ``progress.csv`` (SB3
logger), ``eval.csv``, ``learning_curve.png``, ``model.zip`` + ``model.json`` (sidecar;
``policies.learning.learned.load_policy``) and ``results.json`` (the final model through the
loader beside random actions on the held-out seeds; the training loop's steps/s with
and without the evaluations). Several seeds also give a mean-and-spread curve.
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
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._args import make_run_dir, parse_args, run_name
from benchmarks._goal_eval import (
    EvalCallback,
    RandomPolicy,
    export_small,
    first_at,
    goal_sidecar,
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
    """Environment id (a goal-conditioned Dict env)."""
    env_kwargs: str = '{"reward_type": "dense"}'
    """JSON dict of keyword arguments for gym.make (training and evaluation)."""
    seeds: tuple[int, ...] = (0,)
    """Seeds (envs, networks, sampling); one run per seed, one after the other."""
    total_timesteps: int = 1_000_000
    """Environment steps per run, over all envs."""
    num_envs: int = 8
    """Vectorised envs."""
    subprocess: bool = True
    """Step the envs in SubprocVecEnv workers (else DummyVecEnv, in this process)."""
    n_steps: int = 250
    """Rollout length per env between updates."""
    batch_size: int = 500
    """Minibatch size."""
    n_epochs: int = 10
    """Optimisation epochs per rollout."""
    learning_rate: float = 3e-4
    """Adam learning rate."""
    gamma: float = 0.98
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO clipping parameter."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    log_std_init: float = -1.0
    """Initial log-std of the Gaussian policy (unit action scale)."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy and value networks (separate)."""
    eval_freq: int = 50_000
    """Evaluate every this many environment steps (0: only at the end)."""
    eval_episodes: int = 50
    """Held-out evaluation episodes (reset seeds eval_seed, eval_seed + 1, ...)."""
    eval_seed: int = 10_000
    """First held-out reset seed (training resets come from --seeds only)."""
    export: str | None = None
    """Also write the first seed's final model, without its optimiser moments, and its
    sidecar to this .zip path."""
    torch_threads: int = 1
    """Torch CPU threads (the machine is shared)."""


def make_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    """One training env: actions rescaled to [-1, 1]; the observation stays the Dict."""
    return RescaleAction(gym.make(env_id, **env_kwargs), -1.0, 1.0)


def _factory(env_id: str, env_kwargs: dict[str, Any]):
    return lambda: make_env(env_id, env_kwargs)


def train_one(args: Args, seed: int) -> dict[str, Any]:
    """One run: train, evaluate along the way and at the end, save; returns results."""
    env_kwargs = json.loads(args.env_kwargs)
    run_dir = make_run_dir(run_name(args.env_id, Path(__file__).stem, seed), args)
    vec_cls = SubprocVecEnv if args.subprocess and args.num_envs > 1 else DummyVecEnv
    envs = make_vec_env(
        _factory(args.env_id, env_kwargs),
        n_envs=args.num_envs,
        seed=seed,
        vec_env_cls=vec_cls,
        monitor_kwargs={"info_keywords": ("is_success",)},
    )
    eval_env = make_env(args.env_id, env_kwargs)
    model = PPO(
        "MultiInputPolicy",
        envs,
        learning_rate=args.learning_rate,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        policy_kwargs={
            "net_arch": {"pi": list(args.net_arch), "vf": list(args.net_arch)},
            "log_std_init": args.log_std_init,
        },
        seed=seed,
        device="cpu",
    )
    configure_logger(model, run_dir)
    callback = EvalCallback(
        eval_env, run_dir / "eval.csv", args.eval_freq, args.eval_episodes, args.eval_seed
    )
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=args.total_timesteps, callback=callback, log_interval=5)
    callback.finish()
    model.logger.dump(model.num_timesteps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    train_wall = wall - callback.eval_s
    envs.close()
    title = f"PPO ({args.num_envs} {vec_cls.__name__} envs), {run_dir.name}"
    plot_curves([run_dir / "eval.csv"], run_dir / "learning_curve.png", title)

    hyper = {
        k: v
        for k, v in asdict(args).items()
        if k not in ("seeds", "export", "env_id", "env_kwargs", "total_timesteps")
    }
    spec = goal_sidecar(eval_env, "PPO", args.env_id, env_kwargs, seed, hyper, args.total_timesteps)
    spec.update(
        vec_env=vec_cls.__name__,
        train_wall_s=wall,
        train_cpu_s=cpu,
        total_timesteps=int(model.num_timesteps),
    )
    path = run_dir / "model.zip"
    model.save(str(path))
    write_sidecar(path, spec)  # the loader needs it to rescale the actions
    raw = gym.make(args.env_id, **env_kwargs)
    agent = evaluate(raw, load_policy(path), args.eval_episodes, seed=args.eval_seed)
    random = evaluate(raw, RandomPolicy(raw.action_space), args.eval_episodes, seed=args.eval_seed)
    final = read_curve(run_dir / "eval.csv")
    spec["evaluation"] = {
        "held_out_seeds": [args.eval_seed, args.eval_seed + args.eval_episodes - 1],
        "success_rate": agent["success_rate"],
        "final_position_error_m": agent["final_position_error_m"],
        "mean_return": float(final["mean_return"][-1]),
        "random_success_rate": random["success_rate"],
        "random_final_position_error_m": random["final_position_error_m"],
    }
    write_sidecar(path, spec)
    results = {
        "run_name": run_dir.name,
        "machine": machine_line(),
        "seed": seed,
        "vec_env": f"{args.num_envs} x {vec_cls.__name__}",
        "total_timesteps": int(model.num_timesteps),
        "wall_s": wall,
        "train_wall_s_without_evals": train_wall,
        "cpu_s_main_process": cpu,
        "steps_per_s": model.num_timesteps / wall,
        "train_steps_per_s": model.num_timesteps / train_wall,
        "evaluation": spec["evaluation"],
        "agent": agent,
        "random_baseline": random,
        "first_step_at_0.9": first_at(final, 0.9),
    }
    (run_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    if args.export and seed == args.seeds[0]:
        results["exported"] = str(export_small(model, spec, Path(args.export)))
    print(
        f"{run_dir.name}: {results['total_timesteps']} steps in {wall:.0f} s "
        f"({results['train_steps_per_s']:.0f} steps/s without the evaluations); held-out "
        f"success {agent['success_rate']:.2f} (random {random['success_rate']:.2f}), final "
        f"error {agent['final_position_error_m'] * 100:.1f} cm",
        flush=True,
    )
    results["run_dir"] = str(run_dir)
    return results


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(Args, argv)
    torch.set_num_threads(args.torch_threads)
    return run_seeds(train_one, args, Path(__file__).stem, "PPO")


if __name__ == "__main__":
    main()
