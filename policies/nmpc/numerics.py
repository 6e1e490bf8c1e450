"""Small numeric pieces of the RTI step: the input check, the matrices that shift the
warm start by one control period, and the EE speed filter of the applied command
(``jaco_env.kinematics.speed_filter``, which the joint-space homing shares)."""

from __future__ import annotations

import math

import numpy as np

from jaco_env.kinematics import ground_filter, speed_filter, speed_filter_lagging

__all__ = [
    "finite",
    "ground_filter",
    "shift_matrices",
    "speed_filter",
    "speed_filter_lagging",
]


def finite(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape`` (a same-size array is reshaped).

    Raises:
        ValueError: another size, or NaN / inf entries (the message names ``name``).
    """
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        arr = arr.reshape(shape) if arr.size == math.prod(shape) else arr
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {np.shape(value)}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf: {arr}")
    return arr


def shift_matrices(horizon: int, control_dt_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear-interpolation matrices ``(S_x (N+1, N+1), S_u (N, N))`` that advance the
    state and control guesses by ``control_dt_s`` on a grid of ``ts_s`` (the last node
    is repeated)."""
    m = control_dt_s / ts_s

    def mat(n):
        s = np.zeros((n, n))
        for k in range(n):
            t = min(k + m, n - 1)
            j = math.floor(t)
            a = t - j
            s[k, j] += 1 - a
            if a > 0:
                s[k, j + 1] += a
        return s

    return mat(horizon + 1), mat(horizon)
