"""A fingerprint of the environments' behaviour: the SHA-256 of the observations,
rewards, termination flags and ``info`` of seeded random-action episodes in six
environments (the five ids and the shared-autonomy pick-up).

Refactors that must not change behaviour print the same digests before and after::

    python -m benchmarks.behaviour_hash            # 150 steps per env, seed 0
    python -m benchmarks.behaviour_hash --steps 300 --seed 7
"""

from __future__ import annotations

import argparse
import hashlib
from collections.abc import Mapping

import gymnasium as gym
import numpy as np

import jaco_env  # noqa: F401  (registers the ids)

#: The environments fingerprinted: (label, id, keyword arguments).
CASES: tuple[tuple[str, str, dict], ...] = (
    ("reach", "JacoReach-v0", {}),
    ("reach_position", "JacoReachPosition-v0", {}),
    ("teleop", "JacoTeleop-v0", {}),
    ("shared_autonomy", "JacoSharedAutonomy-v0", {}),
    ("pickup", "JacoPickUp-v0", {}),
    ("shared_autonomy_pickup", "JacoSharedAutonomy-v0", {"task": "pickup"}),
)


def _feed(h, value) -> None:
    """Hash ``value`` with its structure (dict keys sorted, arrays by dtype, shape and
    bytes)."""
    if isinstance(value, Mapping):
        for k in sorted(value, key=str):
            h.update(f"<{k}>".encode())
            _feed(h, value[k])
    elif isinstance(value, list | tuple):
        h.update(f"[{len(value)}".encode())
        for v in value:
            _feed(h, v)
    elif isinstance(value, np.ndarray | np.generic | float | int | bool):
        a = np.asarray(value)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    else:
        h.update(repr(value).encode())


def digest(env_id: str, kwargs: dict, steps: int, seed: int) -> str:
    """SHA-256 of ``steps`` random-action steps of ``env_id`` (reset with ``seed``,
    actions from ``np.random.default_rng(seed)``, reset again on an episode's end)."""
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    obs, info = env.reset(seed=seed)
    _feed(h, (obs, info))
    low, high = env.action_space.low, env.action_space.high
    for _ in range(steps):
        action = rng.uniform(low, high).astype(env.action_space.dtype)
        obs, reward, terminated, truncated, info = env.step(action)
        _feed(h, (obs, float(reward), bool(terminated), bool(truncated), info))
        if terminated or truncated:
            obs, info = env.reset()
            _feed(h, (obs, info))
    env.close()
    return h.hexdigest()


def main(argv: list[str] | None = None) -> dict[str, str]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=150, help="random steps per env")
    parser.add_argument("--seed", type=int, default=0, help="reset and action seed")
    args = parser.parse_args(argv)
    out = {}
    for label, env_id, kwargs in CASES:
        out[label] = digest(env_id, kwargs, args.steps, args.seed)
        print(f"{label:24s} {out[label]}")
    return out


if __name__ == "__main__":
    main()
