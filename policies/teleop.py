"""Reference teleoperation policy: the user's twist through damped least squares.

Works on the observations of ``JacoTeleop-v0`` and ``JacoSharedAutonomy-v0`` (Dict
with ``observation`` = robot state, ``user_command`` = ``COMMAND_LAYOUT`` vector) and
answers the stable-baselines3 ``predict`` signature, so one evaluation loop serves it,
the NMPC and learned assistants. It is pure teleoperation: no assistance.
"""

from __future__ import annotations

import numpy as np

from jaco_env.kinematics import jacobian
from jaco_env.robot import STATE_LAYOUT, JacoRobot, home_error, load_model
from jaco_env.users.joystick import COMMAND_LAYOUT


def scale_to_limits(qdot: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Scale a joint-velocity vector uniformly so each entry is within ``+-limit``
    (keeps the direction of the EE motion, unlike per-joint clipping)."""
    ratio = float(np.max(np.abs(qdot) / limit))
    return qdot / ratio if ratio > 1.0 else qdot


class TeleopPolicy:
    """``qdot = J^T (J J^T + damping^2 I)^-1 twist``, plus homing on request.

    Args:
        damping: DLS damping lambda (m-equivalent); larger is more robust near
            singularities and less exact.
        home_gain_per_s: proportional gain of the joint-space homing motion (1/s).
        joint_vel_limit: per-joint speed limits (rad/s); read from the model if None.
        finger_vel_limit: finger speed limit (rad/s); read from the model if None.
        joint_limited: which arm joints have position limits (no wrap when homing);
            read from the model if None.
    """

    def __init__(
        self,
        damping: float = 0.05,
        home_gain_per_s: float = 1.5,
        joint_vel_limit: np.ndarray | None = None,
        finger_vel_limit: float | None = None,
        joint_limited: np.ndarray | None = None,
    ):
        if joint_vel_limit is None or finger_vel_limit is None or joint_limited is None:
            import mujoco

            model = load_model()
            robot = JacoRobot(model, mujoco.MjData(model))
            joint_vel_limit = robot.joint_vel_high if joint_vel_limit is None else joint_vel_limit
            if finger_vel_limit is None:
                finger_vel_limit = robot.finger_vel_high
            joint_limited = robot.joint_limited if joint_limited is None else joint_limited
        self.damping = float(damping)
        self.home_gain_per_s = float(home_gain_per_s)
        self.joint_vel_limit = np.asarray(joint_vel_limit, dtype=float)
        self.finger_vel_limit = float(finger_vel_limit)
        self.joint_limited = np.asarray(joint_limited, dtype=bool)

    def joint_velocities(
        self, qpos: np.ndarray, twist: np.ndarray, finger_vel: float, home: bool
    ) -> np.ndarray:
        """Action (7,) = joint velocities (rad/s) and finger velocity for one state."""
        if home:
            qdot = self.home_gain_per_s * home_error(qpos, self.joint_limited)
            finger = 0.0
        else:
            jac = jacobian(qpos)
            lam2 = self.damping**2
            qdot = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), twist)
            finger = float(np.clip(finger_vel, -self.finger_vel_limit, self.finger_vel_limit))
        return np.append(scale_to_limits(qdot, self.joint_vel_limit), finger)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3-style prediction on one observation or a batch (vector env).

        Returns:
            ``(action, state)``: action (7,) or (n, 7) float32; ``state`` is passed
            through (the policy is stateless).
        """
        robot = np.asarray(observation["observation"], dtype=float)
        cmd = np.asarray(observation["user_command"], dtype=float)
        single = robot.ndim == 1
        robot, cmd = np.atleast_2d(robot), np.atleast_2d(cmd)
        actions = np.stack(
            [
                self.joint_velocities(
                    r[STATE_LAYOUT["qpos"]],
                    c[COMMAND_LAYOUT["twist"]],
                    float(c[COMMAND_LAYOUT["finger_vel"]][0]),
                    bool(c[COMMAND_LAYOUT["home_request"]][0] > 0.5),
                )
                for r, c in zip(robot, cmd, strict=True)
            ]
        ).astype(np.float32)
        return (actions[0] if single else actions), state


__all__ = ["TeleopPolicy", "scale_to_limits"]
