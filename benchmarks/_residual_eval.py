"""Held-out evaluation, the learning-curve callback (keeping the best model on the
validation seeds) and the curve figure of :mod:`benchmarks.train_residual`."""

from __future__ import annotations

import copy
import csv
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks._goal_eval import PeriodicEvalCallback, read_curve
from policies.learning.learned import SB3Policy


def held_out(env: gym.Env, policy, episodes: int, seed: int) -> dict[str, Any]:
    """Deterministic episodes on reset seeds ``seed ... seed + episodes - 1`` of the raw
    env: success and wrong-goal rates, mean env return and length, per-episode outcome."""
    outcomes, returns, lengths = [], [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        start, done, ret, k = True, False, 0.0, 0
        while not done:
            action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            k += 1
            done = terminated or truncated
        outcomes.append(
            "success" if info["is_success"] else "wrong" if info["is_wrong_goal"] else "timeout"
        )
        returns.append(ret)
        lengths.append(k)
    out = np.array(outcomes)
    return {
        "episodes": episodes,
        "first_seed": seed,
        "success_rate": float(np.mean(out == "success")),
        "wrong_goal_rate": float(np.mean(out == "wrong")),
        "timeout_rate": float(np.mean(out == "timeout")),
        "mean_return": float(np.mean(returns)),
        "mean_length": float(np.mean(lengths)),
        "steps": int(np.sum(lengths)),
        "outcomes": outcomes,
    }


class CurveCallback(PeriodicEvalCallback):
    """Logs every training episode to ``train_episodes.csv`` and evaluates the current
    policy (through :class:`policies.learning.learned.SB3Policy`, as it will be loaded) on the
    held-out seeds into ``eval.csv`` (the schedule of
    :class:`benchmarks._goal_eval.PeriodicEvalCallback`). With ``keep_best`` it keeps
    the weights of the evaluation with the highest success rate (then the lowest
    wrong-goal rate; the earliest on a tie) in ``best_state``, its row in ``best``:
    these held-out seeds are the validation range, so the report's must be others."""

    EVAL_FIELDS = (
        "env_steps",
        "success_rate",
        "wrong_goal_rate",
        "mean_return",
        "mean_length",
        "wall_s",
    )
    EPISODE_FIELDS = ("env_steps", "return", "length", "is_success", "is_wrong_goal")

    def __init__(
        self, spec, env, run_dir: Path, freq: int, episodes: int, seed: int, keep_best=False
    ):
        super().__init__(freq)
        self.spec, self.env = spec, env
        self.keep_best = bool(keep_best)
        self.best: dict[str, Any] | None = None
        self.best_state: dict[str, Any] | None = None
        self.episodes, self.seed = int(episodes), int(seed)
        self.eval_path = run_dir / "eval.csv"
        self.episodes_path = run_dir / "train_episodes.csv"
        for path, fields in (
            (self.eval_path, self.EVAL_FIELDS),
            (self.episodes_path, self.EPISODE_FIELDS),
        ):
            with path.open("w", newline="") as fh:
                csv.writer(fh).writerow(fields)

    def evaluate(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        res = held_out(self.env, SB3Policy(self.model, self.spec), self.episodes, self.seed)
        row = {
            "env_steps": int(self.num_timesteps),
            **{k: res[k] for k in self.EVAL_FIELDS[1:-1]},
            "wall_s": time.perf_counter() - self.t0,
        }
        with self.eval_path.open("a", newline="") as fh:
            csv.writer(fh).writerow([row[k] for k in self.EVAL_FIELDS])
        if self.keep_best and (
            self.best is None
            or (row["success_rate"], -row["wrong_goal_rate"])
            > (self.best["success_rate"], -self.best["wrong_goal_rate"])
        ):
            self.best = dict(row)
            self.best_state = copy.deepcopy(self.model.policy.state_dict())
        self.logger.record("eval/success_rate", row["success_rate"])
        self.logger.record("eval/wrong_goal_rate", row["wrong_goal_rate"])
        self.eval_s += time.perf_counter() - t0
        self.last_at = row["env_steps"]
        print(
            f"eval @ {row['env_steps']} steps: success {row['success_rate']:.2f}, wrong goal "
            f"{row['wrong_goal_rate']:.2f}, return {row['mean_return']:.2f}, "
            f"{row['mean_length']:.0f} steps/episode ({row['wall_s']:.0f} s)",
            flush=True,
        )
        return row

    def _on_step(self) -> bool:
        rows = []
        for info in self.locals.get("infos", []):
            ep = info.get("episode")
            if ep is not None:
                rows.append(
                    [
                        int(self.num_timesteps),
                        float(ep["r"]),
                        int(ep["l"]),
                        int(bool(info.get("is_success", False))),
                        int(bool(info.get("is_wrong_goal", False))),
                    ]
                )
        if rows:
            with self.episodes_path.open("a", newline="") as fh:
                csv.writer(fh).writerows(rows)
        return super()._on_step()


def plot_curve(run_dir: Path, out: Path, teleop: dict[str, Any], title: str) -> Path:
    """Held-out success rate and mean env return vs env steps, teleoperation's on the
    same seeds as a dashed line; the training episodes' rolling means (stochastic
    policy; their return is the training reward, on its own axis) in orange."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    ev = read_curve(run_dir / "eval.csv")
    tr = read_curve(run_dir / "train_episodes.csv")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    window = 100
    kilo = FuncFormatter(lambda x, _: f"{x / 1000:.0f}k")
    for ax, key, tkey, tele, label in (
        (axes[0], "success_rate", "is_success", teleop["success_rate"], "success rate"),
        (axes[1], "mean_return", "return", teleop["mean_return"], "return (env reward)"),
    ):
        train_ax = ax if key == "success_rate" else ax.twinx()
        if tr and len(tr["env_steps"]) >= window:
            roll = np.convolve(tr[tkey], np.ones(window) / window, mode="valid")
            train_ax.plot(
                tr["env_steps"][window - 1 :],
                roll,
                color="tab:orange",
                alpha=0.7,
                lw=1,
                label=f"training episodes (mean of {window})",
            )
            if train_ax is not ax:
                train_ax.set_ylabel("training return (training reward)", color="tab:orange")
        if ev:
            ax.plot(
                ev["env_steps"],
                ev[key],
                "o-",
                color="tab:blue",
                lw=2,
                label=f"agent, held-out seeds (n={teleop.get('eval_episodes', '?')})",
            )
        ax.axhline(
            tele,
            color="grey",
            ls="--",
            lw=1,
            label=f"teleoperation (n={teleop.get('episodes', '?')})",
        )
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_formatter(kilo)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=7)
    axes[0].set_ylim(-0.02, 1.02)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


__all__ = ["CurveCallback", "held_out", "plot_curve"]
