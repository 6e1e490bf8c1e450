"""Joint-space homing on the joystick's home request, the one implementation that
every policy (DLS teleoperation, the NMPC, the shared-autonomy policies) uses."""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from jaco_env.kinematics import jacobian, speed_filter
from jaco_env.robot import SCENE_XML, JacoRobot, home_error, load_model

__all__ = [
    "HOMING_EE_ANGULAR_SPEED_RADPS",
    "HOMING_EE_SPEED_MPS",
    "Homing",
    "model_joint_limits",
]


@functools.lru_cache(maxsize=8)
def model_joint_limits(scene_xml: str = str(SCENE_XML)) -> tuple[np.ndarray, ...]:
    """``(joint_vel_low, joint_vel_high, joint_limited)`` of the arm in ``scene_xml``,
    read from the actuators and joints once per scene (read-only arrays)."""
    model = load_model(scene_xml)
    robot = JacoRobot(model, mujoco.MjData(model))
    out = (
        robot.joint_vel_low.copy(),
        robot.joint_vel_high.copy(),
        np.asarray(robot.joint_limited, dtype=bool).copy(),
    )
    for a in out:
        a.setflags(write=False)
    return out


HOMING_EE_SPEED_MPS = 0.9 * 0.4
"""EE linear speed limit of the homing motion (m/s): the envs' 0.4 m/s safety limit with
the margin of the NMPC's command filter (``NMPCConfig.speed_filter_margin``) for the
servos' lag."""
HOMING_EE_ANGULAR_SPEED_RADPS = 0.9 * 0.8
"""EE angular speed limit of the homing motion (rad/s), the NMPC's, with the same margin."""


class Homing:
    """``qdot = gain (q_home - q)``, wrapped on the continuous joints and scaled down
    uniformly (direction kept) into the joint velocity bounds and then into the EE
    speed limits (through the analytic Jacobian, as the NMPC filters its command).

    Args:
        gain_per_s: proportional gain (1/s).
        joint_vel_low: lower joint velocity bounds (6,), rad/s; the actuators' if None.
        joint_vel_high: upper joint velocity bounds (6,), rad/s; the actuators' if None.
        joint_limited: which joints have position limits (no wrap); the model's if None.
        ee_speed_max_mps: EE linear speed limit (m/s); None: none.
        ee_angular_speed_max_radps: EE angular speed limit (rad/s); None: none.
        max_velocity_change_radps: largest change of each joint's command from its
            measured velocity in one call (rad/s: an acceleration limit times the
            control period), when :meth:`command` is given the velocities; None: none.
            A jump from a fast motion into the homing direction would overshoot the EE
            speed limit in the servos' transient (the soak measured 0.44 m/s).
    """

    def __init__(
        self,
        gain_per_s: float = 1.5,
        joint_vel_low: np.ndarray | None = None,
        joint_vel_high: np.ndarray | None = None,
        joint_limited: np.ndarray | None = None,
        ee_speed_max_mps: float | None = HOMING_EE_SPEED_MPS,
        ee_angular_speed_max_radps: float | None = HOMING_EE_ANGULAR_SPEED_RADPS,
        max_velocity_change_radps: float | None = None,
    ):
        low, high, limited = model_joint_limits()
        self.gain_per_s = float(gain_per_s)
        self.joint_vel_low = np.asarray(low if joint_vel_low is None else joint_vel_low, float)
        self.joint_vel_high = np.asarray(high if joint_vel_high is None else joint_vel_high, float)
        self.joint_limited = np.asarray(limited if joint_limited is None else joint_limited, bool)
        if np.any(self.joint_vel_low >= 0) or np.any(self.joint_vel_high <= 0):
            raise ValueError("joint velocity bounds must have low < 0 < high")
        for name, lim in (
            ("ee_speed_max_mps", ee_speed_max_mps),
            ("ee_angular_speed_max_radps", ee_angular_speed_max_radps),
            ("max_velocity_change_radps", max_velocity_change_radps),
        ):
            if lim is not None and not lim > 0:
                raise ValueError(f"{name} must be positive or None, got {lim}")
        self.ee_speed_max_mps = ee_speed_max_mps
        self.ee_angular_speed_max_radps = ee_angular_speed_max_radps
        self.max_velocity_change_radps = max_velocity_change_radps

    def command(self, qpos, qvel=None) -> np.ndarray:
        """Joint velocities (6,), rad/s, toward the Kinova home pose from ``qpos``; with
        the measured joint velocities ``qvel`` (6,) and ``max_velocity_change_radps``,
        each joint's command moves from its velocity by at most that much."""
        u = self.gain_per_s * home_error(qpos, self.joint_limited)
        hi = np.where(u >= 0, self.joint_vel_high, -self.joint_vel_low)
        scale = float(np.max(np.abs(u) / hi))
        if scale > 1.0:
            u = u / scale
        u = np.clip(u, self.joint_vel_low, self.joint_vel_high)
        step = self.max_velocity_change_radps
        if step is not None and qvel is not None:
            v = np.asarray(qvel, dtype=float)
            u = np.clip(np.clip(u, v - step, v + step), self.joint_vel_low, self.joint_vel_high)
        if self.ee_speed_max_mps is not None or self.ee_angular_speed_max_radps is not None:
            jac_t = np.asarray(jacobian(np.asarray(qpos, dtype=float))).T
            speed_filter(u, jac_t, self.ee_speed_max_mps, self.ee_angular_speed_max_radps)
        return u
