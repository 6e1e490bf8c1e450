"""Closed-loop evaluation of any policy with the stable-baselines3 ``predict``
protocol: success, wrong-goal rate, final error and the time of one ``predict``."""

from __future__ import annotations

import math
import time

import numpy as np


def evaluate(env, policy, episodes: int, seed: int = 0, max_steps: int | None = None) -> dict:
    """Closed-loop evaluation; an episode succeeds if ``info["is_success"]`` holds at
    its last step (the goal reached and kept, or the episode ended on success).

    Args:
        env: Gymnasium env (with its time limit, or give ``max_steps``).
        policy: object with SB3 ``predict``.
        episodes: number of episodes; episode ``i`` is reset with ``seed + i``.
        seed: first reset seed.
        max_steps: optional cap on steps per episode.

    Returns:
        ``success_rate``, ``wrong_goal_rate``, ``final_position_error_m`` (mean),
        ``steps`` (total) and ``predict_ms`` (mean time of one ``predict`` call).
    """
    successes, wrong, errors = [], [], []
    predict_s, n_steps = 0.0, 0
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        start = np.ones(1, dtype=bool)
        done, k = False, 0
        while not done:
            t0 = time.perf_counter()
            action, _ = policy.predict(obs, episode_start=start, deterministic=True)
            predict_s += time.perf_counter() - t0
            start = np.zeros(1, dtype=bool)
            obs, _, terminated, truncated, info = env.step(action)
            k += 1
            done = terminated or truncated or (max_steps is not None and k >= max_steps)
        n_steps += k
        successes.append(bool(info.get("is_success", False)))
        wrong.append(bool(info.get("is_wrong_goal", False)))
        errors.append(float(info.get("position_error_m", math.nan)))
    return {
        "success_rate": float(np.mean(successes)),
        "wrong_goal_rate": float(np.mean(wrong)),
        "final_position_error_m": float(np.nanmean(errors)),
        "steps": n_steps,
        "predict_ms": 1e3 * predict_s / max(n_steps, 1),
    }


__all__ = ["evaluate"]
