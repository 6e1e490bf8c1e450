"""The task component of an environment: what the arm has to do with the objects on the
table, and how that is judged.

An environment is a robot, a scene, a task and an operator
(:class:`jaco_env.envs.jaco.JacoEnv`). The task owns its scene variant (``scene_xml``,
``scene_class``), where the objects go and what each one's goal pose is (:meth:`place`),
its own bookkeeping after each physics step (:meth:`update`), and two framings of
success, one per kind of operator (:mod:`jaco_env.operators`):

- **one known target** (no operator, ``JacoReach-v0``, ``JacoPickUp-v0``): the
  observation entries (:meth:`target_spaces`, :meth:`target_obs`), the step's outcome
  (:meth:`target_outcome`), its reward terms (:meth:`target_reward_terms`) and
  ``compute_reward`` for hindsight relabelling;
- **candidates, one of them the user's** (a joystick user, ``JacoTeleop-v0``,
  ``JacoSharedAutonomy-v0``): which candidates are done now (:meth:`candidates_done`;
  the operator turns that into success and wrong goals), the task's entries in the
  observation, ``info`` and the user's view (:meth:`candidate_spaces`,
  :meth:`candidate_obs`, :meth:`candidate_info`, :meth:`user_view_extras`).

The defaults make a pose-reaching task, so a new task overrides only what differs
(``tests/test_tasks.py`` adds one in a single file). A task is bound to one env
(:meth:`bind`) and reads the simulation through it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from jaco_env.envs.scene import TableScene
from jaco_env.robot import SCENE_XML, STATE_EE_POSE


class Task:
    """Base class of the tasks: reach a goal pose per object (module docstring).

    Subclasses set :attr:`name` and override the hooks that differ.
    """

    #: Name of the task (``task=`` of the joystick environments, reports).
    name: ClassVar[str] = "task"
    #: MJCF scene the task runs in (mocap objects by default).
    scene_xml: ClassVar[Path] = SCENE_XML
    #: The :class:`TableScene` (sub)class that places that scene's objects.
    scene_class: ClassVar[type[TableScene]] = TableScene
    #: The objects are free bodies that move (the obstacle rows follow them).
    objects_move: ClassVar[bool] = False
    #: The simulated user must close the hand on the goal (``UserView.grasp``).
    needs_grasp: ClassVar[bool] = False

    env: Any
    """The :class:`jaco_env.envs.jaco.JacoEnv` it is bound to (:meth:`bind`)."""

    def bind(self, env) -> None:
        """Attach the task to ``env`` once its model and robot exist (e.g. to configure
        the compiled model or build trackers)."""
        self.env = env

    # -- reset ---------------------------------------------------------------------
    def place(self, n_objects: int, n_checked: int | None) -> tuple[list[str], np.ndarray]:
        """Place ``n_objects`` objects (randomness from ``env.np_random`` only) and
        return their names and true goal poses (n, 7), the first ``n_checked``
        (None: all) reachable."""
        return self.env.sample_scene(n_objects, n_checked)

    def check_options(self, options: dict | None) -> None:
        """Validate ``reset(options=...)`` before anything moves (ValueError)."""

    def apply_options(self, options: dict | None) -> None:
        """Take ``reset(options=...)`` for the reset under way (after the check)."""

    def clear_options(self) -> None:
        """Drop what :meth:`apply_options` set, once the reset is done."""

    def fixed_obstacles(self) -> np.ndarray | None:
        """Obstacle rows (k, 5) of the scene that are not objects (the drink's person),
        in the last k rows of the observation's ``obstacles`` (``jaco_env.obstacles``);
        None: none."""
        return None

    # -- the step ------------------------------------------------------------------
    def command_fingers(self, finger_command: float) -> float:
        """The finger servo command for the action's finger velocity (rad/s)."""
        return finger_command

    def update(self, dt: float) -> None:
        """The task's bookkeeping once the physics advanced ``dt`` seconds (0 at reset),
        before anything is judged."""

    # -- one known target ----------------------------------------------------------
    def target_spaces(self) -> dict[str, spaces.Space]:
        """Observation entries after ``observation`` for one known target."""
        pose = self.env.pose_space()
        return {"achieved_goal": pose, "desired_goal": pose}

    def target_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Those entries now (the target seen through the goal source)."""
        return {
            "achieved_goal": state[STATE_EE_POSE].copy(),
            "desired_goal": self.env.observed_goal.copy(),
        }

    def target_outcome(self, state: np.ndarray) -> dict[str, Any]:
        """``is_success`` and the errors to the true target after the step."""
        env = self.env
        pos, ori = env.pose_errors(state[STATE_EE_POSE], env.goal)
        return {
            "is_success": pos < env.success_position_m and ori < env.success_orientation_rad,
            "position_error_m": pos,
            "orientation_error_rad": ori,
        }

    def target_reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        """Named reward terms of the step (the reward is their sum): 0 on success, -1
        before, by default."""
        return {"success": 0.0 if outcome["is_success"] else -1.0}

    def target_info(self, state: np.ndarray) -> dict[str, Any]:
        """``info`` entries of the task after the target's names and poses."""
        return {}

    # -- candidates, one of them the user's ----------------------------------------
    def candidate_spaces(self, n: int) -> dict[str, spaces.Space]:
        """Observation entries the task adds for ``n`` candidates."""
        return {}

    def candidate_obs(self) -> dict[str, np.ndarray]:
        """Those entries now."""
        return {}

    def candidates_done(self, state: np.ndarray, errors: tuple[np.ndarray, np.ndarray]) -> list:
        """Per candidate (``env.objects`` order): is it done now? ``errors`` are the
        position (m) and orientation (rad) errors of the EE to every true goal. By
        default: within the env's success tolerances."""
        env = self.env
        pos, ori = errors
        pos_tol, ori_tol = env.success_position_m, env.success_orientation_rad
        pairs = zip(pos.tolist(), ori.tolist(), strict=True)
        return [p < pos_tol and o < ori_tol for p, o in pairs]

    def goal_choices(self) -> list[int] | None:
        """The candidates (indices into ``env.objects``) that can be a joystick user's
        goal at this reset; None: any of them (drawn uniformly either way)."""
        return None

    def candidate_info(self, goal: int) -> dict[str, Any]:
        """``info`` entries of the task for the user's goal (index ``goal``)."""
        return {}

    def user_view_extras(self) -> dict[str, Any]:
        """Fields of the simulated user's :class:`jaco_env.users.core.UserView` the task
        fills (e.g. what the hand holds)."""
        return {}


__all__ = ["Task"]
