"""The task-specific part of the shared-autonomy assistant, chosen by the task's name
(``env.unwrapped.task.name``, :mod:`jaco_env.tasks`), never by the observation's keys.

A :class:`TaskAssist` sees every step before the arbitration rule. Its :meth:`step`
returns None (the rule acts on the candidates as they are) or a
:class:`TaskAssistStep`: the targets the robot's side works for (e.g. a lifted object's
raised pose), the goal it works for, whether they are reached straight (no pre-grasp
funnel) and the finger command. :data:`TASK_ASSISTS` maps each task to its assistance;
a new task with its own assistance adds one entry (a task without one gets
:class:`ReachAssist`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policies.assist.grasping import PickUpAssist, PickUpAssistStep, ready_hand
from policies.assist.place_assist import PlaceAssist

#: What a task assistance decides for one step (the pick-up's is the model).
TaskAssistStep = PickUpAssistStep


class TaskAssist:
    """No task-specific help: the rule acts on the candidates, the user's finger
    command passes (the base of the task assistances)."""

    def reset(self) -> None:
        """Start an episode."""

    def step(self, observation, obs, belief: np.ndarray, goal_index: int):
        """The assistance's part of this step, or None (the plain arbitration)."""
        return None

    def finger(self, obs, goal_index: int) -> float:
        """Finger command (rad/s) of a plain step (``step`` returned None)."""
        return obs.finger_vel


class ReachAssist(TaskAssist):
    """Reaching: the plain arbitration; an idle finger command opens a closed empty
    hand near the predicted goal (:func:`policies.assist.grasping.ready_hand`: the NMPC
    keeps a fist out of an object)."""

    def finger(self, obs, goal_index: int) -> float:
        if obs.finger_vel == 0.0:
            return ready_hand(obs, obs.goals[goal_index])
        return obs.finger_vel


class PickUpTaskAssist(PickUpAssist, TaskAssist):
    """Pick-up: close the hand around the predicted object, lift it with the robot's
    share, let the user's release through (:class:`PickUpAssist`) at every step."""


class PlaceTaskAssist(PlaceAssist, TaskAssist):
    """Place: the pick-up's assistance until the goal is in the hand, then the carry,
    set-down, release and withdraw with the robot's share (:class:`PlaceAssist`)."""


#: Task name -> its assistance (a factory of the control period, s).
TASK_ASSISTS: dict[str, Callable[[float], TaskAssist]] = {
    "reach": lambda dt_s: ReachAssist(),
    "pickup": lambda dt_s: PickUpTaskAssist(dt_s=dt_s),
    "place": lambda dt_s: PlaceTaskAssist(dt_s=dt_s),
}


def task_assist(task: str, dt_s: float = 0.05) -> TaskAssist:
    """The assistance of task ``task`` (:data:`TASK_ASSISTS`; a task without an entry
    gets :class:`ReachAssist`)."""
    if not isinstance(task, str):
        raise TypeError(f"task must be a task name (str), got {type(task).__name__}")
    return TASK_ASSISTS.get(task, TASK_ASSISTS["reach"])(dt_s)


__all__ = [
    "TASK_ASSISTS",
    "PickUpTaskAssist",
    "PlaceTaskAssist",
    "ReachAssist",
    "TaskAssist",
    "TaskAssistStep",
    "task_assist",
]
