"""Held-out evaluation and learning curves of the goal-reaching RL scripts
(``train_sac_her``, ``train_ppo_reach``, ``train_tqc_reach``): one callback, one CSV
format, one plot, so their curves compare."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from policies.learning.residual import SB3_SPEC_FORMAT, write_sidecar
from policies.trace import VIOLATIONS


class PeriodicEvalCallback(BaseCallback):
    """Calls :meth:`evaluate` at the start, every ``freq`` env steps (counted over all
    vectorised envs) and, through :meth:`finish`, once after the last update: the
    scheduling every training script's held-out curve shares. Subclasses write
    ``evaluate`` (returning the row, whose ``env_steps`` it records) and add to
    ``eval_s`` the time it took."""

    def __init__(self, freq: int):
        super().__init__()
        self.freq = int(freq)
        self.t0 = time.perf_counter()
        self.eval_s = 0.0
        self.last_at = -1
        self._next = self.freq

    def evaluate(self) -> dict[str, Any]:
        raise NotImplementedError

    def finish(self) -> None:
        """Evaluate the final model (after its last update) unless already done."""
        if self.last_at != int(self.num_timesteps):
            self.evaluate()

    def _on_training_start(self) -> None:
        self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.model._total_timesteps:
            return True  # the last update is still to come: ``finish`` evaluates after it
        if self.freq > 0 and self.num_timesteps >= self._next:
            self._next += self.freq * max(1, (self.num_timesteps - self._next) // self.freq + 1)
            self.evaluate()
        return True


#: The env's safety flags counted in ``eval.csv`` (``jaco_env.envs.base``).
VIOLATION_KEYS = VIOLATIONS


def _violated(info: dict) -> bool:
    return any(bool(info.get(k, False)) for k in VIOLATION_KEYS)


class EvalCallback(PeriodicEvalCallback):
    """Deterministic evaluation on held-out seeds (:class:`PeriodicEvalCallback`'s
    schedule); rows go to ``eval.csv``: ``env_steps``, ``success_rate``,
    ``mean_return``, ``final_distance_m``, ``violation_steps`` (evaluation steps with a
    ground, joint-box or EE-speed flag, over all its episodes), ``filter_share`` (share
    of evaluation steps the safety filter changed; NaN without one),
    ``train_violation_steps`` (training steps with a flag so far, every vectorised env),
    ``wall_s``, then the evaluation's steps per flag (``ground_steps``, ``joint_steps``,
    ``speed_steps``) and the steps the filter could not keep a soft constraint or fell
    back (``filter_fallback_steps``), and the mean final orientation error
    (``final_orientation_rad``; NaN if ``info`` has none). A run behind the filter whose
    evaluation saw a violation keeps that model (``model_<steps>_violations.zip``) for inspection.
    ``eval_s`` sums the time spent evaluating, so a script can report its training
    speed without it."""

    FIELDS = (
        "env_steps",
        "success_rate",
        "mean_return",
        "final_distance_m",
        "violation_steps",
        "filter_share",
        "train_violation_steps",
        "wall_s",
        "ground_steps",
        "joint_steps",
        "speed_steps",
        "filter_fallback_steps",
        "final_orientation_rad",
    )

    def __init__(self, env: gym.Env, path: Path, freq: int, episodes: int, seed: int):
        super().__init__(freq)
        self.env, self.path = env, Path(path)
        self.episodes, self.seed = int(episodes), int(seed)
        self.train_violation_steps = 0
        with self.path.open("w", newline="") as fh:
            csv.writer(fh).writerow(self.FIELDS)

    def _on_step(self) -> bool:
        self.train_violation_steps += sum(_violated(i) for i in self.locals.get("infos", ()))
        return super()._on_step()

    def evaluate(self) -> dict[str, float]:
        """Run the held-out episodes now; append and return the row."""
        t0 = time.perf_counter()
        successes, returns, dists, angles = [], [], [], []
        violations, changed, steps, fallback = 0, 0, 0, 0
        per_flag = dict.fromkeys(VIOLATION_KEYS, 0)
        for i in range(self.episodes):
            obs, _ = self.env.reset(seed=self.seed + i)
            done, ret, info = False, 0.0, {}
            while not done:
                action, _ = self.model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = self.env.step(action)
                ret += float(reward)
                done = terminated or truncated
                steps += 1
                violations += _violated(info)
                for k in VIOLATION_KEYS:
                    per_flag[k] += bool(info.get(k, False))
                record = info.get("safety_filter", {})
                changed += bool(record.get("intervened", False))
                fallback += record.get("status", "ok") != "ok"
            successes.append(bool(info["is_success"]))
            returns.append(ret)
            dists.append(float(info["position_error_m"]))
            angles.append(float(info.get("orientation_error_rad", math.nan)))
        filtered = "safety_filter" in info
        row = {
            "env_steps": int(self.num_timesteps),
            "success_rate": float(np.mean(successes)),
            "mean_return": float(np.mean(returns)),
            "final_distance_m": float(np.mean(dists)),
            "violation_steps": int(violations),
            "filter_share": changed / max(steps, 1) if filtered else float("nan"),
            "train_violation_steps": int(self.train_violation_steps),
            "wall_s": time.perf_counter() - self.t0,
            "ground_steps": per_flag["violation_ground"],
            "joint_steps": per_flag["violation_joint_limits"],
            "speed_steps": per_flag["violation_speed"],
            "filter_fallback_steps": int(fallback),
            "final_orientation_rad": float(np.mean(angles)),
        }
        if filtered and violations:
            self.model.save(self.path.parent / f"model_{row['env_steps']}_violations.zip")
        with self.path.open("a", newline="") as fh:
            csv.writer(fh).writerow([row[k] for k in self.FIELDS])
        self.logger.record("eval/success_rate", row["success_rate"])
        self.logger.record("eval/mean_return", row["mean_return"])
        self.logger.record("eval/violation_steps", row["violation_steps"])
        self.eval_s += time.perf_counter() - t0
        self.last_at = row["env_steps"]
        print(
            f"eval @ {row['env_steps']} steps: success {row['success_rate']:.2f}, return "
            f"{row['mean_return']:.1f}, final distance {row['final_distance_m'] * 100:.1f} cm "
            f"and {math.degrees(row['final_orientation_rad']):.1f} deg, "
            f"{row['violation_steps']} violation steps ({row['train_violation_steps']} in "
            "training so far)",
            flush=True,
        )
        return row


def read_curve(path: Path) -> dict[str, np.ndarray]:
    """A CSV of numbers (``eval.csv``, ``train_episodes.csv``) as columns; an empty
    file gives no columns."""
    with Path(path).open() as fh:
        rows = list(csv.DictReader(fh))
    keys = rows[0].keys() if rows else []
    return {k: np.array([float(r[k]) for r in rows]) for k in keys}


def first_at(curve: dict[str, np.ndarray], level: float) -> int | None:
    """The first evaluated env step at which the success rate reached ``level``."""
    hit = np.flatnonzero(curve["success_rate"] >= level)
    return int(curve["env_steps"][hit[0]]) if hit.size else None


def plot_curves(csv_paths: list[Path], out: Path, title: str = "", goal: float = 0.9) -> Path:
    """Success rate and mean return vs environment steps; several runs (seeds): their
    mean, with the min-max band and each run thin. ``goal`` draws a dashed line."""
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
    _finish(fig, axes[0], goal, title or "learning curve", out)
    return out


def plot_compare(labelled: dict[str, Path], out: Path, title: str = "", goal: float = 0.9):
    """Runs side by side (e.g. trained with and without the safety filter): success
    rate, evaluation violation steps and the training's cumulative violation steps
    against environment steps, one line per labelled ``eval.csv``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    panels = (
        ("success_rate", "success rate (held-out seeds)"),
        ("violation_steps", "violation steps in the evaluation"),
        ("train_violation_steps", "violation steps in training (cumulative)"),
    )
    for label, path in labelled.items():
        curve = read_curve(path)
        for ax, (key, _) in zip(axes, panels, strict=True):
            if key in curve:
                ax.plot(curve["env_steps"], curve[key], lw=2, marker=".", label=label)
    for ax, (_, name) in zip(axes, panels, strict=True):
        ax.set_xlabel("environment steps")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    _finish(fig, axes[0], goal, title or "learning curves", out)
    return Path(out)


def _finish(fig, success_ax, goal: float, title: str, out: Path) -> None:
    """The success panel's range, goal line and legend; the title; save and close."""
    import matplotlib.pyplot as plt

    success_ax.set_ylim(-0.02, 1.02)
    success_ax.axhline(goal, color="grey", ls="--", lw=0.8)
    success_ax.legend(loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def run_seeds(train_one, args, script: str, title: str) -> list[dict[str, Any]]:
    """``train_one(args, seed)`` for each of ``args.seeds`` in turn; with several, also
    ``runs/<env>__<script>__seeds_<a-b>__<time>/``: their mean-and-spread
    ``learning_curve.png`` and ``summary.json`` (run names, final success, wall times)."""
    from benchmarks._args import make_run_dir, run_name

    runs = [train_one(args, seed) for seed in args.seeds]
    if len(runs) > 1:
        seeds = f"{min(args.seeds)}-{max(args.seeds)}"
        out = make_run_dir(run_name(args.env_id, script, f"seeds_{seeds}"), args)
        csvs = [Path(r["run_dir"]) / "eval.csv" for r in runs]
        plot_curves(csvs, out / "learning_curve.png", f"{title}, {args.env_id}, seeds {seeds}")
        summary = {
            "runs": [r["run_name"] for r in runs],
            "success_rate": [r["evaluation"]["success_rate"] for r in runs],
            "wall_s": [r["wall_s"] for r in runs],
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        print(f"{out}: success {summary['success_rate']}")
    return runs


class RandomPolicy:
    """Uniform random actions (the baseline), seeded; SB3's ``predict``."""

    def __init__(self, space: gym.spaces.Box, seed: int = 0):
        self.space = space
        self.space.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.space.sample(), state


def goal_sidecar(
    env: gym.Env,
    algo: str,
    env_id: str,
    env_kwargs: dict[str, Any],
    seed: int,
    hyperparameters: dict[str, Any],
    total_timesteps: int,
    **extra: Any,
) -> dict[str, Any]:
    """The sidecar of a goal-conditioned agent: what ``policies.learning.learned.load_policy``
    needs to act on raw observations (``observation: dict``: the Dict goes to a
    ``MultiInputPolicy`` unflattened; actions in [-1, 1] rescaled onto the env's box),
    and the run's provenance."""
    raw = env.unwrapped
    return {
        "format": SB3_SPEC_FORMAT,
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "wrapper": "plain",
        "observation": "dict",
        "residual_scale": 0.0,
        "residual_penalty": 0.0,
        "base_policy": None,
        "obs_shapes": {k: list(s.shape) for k, s in raw.observation_space.spaces.items()},
        "action_low": raw.action_space.low.tolist(),
        "action_high": raw.action_space.high.tolist(),
        **extra,
        "seed": seed,
        "hyperparameters": hyperparameters,
        "total_timesteps": total_timesteps,
    }


def export_small(model: BaseAlgorithm, spec: dict[str, Any], target: Path) -> Path:
    """Save ``model`` without its optimisers' moments (an inference copy: SB3 loads
    it, a resumed training restarts Adam) and its sidecar at ``target``."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    found = [
        getattr(owner, "optimizer", None)
        for owner in (model.policy, getattr(model, "actor", None), getattr(model, "critic", None))
    ]
    found.append(getattr(model, "ent_coef_optimizer", None))
    opts = list({id(o): o for o in found if o is not None}.values())
    saved = [o.state_dict() for o in opts]
    for o in opts:
        o.state.clear()
    model.save(str(target))
    for o, s in zip(opts, saved, strict=True):
        o.load_state_dict(s)
    write_sidecar(target, spec)
    return target
