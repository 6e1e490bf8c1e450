"""Grasp poses in the environments' convention, and how to score them.

The environments' goal (``desired_goal``) is position + quaternion (w first) of the
hand frame in the robot base frame: hand z = the approach direction (horizontal for a
side grasp, pointing away from the arm's axis), hand y = up, hand x = y x z along the
closing line of the fingers.

The grasp method's frame, after the thesis's 180 degrees about z, has z' along the
closing line and y' along the object's axis (up), x' = y' x z'. The two frames share
the axis (y) and are a quarter turn apart about it:

    hand x = -z',  hand y = y',  hand z = x',  i.e.  R_hand = R' @ R_y(+90 deg).

A two-contact grasp does not say which contact is which, nor which way along the
axis is up, so the conversion picks the hand y pointing up and the approach pointing
away from the arm; errors are scored up to the 180-degree flip about the closing axis.
"""

from __future__ import annotations

import mujoco
import numpy as np

from jaco_env.kinematics import mat_to_quat, quat_angle

#: R_y(+90 deg): method frame (after the thesis's flip) -> the environments' hand frame.
METHOD_TO_HAND = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
#: 180 degrees about the hand's x axis (the closing line): the symmetric grasp.
FLIP_ABOUT_CLOSING = np.diag([1.0, -1.0, -1.0])
#: The environments' grasp-height floor above the table (m), for finger clearance
#: (``Workspace.min_grasp_height_m``).
MIN_GRASP_HEIGHT_M = 0.07


def hand_rotation(method_rotation: np.ndarray, position: np.ndarray, up=(0.0, 0.0, 1.0)):
    """The hand rotation (3, 3) in the base frame of a method-frame rotation (already
    in the base frame), with hand y up and the approach pointing away from the arm's
    axis (the base frame's z)."""
    r = np.asarray(method_rotation, dtype=float) @ METHOD_TO_HAND
    if r[:, 1] @ np.asarray(up, dtype=float) < 0:
        r = r @ FLIP_ABOUT_CLOSING
    radial = np.array([position[0], position[1], 0.0])
    if np.linalg.norm(radial) > 1e-9 and r[:, 2] @ radial < 0:
        r = r @ np.diag([-1.0, 1.0, -1.0])  # the contacts swapped: 180 deg about hand y
    return r


def env_goal(
    position: np.ndarray,
    method_rotation: np.ndarray,
    min_height_m: float = MIN_GRASP_HEIGHT_M,
) -> np.ndarray:
    """Goal (7,) = position + quaternion (w first, w >= 0) in the environments'
    convention from a base-frame grasp point and method-frame rotation; the height is
    raised to ``min_height_m`` as the environments do."""
    p = np.array(position, dtype=float)
    p[2] = max(p[2], min_height_m)
    return np.concatenate([p, mat_to_quat(hand_rotation(method_rotation, p))])


def quat_to_mat(quat) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (w, x, y, z) (MuJoCo's own)."""
    q = np.asarray(quat, dtype=float)
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, q / np.linalg.norm(q))
    return out.reshape(3, 3)


def grasp_errors(goal: np.ndarray, true_goal: np.ndarray) -> tuple[float, float]:
    """Position error (m) and orientation error (rad) of a goal (7,) against the true
    one, the orientation taken as the smaller over the flip about the closing axis."""
    goal = np.asarray(goal, dtype=float)
    true_goal = np.asarray(true_goal, dtype=float)
    pos = float(np.linalg.norm(goal[:3] - true_goal[:3]))
    flipped = mat_to_quat(quat_to_mat(goal[3:7]) @ FLIP_ABOUT_CLOSING)
    ori = min(float(quat_angle(true_goal[3:7], q)) for q in (goal[3:7], flipped))
    return pos, ori


__all__ = [
    "FLIP_ABOUT_CLOSING",
    "METHOD_TO_HAND",
    "MIN_GRASP_HEIGHT_M",
    "env_goal",
    "grasp_errors",
    "hand_rotation",
    "quat_to_mat",
]
