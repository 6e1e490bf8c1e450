"""Dict observations of the Jaco environments as flat feature vectors for learners.

Two pieces, shared by the imitation MLP (``policies.learning.mlp``) and the SB3 adapters
(``policies.learning.residual``, ``policies.learning.learned``):

- :func:`flatten_dict_obs` concatenates the entries of a Dict observation in a given
  key order, for one observation or a batch; with the keys in the order of the
  Dict space it equals Gymnasium's ``FlattenObservation``.
- :func:`goal_features` derives goal-relative features from the robot state and
  the goal poses of the observation (``desired_goal`` and/or ``candidate_goals``):
  per goal the position error (goal - EE, m, base frame) and the thesis quaternion
  error (``jaco_env.kinematics.quat_error_batch``, same hemisphere). They make
  reaching nearly linear in the features, which a small MLP learns from far fewer
  samples than raw poses. With ``scales`` the same errors are squashed,
  ``tanh(error / scale)``: "fine" features that resolve the last millimetres and
  degrees (standardised raw errors span the whole workspace, so near the goal they
  differ from zero by a few hundredths).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from jaco_env.kinematics import quat_error_batch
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


def goal_features(
    obs: Mapping[str, np.ndarray],
    batch: bool,
    keys: Sequence[str] = GOAL_KEYS,
    scales: tuple[float, float] | None = None,
) -> np.ndarray:
    """Goal-relative features (see the module docstring) of one observation or a batch,
    for the goal keys among ``keys`` present in ``obs``.

    Args:
        obs: Dict observation (or batch).
        batch: whether ``obs`` has a leading batch dimension.
        keys: goal keys to use, in this order.
        scales: ``(position m, quaternion error)``: return ``tanh(error / scale)``
            instead of the raw errors (None: raw).

    Returns:
        (F,) or (B, F) float64, 6 entries per goal pose (position error, quaternion
        error); empty when the observation has no goal key.
    """
    if not batch:
        return _goal_features_one(obs, keys, scales)
    state = np.asarray(obs["observation"], dtype=np.float64)
    ee_pos = state[:, None, _EE_POS]
    ee_quat = state[:, None, _EE_QUAT]
    parts = []
    for key in keys:
        if key not in GOAL_KEYS or key not in obs:
            continue
        goals = np.asarray(obs[key], dtype=np.float64).reshape(state.shape[0], -1, 7)
        pos = (goals[..., :3] - ee_pos).reshape(state.shape[0], -1)
        rot = quat_error_batch(goals[..., 3:7], ee_quat).reshape(state.shape[0], -1)
        if scales is not None:
            pos, rot = np.tanh(pos / scales[0]), np.tanh(rot / scales[1])
        parts += [pos, rot]
    return np.concatenate(parts, axis=1) if parts else np.zeros((state.shape[0], 0))


def _goal_features_one(
    obs: Mapping[str, np.ndarray], keys: Sequence[str], scales: tuple[float, float] | None
) -> np.ndarray:
    """:func:`goal_features` of one observation in plain floats (a few microseconds
    where the vectorised path's small numpy calls cost tens: a learner's step); the
    quaternion error is ``quat_error_batch`` written out, term for term."""
    state = np.asarray(obs["observation"], dtype=np.float64)
    ex, ey, ez = state[_EE_POS].tolist()
    qw, qx, qy, qz = state[_EE_QUAT].tolist()
    out: list[float] = []
    for key in keys:
        if key not in GOAL_KEYS or key not in obs:
            continue
        goals = np.asarray(obs[key], dtype=np.float64).reshape(-1, 7).tolist()
        pos: list[float] = []
        rot: list[float] = []
        for gx, gy, gz, w1, x1, y1, z1 in goals:
            pos += [gx - ex, gy - ey, gz - ez]
            s = -1.0 if w1 * qw + x1 * qx + y1 * qy + z1 * qz < 0.0 else 1.0
            w2, x2, y2, z2 = s * qw, s * qx, s * qy, s * qz
            rot += [
                w1 * x2 - w2 * x1 - (y1 * z2 - z1 * y2),
                w1 * y2 - w2 * y1 - (z1 * x2 - x1 * z2),
                w1 * z2 - w2 * z1 - (x1 * y2 - y1 * x2),
            ]
        out += (
            pos + rot
            if scales is None
            else [
                *(math.tanh(v / scales[0]) for v in pos),
                *(math.tanh(v / scales[1]) for v in rot),
            ]
        )
    return np.array(out, dtype=np.float64)


def goal_feature_scales(
    shapes: Mapping[str, Sequence[int]], scales: tuple[float, float], keys: Sequence[str]
) -> np.ndarray:
    """Per-entry divisors matching :func:`goal_features`' layout for observation entry
    shapes ``shapes``: ``scales[0]`` on position errors, ``scales[1]`` on quaternion
    errors (so ``tanh(goal_features(obs) / goal_feature_scales(...))`` equals
    ``goal_features(obs, scales=scales)``)."""
    parts = []
    for key in keys:
        if key not in GOAL_KEYS or key not in shapes:
            continue
        n = int(np.prod(shapes[key])) // 7
        parts += [np.full(3 * n, float(scales[0])), np.full(3 * n, float(scales[1]))]
    return np.concatenate(parts) if parts else np.zeros(0)


__all__ = [
    "GOAL_KEYS",
    "flatten_dict_obs",
    "goal_feature_scales",
    "goal_features",
    "is_batch",
    "state_columns",
]
