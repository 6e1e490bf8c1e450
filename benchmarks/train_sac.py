"""SAC (stable-baselines3) assistant on the shared-autonomy env, plain or residual.

Plain: the agent outputs the joint velocities (rescaled to [-1, 1]). Residual
(``--residual``, Schaff & Walter 2020): it outputs a bounded correction added to the
user's command mapped to joint velocities (``policies.learning.residual``). Observations are
the flattened Dict (robot state, candidate goals, user command [, base action]).

    python -m benchmarks.train_sac --total-timesteps 50000
    python -m benchmarks.train_sac --residual --total-timesteps 50000

Outputs under ``runs/<env>__train_sac[_residual]__<seed>__<time>/``: ``args.json``,
``progress.csv`` (SB3 logger), ``checkpoints/model_<steps>_steps.zip`` (+ sidecar
``.json``), ``model.zip`` + ``model.json`` (loadable with
``policies.learning.learned.load_policy`` and ``python -m benchmarks.reaching --policy``) and
``results.json`` (evaluation beside pure teleoperation).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from stable_baselines3 import SAC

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
    """Seed of the envs, the networks and the exploration."""
    residual: bool = False
    """Learn a correction of the user's command instead of the whole action."""
    residual_scale: float = 0.25
    """Largest correction, as a fraction of the action half range (residual only)."""
    residual_log_std_init: float = -3.0
    """Initial log-std of the zero-initialised residual actor (pre-tanh; residual only)."""
    residual_penalty: float = 0.0
    """Reward penalty per step on the mean squared correction (residual only)."""
    total_timesteps: int = 50_000
    """Environment steps over all workers."""
    num_envs: int = 2
    """Parallel environments (subprocess workers)."""
    subprocess: bool = True
    """Run the environments in SubprocVecEnv workers (else DummyVecEnv)."""
    learning_rate: float = 3e-4
    """Adam learning rate."""
    buffer_size: int = 200_000
    """Replay buffer capacity (transitions)."""
    learning_starts: int | None = None
    """Steps of uniform random actions before learning (None: 2000 plain, 0 residual)."""
    ent_coef: str = "auto_0.1"
    """SAC entropy coefficient: a float, or auto (tuned) with auto_<initial value>."""
    batch_size: int = 256
    """Minibatch size."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Target network soft-update rate."""
    gradient_steps: int = 1
    """Gradient steps per vectorised env step."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layer widths of actor and critics."""
    checkpoint_freq: int = 10_000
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
    spec = spec_for(args.env_id, env_kwargs, "SAC", *wrap, run_name=run_dir.name)
    # Uniform random warm-up actions would be random corrections: a residual agent
    # starts from its zero-initialised policy instead.
    learning_starts = args.learning_starts
    if learning_starts is None:
        learning_starts = 0 if args.residual else 2_000
    model = SAC(
        "MlpPolicy",
        envs,
        learning_rate=args.learning_rate,
        buffer_size=args.buffer_size,
        learning_starts=learning_starts,
        batch_size=args.batch_size,
        gamma=args.gamma,
        tau=args.tau,
        gradient_steps=args.gradient_steps,
        ent_coef=args.ent_coef if args.ent_coef.startswith("auto") else float(args.ent_coef),
        policy_kwargs={"net_arch": list(args.net_arch)},
        seed=args.seed,
        device="cpu",
    )
    if args.residual:
        zero_init_residual(model, log_std=args.residual_log_std_init)
    return train_and_finish(model, envs, spec, run_dir, args, env_kwargs)


if __name__ == "__main__":
    main()
