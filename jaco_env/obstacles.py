"""The objects on the table as obstacles: one upright capsule per placed object.

Every registered env shows them in its observation (``observation["obstacles"]``), so
a policy that only sees observations (the NMPC expert, the robot's side of a blend, the
safety filter of ``policies.safety``) can keep the arm out of them. The entry is flat,
``(MAX_OBSTACLES * OBSTACLE_DIM,)`` (SB3's dict policies take 1-D entries), row after
row; ``obstacle_array`` gives the rows. A row is ``x, y, z_low, z_high, radius`` in the
base frame (m):
the capsule of radius ``radius`` around the vertical segment from ``(x, y, z_low)`` to
``(x, y, z_high)``; rows past the placed objects are all zero (radius 0: no obstacle).

The capsule of an object covers its world-axis-aligned bounding box in z (from the
table up to its top) and its horizontal extent around the box's centre: for an
upright cylinder its radius, for an upright box its half diagonal, for a tilted or
toppled object the half extents of its bounding box (conservative). The goal object is
among them: a policy that knows its goal lets the hand close around it
(``NMPCExpert.set_obstacles(..., hand=...)``). The positions come from the goal source
in use: the simulation's poses with ground-truth goals (free objects move, so the rows
follow them every step), the perceived grasp points with ``goal_source="camera"`` (an
object the camera did not find is no obstacle the robot knows of).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from gymnasium import spaces

#: Obstacle rows of the observation (the scene has five objects).
MAX_OBSTACLES = 5
#: Entries of a row: capsule axis x, y, its lowest and highest z, radius (m).
OBSTACLE_FIELDS = ("x", "y", "z_low", "z_high", "radius")
OBSTACLE_DIM = len(OBSTACLE_FIELDS)
#: Bound of the observation entries (m): generous physical envelopes, not limits.
_BOUND_M = 3.0


def obstacle_space() -> spaces.Box:
    """The ``obstacles`` entry of the observation space (flat)."""
    low = np.full((MAX_OBSTACLES, OBSTACLE_DIM), -_BOUND_M)
    low[:, 4] = 0.0
    return spaces.Box(low=low.ravel(), high=_BOUND_M, dtype=np.float64)


def obstacle_array(entry) -> np.ndarray:
    """The rows (k, 5) of an ``obstacles`` entry (flat or not), as floats.

    Raises:
        ValueError: its size is not a multiple of ``OBSTACLE_DIM``.
    """
    a = np.asarray(entry, dtype=float)
    if a.size % OBSTACLE_DIM:
        raise ValueError(f"obstacles must hold rows of {OBSTACLE_DIM} values, got shape {a.shape}")
    return a.reshape(-1, OBSTACLE_DIM)


class ObjectCapsules:
    """Capsules of the scene's objects, computed from their geoms' world poses.

    Args:
        model: the compiled scene.
        names: the object bodies that may be placed (``scene.OBJECT_NAMES``).
    """

    def __init__(self, model: mujoco.MjModel, names: Sequence[str]):
        self.names = tuple(names)
        geoms, sizes, box, owner = [], [], [], []
        for i, name in enumerate(self.names):
            body = model.body(name).id
            for g in range(model.ngeom):
                if model.geom_bodyid[g] != body:
                    continue
                kind = model.geom_type[g]
                size = model.geom_size[g]
                if kind == mujoco.mjtGeom.mjGEOM_BOX:
                    sizes.append(size.copy())
                    box.append(True)
                elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                    sizes.append(np.array([size[0], size[0], size[1]]))
                    box.append(False)
                else:
                    raise ValueError(f"object {name!r}: geom type {kind} is not a box or cylinder")
                geoms.append(g)
                owner.append(i)
        self._geoms = np.array(geoms)
        self._sizes = np.array(sizes)[:, :, None]
        self._box = np.array(box)
        self._owner = np.array(owner)
        self._first = np.searchsorted(self._owner, np.arange(len(self.names)))
        self._index = {n: i for i, n in enumerate(self.names)}
        self._shape_cache: dict[str, tuple[float, float]] = {}
        for name in self.names:
            i = self._index[name]
            sel = self._owner == i
            gpos = model.geom_pos[self._geoms[sel]]
            half = self._sizes[sel, :, 0]
            top = float(np.max(gpos[:, 2] + half[:, 2]))
            bottom = float(np.min(gpos[:, 2] - half[:, 2]))
            rad = np.where(self._box[sel], np.hypot(half[:, 0], half[:, 1]), half[:, 0])
            rad = rad + np.hypot(gpos[:, 0], gpos[:, 1])
            self._shape_cache[name] = (float(np.max(rad)), top - bottom)

    def upright_shape(self, name: str) -> tuple[float, float]:
        """``(radius, height)`` (m) of the object standing upright."""
        return self._shape_cache[name]

    def from_simulation(self, data: mujoco.MjData, placed: Sequence[str]) -> np.ndarray:
        """Rows for the objects ``placed`` at their simulated poses (MAX_OBSTACLES, 5)."""
        out = np.zeros((MAX_OBSTACLES, OBSTACLE_DIM))
        if not placed:
            return out
        rot = np.abs(data.geom_xmat[self._geoms].reshape(-1, 3, 3))
        half = (rot @ self._sizes)[:, :, 0]  # world AABB half extents of each geom
        pos = data.geom_xpos[self._geoms]
        lo, hi = pos - half, pos + half
        for row, name in enumerate(placed[:MAX_OBSTACLES]):
            i = self._index[name]
            stop = self._first[i + 1] if i + 1 < len(self.names) else len(self._owner)
            sl = slice(self._first[i], stop)
            blo, bhi = lo[sl].min(axis=0), hi[sl].max(axis=0)
            cx, cy = 0.5 * (blo[0] + bhi[0]), 0.5 * (blo[1] + bhi[1])
            ex = np.maximum(np.abs(lo[sl, 0] - cx), np.abs(hi[sl, 0] - cx))
            ey = np.maximum(np.abs(lo[sl, 1] - cy), np.abs(hi[sl, 1] - cy))
            # an upright cylinder is round: its radius, not its box's half diagonal
            upright = rot[sl, 2, 2] > 0.999
            r = np.where(self._box[sl] | ~upright, np.hypot(ex, ey), np.maximum(ex, ey))
            out[row] = (cx, cy, blo[2], bhi[2], float(r.max()))
        return out

    def from_goals(self, placed: Sequence[str], positions: np.ndarray, found) -> np.ndarray:
        """Rows for the objects ``placed`` standing upright on the table (z = 0) under
        the observed grasp points ``positions`` (n, 3+); objects not ``found`` get no
        row (the rows are packed)."""
        out = np.zeros((MAX_OBSTACLES, OBSTACLE_DIM))
        row = 0
        for name, p, ok in zip(placed, positions, found, strict=True):
            if not ok or row >= MAX_OBSTACLES:
                continue
            radius, height = self._shape_cache[name]
            out[row] = (p[0], p[1], 0.0, height, radius)
            row += 1
        return out
