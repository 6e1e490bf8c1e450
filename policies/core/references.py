"""Pose references of the controllers: the goal-free hold pose of teleoperation and
the pre-grasp approach funnel of autonomous reaching (one implementation each)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import quat_angle, quat_z_axis
from jaco_env.users.joystick import Mode

__all__ = ["ApproachConfig", "HoldReference", "approach_target", "approach_targets"]


class HoldReference:
    """Goal-free pose reference of teleoperation: the EE pose latched at the first call
    and at every joystick mode change, with the part the user drives in that mode
    following the measured EE (position in mode 1, orientation in mode 2), so the
    NMPC holds the other part still (thesis section 5.2)."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        """Forget the latched pose (the next call latches the measured one)."""
        self._pose: np.ndarray | None = None
        self._mode: int | None = None

    def __call__(self, ee_pos, ee_quat, mode: int) -> np.ndarray:
        """The hold pose (7,) for the user's joystick ``mode`` (1, 2 or 3)."""
        if self._pose is None or mode != self._mode:
            self._pose = np.concatenate([ee_pos, ee_quat])
            self._mode = mode
        pose = self._pose.copy()
        if mode == Mode.POSITION:
            pose[:3] = ee_pos
        elif mode == Mode.ORIENTATION:
            pose[3:7] = ee_quat
        return pose


@dataclass(frozen=True)
class ApproachConfig:
    """Pre-grasp funnel: the hand aims at a point behind the grasp along its approach
    axis until it is aligned, so it does not hit the object with its side."""

    distance_m: float = 0.1
    """Pre-grasp offset along the grasp's approach axis when far from aligned (m);
    0 disables the funnel."""
    lateral_tolerance_m: float = 0.05
    """Lateral distance from the approach axis at which the full offset applies (m)."""
    angle_tolerance_rad: float = 0.3
    """Orientation error at which the full offset applies (rad); ``inf`` ignores the
    orientation."""

    def __post_init__(self):
        if self.distance_m < 0:
            raise ValueError(f"distance_m must be >= 0, got {self.distance_m}")
        if not (self.lateral_tolerance_m > 0 and self.angle_tolerance_rad > 0):
            raise ValueError("lateral_tolerance_m and angle_tolerance_rad must be positive")


def approach_targets(ee_pos, ee_quat, goals, config: ApproachConfig) -> np.ndarray:
    """Reach targets (n, 7) toward each grasp pose of ``goals`` (n, 7).

    The position is ``p_goal - d z_goal`` with ``d = distance_m * min(1, max(lateral /
    lateral_tolerance_m, angle / angle_tolerance_rad))``: it slides onto the grasp as
    the hand lines up with the approach axis and the grasp orientation.
    """
    goals = np.asarray(goals, dtype=float).reshape(-1, 7)
    if config.distance_m <= 0:
        return goals.copy()
    z_goal = quat_z_axis(goals[:, 3:7])
    e = np.asarray(ee_pos, dtype=float) - goals[:, :3]
    along = np.sum(e * z_goal, axis=1, keepdims=True)
    lateral = np.linalg.norm(e - along * z_goal, axis=1)
    angle = quat_angle(goals[:, 3:7], np.broadcast_to(np.asarray(ee_quat, float), (len(goals), 4)))
    scale = np.minimum(
        1.0, np.maximum(lateral / config.lateral_tolerance_m, angle / config.angle_tolerance_rad)
    )
    targets = goals.copy()
    targets[:, :3] = goals[:, :3] - config.distance_m * scale[:, None] * z_goal
    return targets


def approach_target(ee_pos, ee_quat, goal, config: ApproachConfig) -> np.ndarray:
    """:func:`approach_targets` for one grasp pose ``goal`` (7,); returns (7,)."""
    return approach_targets(ee_pos, ee_quat, np.asarray(goal, dtype=float)[None], config)[0]
