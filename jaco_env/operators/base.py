"""The operator component of an environment: who commands the arm besides the policy,
and who knows the goal.

:class:`Operator` is the interface :class:`jaco_env.envs.jaco.JacoEnv` calls;
:class:`NoOperator` is the plain RL setting (``JacoReach-v0``, ``JacoPickUp-v0``): no
one else commands, the policy is told its one target (the first placed object), and the
task's own reward and success are the env's. :class:`jaco_env.operators.JoystickOperator`
puts a simulated (or real) joystick user in the loop, with a goal among candidates.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.envs.scene import OBJECT_NAMES


class Operator:
    """What an env asks its operator; every hook gets the robot state ``state``."""

    env: Any
    """The :class:`jaco_env.envs.jaco.JacoEnv` it is bound to (:meth:`bind`)."""

    def bind(self, env) -> None:
        """Attach the operator to ``env`` once the model, robot and task exist."""
        self.env = env

    def spaces(self) -> dict[str, spaces.Space]:
        """Observation entries after ``observation`` (the task's included)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Place the scene through the task (``env.task.place``), set ``env.objects``
        and ``env.observed``, and start the episode (randomness from
        ``env.np_random``)."""
        raise NotImplementedError

    def obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The observation entries now."""
        raise NotImplementedError

    def evaluate(self, state: np.ndarray) -> dict[str, Any]:
        """The step's outcome (the first ``info`` entries; ``is_success`` among them)."""
        raise NotImplementedError

    def reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        """Named reward terms of the step."""
        raise NotImplementedError

    def is_terminated(self, outcome: dict[str, Any]) -> bool:
        """Whether the episode ends at this step."""
        return False

    def after_physics(self, state: np.ndarray, terminated: bool) -> None:
        """The operator's turn once the step is scored (must not move the simulation)."""

    def info(self, state: np.ndarray) -> dict[str, Any]:
        """``info`` entries after the outcome."""
        return {}

    def reset_outcome(self, state: np.ndarray) -> tuple[dict[str, Any], dict[str, float]]:
        """Outcome and reward terms ``reset`` reports for the initial state."""
        outcome = self.evaluate(state)
        return outcome, self.reward_terms(state, outcome)


class NoOperator(Operator):
    """No one but the policy commands; the target is the first placed object, whose
    goal the observation shows (``desired_goal``) and the task judges.

    Args:
        n_objects: objects on the table (1-5); only the target must be reachable.
        terminate_on_success: end the episode when the task succeeds.
    """

    def __init__(self, n_objects: int = 3, terminate_on_success: bool = False):
        if isinstance(n_objects, bool) or not isinstance(n_objects, (int, np.integer)):
            raise ValueError(f"n_objects must be an integer in 1..5, got {n_objects!r}")
        if not 1 <= n_objects <= len(OBJECT_NAMES):
            raise ValueError(f"n_objects must be in 1..{len(OBJECT_NAMES)}, got {n_objects}")
        self.n_objects = int(n_objects)
        self.terminate_on_success = bool(terminate_on_success)

    def spaces(self) -> dict[str, spaces.Space]:
        return self.env.task.target_spaces()

    def reset(self) -> None:
        env = self.env
        # Only the target's goal must be reachable; the others are distractors.
        env.objects, poses = env.task.place(self.n_objects, 1)
        env.target_object = env.objects[0]
        env.goal = poses[0]
        env.observed = env.observe_goals(env.objects, poses)

    def obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return self.env.task.target_obs(state)

    def evaluate(self, state: np.ndarray) -> dict[str, Any]:
        return self.env.task.target_outcome(state)

    def reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self.env.task.target_reward_terms(state, outcome)

    def is_terminated(self, outcome: dict[str, Any]) -> bool:
        return bool(self.terminate_on_success and outcome["is_success"])

    def info(self, state: np.ndarray) -> dict[str, Any]:
        env = self.env
        return {
            "target_object": env.target_object,
            "goal_object": env.target_object,
            "true_goal_pose": env.goal.copy(),
            "goal_found": bool(env.observed.found[0]),
            "objects_not_found": env.observed.not_found,
            **env.task.target_info(state),
        }


__all__ = ["NoOperator", "Operator"]
