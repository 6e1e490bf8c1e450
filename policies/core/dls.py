"""Reference teleoperation policy (``policies.teleop.TeleopPolicy``): the user's twist
through damped least squares, plus homing on request; and the damped least squares and
the uniform scaling into the joint speed limits it is made of, which the residual
agent's assist uses too.

The policy works on the observations of ``JacoTeleop-v0`` and ``JacoSharedAutonomy-v0``
(Dict with ``observation`` = robot state, ``user_command`` = ``COMMAND_LAYOUT`` vector)
and answers the stable-baselines3 ``predict`` signature, so one evaluation loop serves
it, the NMPC and learned assistants. It is pure teleoperation: no assistance.
"""

from __future__ import annotations

import numpy as np

from jaco_env.kinematics import damped_least_squares, jacobian
from jaco_env.robot import STATE_LAYOUT, JacoRobot, load_model
from jaco_env.users.joystick import COMMAND_LAYOUT
from policies.core.homing import Homing, model_joint_limits
from policies.core.observation import finite_entry
from policies.core.policy import Policy


def scale_to_limits(qdot: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Scale a joint-velocity vector uniformly so each entry is within ``+-limit``
    (keeps the direction of the EE motion, unlike per-joint clipping)."""
    ratio = float(np.max(np.abs(qdot) / limit))
    return qdot / ratio if ratio > 1.0 else qdot


class TeleopPolicy(Policy):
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
        _, vel_high, limited = model_joint_limits()
        if finger_vel_limit is None:
            import mujoco

            model = load_model()
            finger_vel_limit = JacoRobot(model, mujoco.MjData(model)).finger_vel_high
        self.damping = float(damping)
        self.joint_vel_limit = np.asarray(
            vel_high if joint_vel_limit is None else joint_vel_limit, dtype=float
        )
        self.finger_vel_limit = float(finger_vel_limit)
        self.joint_limited = np.asarray(
            limited if joint_limited is None else joint_limited, dtype=bool
        )
        self.homing = Homing(
            home_gain_per_s, -self.joint_vel_limit, self.joint_vel_limit, self.joint_limited
        )
        """Joint-space homing on the home request (the symmetric speed limits)."""

    @property
    def home_gain_per_s(self) -> float:
        """Proportional gain of the homing motion (1/s)."""
        return self.homing.gain_per_s

    def joint_velocities(
        self, qpos: np.ndarray, twist: np.ndarray, finger_vel: float, home: bool
    ) -> np.ndarray:
        """Action (7,) = joint velocities (rad/s) and finger velocity for one state."""
        if home:
            return np.append(self.homing.command(qpos), 0.0)
        qdot = damped_least_squares(jacobian(qpos), twist, self.damping)
        finger = float(np.clip(finger_vel, -self.finger_vel_limit, self.finger_vel_limit))
        return np.append(scale_to_limits(qdot, self.joint_vel_limit), finger)

    #: The action is a function of the observation (one observation or a batch).
    stateful = False

    def _predict(self, observation, deterministic):
        r = finite_entry(observation, "observation")
        c = finite_entry(observation, "user_command")
        return self.joint_velocities(
            r[STATE_LAYOUT["qpos"]],
            c[COMMAND_LAYOUT["twist"]],
            float(c[COMMAND_LAYOUT["finger_vel"]][0]),
            bool(c[COMMAND_LAYOUT["home_request"]][0] > 0.5),
        )


__all__ = ["TeleopPolicy", "damped_least_squares", "scale_to_limits"]
