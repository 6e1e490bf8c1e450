"""``JacoSharedAutonomy-v0``: the user pursues a hidden goal among several objects.

The assistant sees the candidate grasp poses and the user's joystick command, never
the goal itself (unless ``reveal_goal=True``, the oracle variant); it has to infer the
intent and help without taking the user somewhere else.
"""

from __future__ import annotations

from typing import Any

from jaco_env.envs.teleop import JacoTeleopEnv


class JacoSharedAutonomyEnv(JacoTeleopEnv):
    """Shared autonomy with ``n_goals`` candidate objects and a hidden true goal.

    Observation, action, reward terms and ``info`` are those of
    :class:`jaco_env.envs.teleop.JacoTeleopEnv`; here the defaults are three
    candidates and a hidden goal: ``info["true_goal_index"]`` names it (it changes if
    the user is goal-switching), and reaching any other candidate ends the episode as
    a wrong goal (``info["is_wrong_goal"]``, reward term ``wrong_goal``).

    Args:
        n_goals: candidate objects (2-5 is meaningful; default 3).
        reveal_goal: oracle variant, the user's goal in ``desired_goal``.
        **kwargs: forwarded to :class:`JacoTeleopEnv` (``user``, ``user_kwargs``,
            reward weights, ...).
    """

    def __init__(self, *, n_goals: int = 3, reveal_goal: bool = False, **kwargs: Any):
        super().__init__(n_goals=n_goals, reveal_goal=reveal_goal, **kwargs)
