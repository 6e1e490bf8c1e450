"""Dict observations of the Jaco environments as flat feature vectors for learners.

Two pieces, shared by the imitation MLP (``policies.imitation``) and the SB3
adapters (``policies.residual``, ``policies.learned``):

- :func:`flatten_dict_obs` concatenates the entries of a Dict observation in a given
  key order, for one observation or a batch; with the keys in the order of the
  Dict space it equals Gymnasium's ``FlattenObservation``.
- :func:`goal_features` derives goal-relative features from the robot state and
  the goal poses of the observation (``desired_goal`` and/or ``candidate_goals``):
  per goal the position error (goal - EE, m, base frame) and the thesis quaternion
  error (eq. 3.4, same hemisphere). They make reaching nearly linear in the features,
  which a small MLP learns from far fewer samples than raw poses.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from jaco_env.robot import STATE_DIM, STATE_LAYOUT

#: Observation keys that hold goal poses (position m + quaternion w first).
GOAL_KEYS = ("desired_goal", "candidate_goals")

_EE_POS = STATE_LAYOUT["ee_pos"]
_EE_QUAT = STATE_LAYOUT["ee_quat"]


def is_batch(obs: Mapping[str, np.ndarray], shapes: Mapping[str, Sequence[int]]) -> bool:
    """Whether ``obs`` carries a leading batch dimension, judged on its first key."""
    key = next(iter(shapes))
    return np.ndim(obs[key]) == len(shapes[key]) + 1


def flatten_dict_obs(
    obs: Mapping[str, np.ndarray],
    shapes: Mapping[str, Sequence[int]],
    columns: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Concatenate ``obs[k]`` for ``k`` in ``shapes`` (in that order) per sample.

    Args:
        obs: one observation (entries of the shapes in ``shapes``) or a batch (one
            more leading dimension).
        shapes: ordered mapping key -> per-sample shape.
        columns: optional key -> indices of the flattened entry to keep.

    Returns:
        (D,) for one observation or (B, D) for a batch, float64.
    """
    batch = is_batch(obs, shapes)
    lead = (np.shape(obs[next(iter(shapes))])[0],) if batch else ()
    parts = []
    for k in shapes:
        x = np.asarray(obs[k], dtype=np.float64).reshape(*lead, -1)
        if columns is not None and k in columns:
            x = x[..., columns[k]]
        parts.append(x)
    return np.concatenate(parts, axis=-1)


def state_columns(entries: Sequence[str]) -> np.ndarray:
    """Indices of the robot-state vector covered by ``STATE_LAYOUT`` entries."""
    unknown = set(entries) - set(STATE_LAYOUT)
    if unknown:
        raise ValueError(f"unknown state entries {sorted(unknown)}; known: {list(STATE_LAYOUT)}")
    return np.concatenate([np.arange(STATE_DIM)[STATE_LAYOUT[e]] for e in entries])


def quat_error_batch(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Thesis quaternion error ``w1 v2 - w2 v1 - v1 x v2`` on (..., 4) arrays (w first),
    with ``q`` flipped to the hemisphere of ``q_ref`` so that it is sign-invariant."""
    sign = np.where(np.sum(q_ref * q, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    q = q * sign
    w1, v1 = q_ref[..., :1], q_ref[..., 1:]
    w2, v2 = q[..., :1], q[..., 1:]
    return w1 * v2 - w2 * v1 - np.cross(v1, v2)


def goal_features(
    obs: Mapping[str, np.ndarray], batch: bool, keys: Sequence[str] = GOAL_KEYS
) -> np.ndarray:
    """Goal-relative features (see the module docstring) of one observation or a batch,
    for the goal keys among ``keys`` present in ``obs``.

    Returns:
        (F,) or (B, F) float64, 6 entries per goal pose (position error, quaternion
        error); empty when the observation has no goal key.
    """
    state = np.asarray(obs["observation"], dtype=np.float64)
    state = state if batch else state[None]
    ee_pos = state[:, None, _EE_POS]
    ee_quat = state[:, None, _EE_QUAT]
    parts = []
    for key in keys:
        if key not in GOAL_KEYS or key not in obs:
            continue
        goals = np.asarray(obs[key], dtype=np.float64).reshape(state.shape[0], -1, 7)
        parts.append((goals[..., :3] - ee_pos).reshape(state.shape[0], -1))
        parts.append(quat_error_batch(goals[..., 3:7], ee_quat).reshape(state.shape[0], -1))
    out = np.concatenate(parts, axis=1) if parts else np.zeros((state.shape[0], 0))
    return out if batch else out[0]


__all__ = [
    "GOAL_KEYS",
    "flatten_dict_obs",
    "goal_features",
    "is_batch",
    "quat_error_batch",
    "state_columns",
]
