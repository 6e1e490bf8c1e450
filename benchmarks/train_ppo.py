"""PPO (stable-baselines3) assistant on the shared-autonomy env, plain or residual.

Same wrappers as ``train_sac.py`` (``policies.learning.residual``): plain joint-velocity
actions rescaled to [-1, 1], or, with ``--residual`` (Schaff & Walter 2020), a
bounded correction of the user's command; flattened Dict observations.

    python -m benchmarks.train_ppo --total-timesteps 100000
    python -m benchmarks.train_ppo --residual --total-timesteps 100000

Outputs under ``runs/<env>__train_ppo[_residual]__<seed>__<time>/``: ``args.json``,
``progress.csv``, ``checkpoints/`` (with sidecars), ``model.zip`` + ``model.json``
and ``results.json``, as for SAC.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from stable_baselines3 import PPO

from benchmarks._args import make_run_dir, parse_args, run_name
from benchmarks._sb3 import (
    make_envs,
    spec_for,
    train_and_finish,
    zero_init_residual,
)


@dataclass(frozen=True)
class Args:
    env_id: str = "JacoSharedAutonomy-v0"
    """Environment id."""
    env_kwargs: str = "{}"
    """JSON dict of keyword arguments for gym.make."""
    seed: int = 0
    """Seed of the envs, the networks and the sampling."""
    residual: bool = False
    """Learn a correction of the user's command instead of the whole action."""
    residual_scale: float = 0.25
    """Largest correction, as a fraction of the action half range (residual only)."""
    residual_penalty: float = 0.0
    """Reward penalty per step on the mean squared correction (residual only)."""
    total_timesteps: int = 100_000
    """Environment steps over all workers."""
    num_envs: int = 2
    """Parallel environments (subprocess workers)."""
    subprocess: bool = True
    """Run the environments in SubprocVecEnv workers (else DummyVecEnv)."""
    learning_rate: float = 3e-4
    """Adam learning rate."""
    n_steps: int = 1024
    """Rollout length per environment between updates."""
    batch_size: int = 128
    """Minibatch size."""
    n_epochs: int = 10
    """Optimisation epochs per rollout."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO clipping parameter."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    log_std_init: float | None = None
    """Initial log-std of the Gaussian policy, unit action scale (None: -1 plain, -2 residual)."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy and value networks."""
    checkpoint_freq: int = 20_000
    """Save a checkpoint every this many environment steps."""
    eval_episodes: int = 20
    """Final evaluation episodes (agent and teleoperation baseline, same seeds)."""
    torch_threads: int = 1
    """Torch CPU threads (the machine is shared)."""


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(Args, argv)
    torch.set_num_threads(args.torch_threads)
    env_kwargs = json.loads(args.env_kwargs)
    experiment = Path(__file__).stem + ("_residual" if args.residual else "")
    run_dir = make_run_dir(run_name(args.env_id, experiment, args.seed), args)
    wrap = (args.residual, args.residual_scale, args.residual_penalty)
    envs = make_envs(args.env_id, env_kwargs, *wrap, args.num_envs, args.seed, args.subprocess)
    spec = spec_for(args.env_id, env_kwargs, "PPO", *wrap, run_name=run_dir.name)
    log_std_init = args.log_std_init
    if log_std_init is None:
        log_std_init = -2.0 if args.residual else -1.0
    model = PPO(
        "MlpPolicy",
        envs,
        learning_rate=args.learning_rate,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        policy_kwargs={"net_arch": list(args.net_arch), "log_std_init": log_std_init},
        seed=args.seed,
        device="cpu",
    )
    if args.residual:
        zero_init_residual(model)
    return train_and_finish(model, envs, spec, run_dir, args, env_kwargs)


if __name__ == "__main__":
    main()
