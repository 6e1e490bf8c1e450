"""SAC + HER (stable-baselines3) on the position reach ``JacoReachPosition-v0``.

The RL baseline of the suite, the FetchReach / PandaReach recipe (Plappert et al.
2018, "Multi-goal reinforcement learning"; rl-baselines3-zoo): ``MultiInputPolicy`` on
the Dict observation, ``HerReplayBuffer`` relabelling 4 "future" goals per transition
with the env's vectorised ``compute_reward``, gamma 0.95, tau 0.05, batch 256, one
gradient step per env step. The reward is the dense one (-distance to the grasp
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

Every ``--eval-freq`` environment steps the deterministic policy is evaluated on
held-out reset seeds (``--eval-seed`` ...; training resets only from ``--seeds``).
Outputs under ``runs/<env>__train_sac_her__<seed>__<time>/`` per seed: ``args.json``,
``progress.csv`` (SB3 logger), ``eval.csv`` (env steps, success rate, mean return,
final distance, wall time), ``learning_curve.png``, ``model.zip`` + ``model.json``
(sidecar: env, keywords, seed, budget, hyperparameters, evaluation; loadable with
``policies.learned.load_policy``) and ``results.json`` (the final model through
``load_policy`` beside random actions, same held-out seeds). With several seeds,
``runs/<env>__train_sac_her__seeds_<a-b>__<time>/learning_curve.png`` shows their
mean and spread.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.wrappers import RescaleAction
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks._args import make_run_dir, parse_args, run_name
from benchmarks._machine import machine_line
from benchmarks._sb3 import configure_logger
from policies.evaluation import evaluate
from policies.learned import load_policy
from policies.residual import SB3_SPEC_FORMAT, write_sidecar


@dataclass(frozen=True)
class Args:
    env_id: str = "JacoReachPosition-v0"
    """Environment id (a goal-conditioned Dict env with compute_reward)."""
    env_kwargs: str = '{"reward_type": "dense"}'
    """JSON dict of keyword arguments for gym.make (training and evaluation)."""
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


def make_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    """The training env: actions rescaled to [-1, 1], episode returns and
    ``is_success`` logged by ``Monitor``; the observation stays the raw Dict."""
    return Monitor(
        RescaleAction(gym.make(env_id, **env_kwargs), -1.0, 1.0), info_keywords=("is_success",)
    )


def sidecar(env: gym.Env, args: Args, env_kwargs: dict[str, Any], seed: int) -> dict[str, Any]:
    """What ``load_policy`` needs to act on raw observations (``observation: dict``:
    the Dict goes to the model unflattened), and the run's provenance."""
    raw = env.unwrapped
    return {
        "format": SB3_SPEC_FORMAT,
        "algo": "SAC",
        "env_id": args.env_id,
        "env_kwargs": env_kwargs,
        "wrapper": "plain",
        "observation": "dict",
        "residual_scale": 0.0,
        "residual_penalty": 0.0,
        "base_policy": None,
        "obs_shapes": {k: list(s.shape) for k, s in raw.observation_space.spaces.items()},
        "action_low": raw.action_space.low.tolist(),
        "action_high": raw.action_space.high.tolist(),
        "replay_buffer": "HerReplayBuffer",
        "seed": seed,
        "hyperparameters": {
            k: v
            for k, v in asdict(args).items()
            if k not in ("seeds", "export", "env_id", "env_kwargs", "total_timesteps")
        },
        "total_timesteps": args.total_timesteps,
    }


class EvalCallback(BaseCallback):
    """Deterministic evaluation on held-out seeds every ``freq`` env steps; rows
    (``env_steps``, ``success_rate``, ``mean_return``, ``final_distance_m``,
    ``wall_s``) go to ``eval.csv``."""

    FIELDS = ("env_steps", "success_rate", "mean_return", "final_distance_m", "wall_s")

    def __init__(self, env: gym.Env, path: Path, freq: int, episodes: int, seed: int):
        super().__init__()
        self.env, self.path, self.freq = env, path, freq
        self.episodes, self.seed = episodes, seed
        self.t0 = time.perf_counter()
        self.eval_s = 0.0
        with self.path.open("w", newline="") as fh:
            csv.writer(fh).writerow(self.FIELDS)

    def evaluate(self) -> dict[str, float]:
        t0 = time.perf_counter()
        successes, returns, dists = [], [], []
        for i in range(self.episodes):
            obs, _ = self.env.reset(seed=self.seed + i)
            done, ret, info = False, 0.0, {}
            while not done:
                action, _ = self.model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = self.env.step(action)
                ret += float(reward)
                done = terminated or truncated
            successes.append(bool(info["is_success"]))
            returns.append(ret)
            dists.append(float(info["position_error_m"]))
        row = {
            "env_steps": int(self.num_timesteps),
            "success_rate": float(np.mean(successes)),
            "mean_return": float(np.mean(returns)),
            "final_distance_m": float(np.mean(dists)),
            "wall_s": time.perf_counter() - self.t0,
        }
        with self.path.open("a", newline="") as fh:
            csv.writer(fh).writerow([row[k] for k in self.FIELDS])
        self.logger.record("eval/success_rate", row["success_rate"])
        self.logger.record("eval/mean_return", row["mean_return"])
        self.eval_s += time.perf_counter() - t0
        print(
            f"eval @ {row['env_steps']} steps: success {row['success_rate']:.2f}, return "
            f"{row['mean_return']:.1f}, final distance {row['final_distance_m'] * 100:.1f} cm",
            flush=True,
        )
        return row

    def _on_training_start(self) -> None:
        self.evaluate()

    def _on_step(self) -> bool:
        if self.freq > 0 and self.num_timesteps % self.freq == 0:
            self.evaluate()
        return True


def read_curve(path: Path) -> dict[str, np.ndarray]:
    """An ``eval.csv`` as columns."""
    with Path(path).open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in EvalCallback.FIELDS}


def plot_curves(csv_paths: list[Path], out: Path, title: str = "") -> Path:
    """Success rate and mean return vs environment steps; several runs (seeds): their
    mean, with the min-max band and each run thin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [read_curve(p) for p in csv_paths]
    n = min(len(c["env_steps"]) for c in curves)
    steps = curves[0]["env_steps"][:n]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, key, label in (
        (axes[0], "success_rate", "success rate (held-out seeds)"),
        (axes[1], "mean_return", "mean return"),
    ):
        ys = np.stack([c[key][:n] for c in curves])
        if len(curves) > 1:
            for y in ys:
                ax.plot(steps, y, color="tab:blue", alpha=0.25, lw=0.8)
            ax.fill_between(steps, ys.min(0), ys.max(0), color="tab:blue", alpha=0.15)
        ax.plot(steps, ys.mean(0), color="tab:blue", lw=2, label=f"mean of {len(curves)}")
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].axhline(0.9, color="grey", ls="--", lw=0.8)
    axes[0].legend(loc="lower right")
    fig.suptitle(title or "SAC + HER")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def export_small(model: SAC, spec: dict[str, Any], target: Path) -> Path:
    """Save ``model`` without the Adam moments (an inference copy: SB3 loads it, a
    resumed training restarts Adam) and its sidecar at ``target``."""
    target.parent.mkdir(parents=True, exist_ok=True)
    opts = [model.actor.optimizer, model.critic.optimizer]
    if getattr(model, "ent_coef_optimizer", None) is not None:
        opts.append(model.ent_coef_optimizer)
    saved = [o.state_dict() for o in opts]
    for o in opts:
        o.state.clear()
    model.save(str(target))
    for o, s in zip(opts, saved, strict=True):
        o.load_state_dict(s)
    write_sidecar(target, spec)
    return target


def train_one(args: Args, seed: int) -> dict[str, Any]:
    """One run: train, evaluate along the way and at the end, save; returns results."""
    env_kwargs = json.loads(args.env_kwargs)
    run_dir = make_run_dir(run_name(args.env_id, Path(__file__).stem, seed), args)
    envs = DummyVecEnv([lambda: make_env(args.env_id, env_kwargs)])
    envs.seed(seed)
    eval_env = RescaleAction(gym.make(args.env_id, **env_kwargs), -1.0, 1.0)
    ent = args.ent_coef if args.ent_coef.startswith("auto") else float(args.ent_coef)
    model = SAC(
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
    )
    configure_logger(model, run_dir)
    callback = EvalCallback(
        eval_env, run_dir / "eval.csv", args.eval_freq, args.eval_episodes, args.eval_seed
    )
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=args.total_timesteps, callback=callback, log_interval=10)
    if args.eval_freq <= 0 or model.num_timesteps % args.eval_freq:
        callback.evaluate()
    model.logger.dump(model.num_timesteps)  # the last updates (fewer than log_interval)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    train_wall = wall - callback.eval_s
    envs.close()
    plot_curves([run_dir / "eval.csv"], run_dir / "learning_curve.png", run_dir.name)

    spec = sidecar(eval_env, args, env_kwargs, seed)
    spec.update(train_wall_s=wall, train_cpu_s=cpu, total_timesteps=int(model.num_timesteps))
    path = run_dir / "model.zip"
    model.save(str(path))
    write_sidecar(path, spec)
    # The saved file, through the loader, on raw env observations, beside random actions.
    raw = gym.make(args.env_id, **env_kwargs)
    agent = evaluate(raw, load_policy(path), args.eval_episodes, seed=args.eval_seed)
    random = evaluate(raw, _Random(raw.action_space), args.eval_episodes, seed=args.eval_seed)
    final = read_curve(run_dir / "eval.csv")
    evaluation = {
        "held_out_seeds": [args.eval_seed, args.eval_seed + args.eval_episodes - 1],
        "success_rate": agent["success_rate"],
        "final_position_error_m": agent["final_position_error_m"],
        "mean_return": float(final["mean_return"][-1]),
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
        "first_step_at_0.9": _first_at(final, 0.9),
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


def _first_at(curve: dict[str, np.ndarray], level: float) -> int | None:
    hit = np.flatnonzero(curve["success_rate"] >= level)
    return int(curve["env_steps"][hit[0]]) if hit.size else None


class _Random:
    """Uniform random actions (the baseline), seeded."""

    def __init__(self, space: gym.spaces.Box, seed: int = 0):
        self.space = space
        self.space.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.space.sample(), state


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(Args, argv)
    torch.set_num_threads(args.torch_threads)
    runs = [train_one(args, seed) for seed in args.seeds]
    if len(runs) > 1:
        seeds = f"{min(args.seeds)}-{max(args.seeds)}"
        out = make_run_dir(run_name(args.env_id, Path(__file__).stem, f"seeds_{seeds}"), args)
        csvs = [Path(r["run_dir"]) / "eval.csv" for r in runs]
        plot_curves(csvs, out / "learning_curve.png", f"SAC + HER, {args.env_id}, seeds {seeds}")
        summary = {
            "runs": [r["run_name"] for r in runs],
            "success_rate": [r["evaluation"]["success_rate"] for r in runs],
            "wall_s": [r["wall_s"] for r in runs],
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        print(f"{out}: success {summary['success_rate']}")
    return runs


if __name__ == "__main__":
    main()
