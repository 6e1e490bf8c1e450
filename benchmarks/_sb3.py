"""What the stable-baselines3 experiments (``train_sac.py``, ``train_ppo.py``) share:
vectorised envs, logger, checkpoints with sidecars, the final save and evaluation."""

from __future__ import annotations

import functools
import json
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._machine import machine_line
from policies.learning.evaluation import evaluate
from policies.learning.learned import load_policy
from policies.learning.residual import make_sb3_env, sb3_spec, write_sidecar
from policies.teleop import TeleopPolicy


def make_envs(
    env_id: str,
    env_kwargs: dict[str, Any],
    residual: bool,
    residual_scale: float,
    residual_penalty: float,
    num_envs: int,
    seed: int,
    subprocess: bool = True,
):
    """``num_envs`` seeded copies of :func:`policies.learning.residual.make_sb3_env` in
    subprocess workers (``SubprocVecEnv``) or in this process, each under a
    ``Monitor`` (episode returns, lengths and ``is_success``)."""
    factory = functools.partial(
        make_sb3_env, env_id, env_kwargs, residual, residual_scale, residual_penalty
    )
    return make_vec_env(
        factory,
        n_envs=num_envs,
        seed=seed,
        vec_env_cls=SubprocVecEnv if subprocess and num_envs > 1 else DummyVecEnv,
        monitor_kwargs={"info_keywords": ("is_success",)},
    )


def spec_for(
    env_id: str,
    env_kwargs: dict[str, Any],
    algo: str,
    residual: bool,
    residual_scale: float,
    residual_penalty: float,
    **extra: Any,
) -> dict[str, Any]:
    """The sidecar of an agent trained on these settings (built on a local env)."""
    env = make_sb3_env(env_id, env_kwargs, residual, residual_scale, residual_penalty)
    spec = sb3_spec(
        env, algo, env_id, env_kwargs, residual, residual_scale, residual_penalty, **extra
    )
    env.close()
    return spec


def cpu_seconds(envs=None) -> float:
    """CPU time (user + system, s) of this process and, on Linux, of the live
    ``SubprocVecEnv`` workers of ``envs`` (read from ``/proc``; call before closing)."""
    total = time.process_time()
    for proc in getattr(envs, "processes", None) or []:
        try:
            with open(f"/proc/{proc.pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, ValueError, IndexError):
            pass
    return total


def zero_init_residual(model, log_std: float | None = None) -> None:
    """Make a fresh residual agent's correction exactly zero, so that it starts as pure
    teleoperation (Schaff & Walter 2020 initialise the residual to zero too).

    Zeroes the last layer of the action mean: ``actor.mu`` (SAC, TD3's ``mu`` is a
    Sequential and is left alone) or ``policy.action_net`` (PPO, A2C). For SAC the
    state-dependent log-std layer is zeroed too, its bias set to ``log_std`` (if
    given), so the first exploratory corrections are small instead of the
    ``tanh(N(0, 1))`` of a fresh actor.
    """
    import torch

    with torch.no_grad():
        actor = getattr(model, "actor", None)
        if actor is not None and isinstance(getattr(actor, "mu", None), torch.nn.Linear):
            actor.mu.weight.zero_()
            actor.mu.bias.zero_()
            if log_std is not None and isinstance(getattr(actor, "log_std", None), torch.nn.Linear):
                actor.log_std.weight.zero_()
                actor.log_std.bias.fill_(log_std)
            return
        net = getattr(model.policy, "action_net", None)
        if isinstance(net, torch.nn.Linear):
            net.weight.zero_()
            net.bias.zero_()


def configure_logger(model, run_dir: Path) -> None:
    """CSV (``progress.csv``) and stdout logs; TensorBoard too where installed."""
    formats = ["stdout", "csv"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:
        pass
    model.set_logger(configure(str(run_dir), formats))


class SidecarCheckpointCallback(CheckpointCallback):
    """``CheckpointCallback`` that also writes the sidecar beside each checkpoint, so
    every ``checkpoints/model_<steps>_steps.zip`` loads with ``load_policy``."""

    def __init__(self, spec: dict[str, Any], save_freq: int, save_path: Path):
        super().__init__(save_freq=save_freq, save_path=str(save_path), name_prefix="model")
        self.spec = spec

    def _on_step(self) -> bool:
        result = super()._on_step()
        if self.n_calls % self.save_freq == 0:
            write_sidecar(self._checkpoint_path(extension="zip"), self.spec)
        return result


def train_and_finish(model, envs, spec: dict[str, Any], run_dir: Path, args, env_kwargs):
    """Log to ``run_dir``, learn ``args.total_timesteps`` with sidecar checkpoints every
    ``args.checkpoint_freq`` steps, close the envs and :func:`finish` (save, evaluate).

    ``args`` is an experiment's argument dataclass (fields ``total_timesteps``,
    ``checkpoint_freq``, ``num_envs``, ``env_id``, ``eval_episodes``, ``seed``)."""
    configure_logger(model, run_dir)
    callback = SidecarCheckpointCallback(
        spec, max(args.checkpoint_freq // args.num_envs, 1), run_dir / "checkpoints"
    )
    t0, c0 = time.perf_counter(), cpu_seconds(envs)
    model.learn(total_timesteps=args.total_timesteps, callback=callback)
    wall, cpu = time.perf_counter() - t0, cpu_seconds(envs) - c0
    envs.close()
    return finish(
        model, spec, run_dir, args.env_id, env_kwargs, args.eval_episodes, args.seed, wall, cpu
    )


def finish(
    model,
    spec: dict[str, Any],
    run_dir: Path,
    env_id: str,
    env_kwargs: dict[str, Any],
    eval_episodes: int,
    seed: int,
    train_wall_s: float,
    train_cpu_s: float | None = None,
) -> dict[str, Any]:
    """Save ``model.zip`` + ``model.json``, evaluate it through ``load_policy`` on the
    raw env beside the pure teleoperation baseline (same seeds), write
    ``results.json`` and print a summary."""
    spec = {
        **spec,
        "train_wall_s": train_wall_s,
        "train_cpu_s": train_cpu_s,
        "total_timesteps": int(model.num_timesteps),
    }
    path = run_dir / "model.zip"
    model.save(str(path))
    write_sidecar(path, spec)
    env = gym.make(env_id, **env_kwargs)
    eval_seed = 100_000 + seed
    t0 = time.perf_counter()
    agent = evaluate(env, load_policy(path), eval_episodes, seed=eval_seed)
    teleop = evaluate(env, TeleopPolicy(), eval_episodes, seed=eval_seed)
    results = {
        "run_name": run_dir.name,
        "machine": machine_line(),
        "train_wall_s": train_wall_s,
        "train_cpu_s": train_cpu_s,
        "total_timesteps": int(model.num_timesteps),
        "agent": agent,
        "teleop_baseline": teleop,
        "eval_wall_s": time.perf_counter() - t0,
    }
    (run_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"Machine: {results['machine']}")
    print(
        f"{run_dir.name}: {results['total_timesteps']} steps in {train_wall_s:.0f} s "
        f"(CPU {train_cpu_s or float('nan'):.0f} s); success "
        f"{agent['success_rate']:.2f} (wrong goal {agent['wrong_goal_rate']:.2f}) vs teleop "
        f"{teleop['success_rate']:.2f} ({teleop['wrong_goal_rate']:.2f}), {eval_episodes} episodes"
    )
    return results


__all__ = [
    "SidecarCheckpointCallback",
    "configure_logger",
    "cpu_seconds",
    "finish",
    "make_envs",
    "spec_for",
    "zero_init_residual",
]
