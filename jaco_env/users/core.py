"""What every joystick user answers, and what it perceives.

A user is reset with the environment's generator (``reset(rng, goal_index=...,
n_goals=..., dt_s=...)``) and then asked once per control step for its joystick input
(``act(view) -> JoystickInput``), given a :class:`UserView`. :class:`UserWrapper` is
the base of the models that change what an inner user sends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaco_env.users.joystick import JoystickInput, Mode, vector_norm


@dataclass(frozen=True)
class UserView:
    """What a simulated user perceives at one control step.

    Attributes:
        ee_pos: EE position (3,), m, base frame.
        ee_rot: EE rotation matrix (3, 3), base frame.
        ee_quat: EE orientation (4,), unit quaternion w first.
        finger_qpos: finger joint positions (3,), rad; larger is more closed.
        mode: current joystick mode (as the display/LEDs show it).
        candidate_goals: (n, 7) grasp poses of every candidate object; the user's own
            goal is ``candidate_goals[goal_index]``.
        goal_index: index of the goal the environment thinks the user pursues.
        time_s: time since the episode started (s).
        homing: the arm is moving home and ignores the joystick.
        grasp: the task asks to close the fingers on the goal once it is reached.
        task: ``"reach"``, ``"pickup"`` (grasp the goal, then lift it), ``"place"``
            (grasp it, carry it to ``place_target``, set it down, let go, withdraw) or
            ``"drink"`` (grasp the cup, bring its rim to ``mouth`` upright, hold it).
        held_lift_m: with ``task="pickup"``, the lift (m) above its rest height of the
            object the hand holds (the thumb and another finger on it); None while the
            hand holds nothing.
        lift_height_m: with ``task="pickup"``, the lift that counts (m).
        held_index: with ``task="pickup"``, the candidate the hand holds (None: none).
        place_target: with ``task="place"``, the spot on the table (3,), m.
        mouth: with ``task="drink"``, the person's mouth (3,), m.
        face_direction: with ``task="drink"``, the horizontal unit vector (3,) the
            person's face looks along.
        drink_pose: with ``task="drink"``, the EE pose (7,) that holds the goal at the
            mouth (:func:`jaco_env.tasks.drink.drink_pose`): where the hand goes.
        held_rim: with ``task="drink"``, the rim point (3,) of the object the hand
            holds (its top circle's point nearest the mouth), None while it holds none.
    """

    ee_pos: np.ndarray
    ee_rot: np.ndarray
    ee_quat: np.ndarray
    finger_qpos: np.ndarray
    mode: Mode
    candidate_goals: np.ndarray
    goal_index: int
    time_s: float
    homing: bool = False
    grasp: bool = False
    task: str = "reach"
    held_lift_m: float | None = None
    lift_height_m: float = 0.10
    held_index: int | None = None
    place_target: np.ndarray | None = None
    mouth: np.ndarray | None = None
    face_direction: np.ndarray | None = None
    drink_pose: np.ndarray | None = None
    held_rim: np.ndarray | None = None


def clip_norm(v: np.ndarray, max_norm: float) -> np.ndarray:
    """Scale ``v`` (1-D) down so that its Euclidean norm is at most ``max_norm``."""
    n = vector_norm(v)
    return v if n <= max_norm else v * (max_norm / n)


class UserModel:
    """Interface of every simulated (or real) joystick user."""

    _goal_index: int = 0

    def reset(
        self, rng: np.random.Generator, *, goal_index: int = 0, n_goals: int = 1, dt_s: float
    ) -> None:
        """Start an episode.

        Args:
            rng: the environment's generator; the only source of randomness.
            goal_index: index of the user's goal among the candidates.
            n_goals: number of candidate goals.
            dt_s: control period (s), for parameters given in seconds.
        """
        self._goal_index = int(goal_index)

    def act(self, view: UserView) -> JoystickInput:
        """The joystick input at this step."""
        raise NotImplementedError

    @property
    def goal_index(self) -> int:
        """Index of the goal the user pursues now."""
        return self._goal_index

    @goal_index.setter
    def goal_index(self, value: int) -> None:
        self._goal_index = int(value)

    @property
    def is_switching(self) -> bool:
        """Whether the last input was spent on switching modes (pause or press)."""
        return False


class UserWrapper(UserModel):
    """A user that changes what an inner user sends; delegates goal and switching."""

    def __init__(self, inner: UserModel):
        if not isinstance(inner, UserModel):
            raise TypeError(f"inner must be a UserModel, got {type(inner).__name__}")
        self.inner = inner
        self.rng: np.random.Generator | None = None
        self.dt_s = 0.05

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        self.rng = rng
        self.dt_s = float(dt_s)
        self.inner.reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)

    @property
    def goal_index(self) -> int:
        return self.inner.goal_index

    @goal_index.setter
    def goal_index(self, value: int) -> None:
        self.inner.goal_index = value

    @property
    def is_switching(self) -> bool:
        return self.inner.is_switching

    def act(self, view: UserView) -> JoystickInput:
        return self.inner.act(view)


__all__ = ["UserModel", "UserView", "UserWrapper", "clip_norm"]
