"""One environment class assembled from parts: the robot and its scene
(:class:`jaco_env.envs.base.JacoBaseEnv`: loading, physics, the action contract, goal
sources, obstacles, safety flags, rendering), a task (:mod:`jaco_env.tasks`: what to do
with the objects and how it is judged) and an operator (:mod:`jaco_env.operators`: who
else commands, who knows the goal).

The registered ids are combinations of parts (:mod:`jaco_env.envs.reach`,
``pickup``, ``teleop``, ``shared_autonomy``); any other combination is one call::

    from jaco_env.envs.jaco import JacoEnv
    from jaco_env.operators import JoystickOperator
    from jaco_env.tasks import PickUpTask

    env = JacoEnv(PickUpTask(), JoystickOperator("noisy", n_goals=3, reveal_goal=False))

A step: the action's finger command goes through the task (the worm-gear hand), the
physics advance, the task updates its bookkeeping, the operator judges the step
(through the task), scores it, decides the end and takes its turn (the user reacts),
then the observation and ``info`` are made (``JacoBaseEnv`` lists the order).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.envs.base import JacoBaseEnv
from jaco_env.envs.goals import ObservedGoals
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.obstacles import MAX_OBSTACLES, OBSTACLE_DIM, obstacle_space
from jaco_env.operators.base import Operator
from jaco_env.tasks.base import Task
from jaco_env.users.core import UserView

_MISSING = object()

#: Body names of the hand's finger links, for the grasp test.
FINGER_BODIES = (("finger1", "finger1_tip"), ("finger2", "finger2_tip"), ("finger3", "finger3_tip"))


class JacoEnv(JacoBaseEnv):
    """The Jaco arm at the table with ``task`` and ``operator`` (module docstring).

    Observation (Dict): ``observation`` (the robot state), the operator's entries (the
    task's among them) and ``obstacles``. ``info``: the operator's outcome and entries,
    ``time_s``, the safety flags, ``objects_touched`` and the reward terms.

    The parts' data attributes (the task's ``tracker``, the operator's ``user``, ...)
    can be read on the env as well, as the per-task environments always offered them;
    their methods are reached through ``env.task`` and ``env.operator``.

    Args:
        task: what the arm has to do (:class:`jaco_env.tasks.Task`).
        operator: who else commands (:class:`jaco_env.operators.Operator`).
        **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode,
            goal_source, tolerances, ...).
    """

    def __init__(self, task: Task, operator: Operator, **kwargs: Any):
        if not isinstance(task, Task):
            raise TypeError(f"task must be a jaco_env.tasks.Task, got {type(task).__name__}")
        if not isinstance(operator, Operator):
            raise TypeError(
                f"operator must be a jaco_env.operators.Operator, got {type(operator).__name__}"
            )
        self.task, self.operator = task, operator
        self.scene_xml, self.scene_class = task.scene_xml, task.scene_class
        self.objects_move = task.objects_move
        super().__init__(**kwargs)
        self.objects: list[str] = []
        """The placed objects (placement order; the target or candidates first)."""
        self.observed: ObservedGoals | None = None
        """What the latest reset showed of the placed objects."""
        self.goal = np.zeros(7)
        """The target's true goal pose (7,) with one known target (no operator)."""
        self.target_object = ""
        m = self.model
        self._object_geoms = {
            n: np.flatnonzero(m.geom_bodyid == m.body(n).id) for n in OBJECT_NAMES
        }
        self._finger_bodies = [{m.body(b).id for b in bodies} for bodies in FINGER_BODIES]
        task.bind(self)
        operator.bind(self)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(*self.robot.state_bounds(), dtype=np.float64),
                **operator.spaces(),
                "obstacles": obstacle_space(),
            }
        )

    def __getattr__(self, name: str):
        # Only called when normal lookup fails: the parts' data attributes (not their
        # methods: a task's compute_reward must not make a joystick env look
        # goal-conditioned to SB3), task first.
        parts = self.__dict__.get("task"), self.__dict__.get("operator")
        if not name.startswith("_"):
            for part in parts:
                value = getattr(part, name, _MISSING)
                if value is not _MISSING and not callable(value):
                    return value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # -- Gymnasium API ---------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Gymnasium's reset; the task reads ``options`` (e.g. the pick-up's
        ``{"goal_object": name}``)."""
        self.task.check_options(options)
        self.task.apply_options(options)
        try:
            return super().reset(seed=seed, options=options)
        finally:
            self.task.clear_options()

    @property
    def observed_goal(self) -> np.ndarray:
        """``desired_goal`` (7,) of one known target: the true goal, or the camera's
        view of it."""
        return self.observed.poses[0] if self.observed.perceived else self.goal

    # -- the hooks of JacoBaseEnv, given to the parts ------------------------------
    def _reset_task(self) -> None:
        self.operator.reset()

    def _task_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return self.operator.obs(state)

    def _evaluate(self, state: np.ndarray) -> dict[str, Any]:
        self.task.update(self._dt)
        return self.operator.evaluate(state)

    def _reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self.operator.reward_terms(state, outcome)

    def _is_terminated(self, outcome: dict[str, Any]) -> bool:
        return self.operator.is_terminated(outcome)

    def _after_physics(self, state: np.ndarray, terminated: bool) -> None:
        self.operator.after_physics(state, terminated)

    def _task_info(self, state: np.ndarray) -> dict[str, Any]:
        return self.operator.info(state)

    def _reset_outcome(self, state: np.ndarray) -> tuple[dict[str, Any], dict[str, float]]:
        self.task.update(0.0)
        return self.operator.reset_outcome(state)

    def _apply_action(self, action: np.ndarray) -> None:
        finger = self.task.command_fingers(action[6])
        if finger != action[6]:
            action = action.copy()
            action[6] = finger
        super()._apply_action(action)

    # -- measurements the parts share ------------------------------------------------
    def fingers_on(self, name: str) -> int:
        """Number of fingers (0-3) in contact with object ``name``."""
        geoms = self._object_geoms[name]
        touching: set[int] = set()
        body = self.model.geom_bodyid
        for c in self.data.contact[: self.data.ncon]:
            pair = (c.geom1, c.geom2)
            if pair[0] in geoms or pair[1] in geoms:
                other = int(body[pair[1] if pair[0] in geoms else pair[0]])
                touching.update(i for i, f in enumerate(self._finger_bodies) if other in f)
        return len(touching)

    def obstacles(self) -> np.ndarray:
        """The observation's ``obstacles``: the objects' rows, and the task's fixed
        obstacles (:meth:`jaco_env.tasks.Task.fixed_obstacles`) in the last rows."""
        rows = super().obstacles()
        fixed = self.task.fixed_obstacles()
        if fixed is None:
            return rows
        rows = rows.reshape(MAX_OBSTACLES, OBSTACLE_DIM)
        rows[MAX_OBSTACLES - len(fixed) :] = fixed
        return rows.ravel()

    def user_view(self) -> UserView:
        """What the operator's user perceives now (joystick operators)."""
        if not hasattr(self.operator, "user_view"):
            raise AttributeError(f"{type(self.operator).__name__} has no user")
        return self.operator.user_view()


class GoalRewardMixin:
    """``reward_terms`` and ``compute_reward`` of a one-known-target env from its task's
    ``reward_terms`` (Gymnasium-Robotics' goal-conditioned interface, for hindsight
    relabelling; the joystick envs have no known goal and do not offer it)."""

    task: Task

    def reward_terms(self, achieved_goal, desired_goal, info) -> dict[str, Any]:
        """Named reward terms of (batches of) achieved and desired goals (7,) and the
        ``info`` (one dict or a sequence of them) of the same steps."""
        return self.task.reward_terms(achieved_goal, desired_goal, info)

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """Reward of (batches of) achieved and desired goals with their steps' ``info``,
        equal to ``step``'s."""
        return sum(self.reward_terms(achieved_goal, desired_goal, info).values())


__all__ = ["FINGER_BODIES", "GoalRewardMixin", "JacoEnv"]
