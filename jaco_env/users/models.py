"""The simulated joystick users, in one namespace.

Every user answers ``reset(rng, goal_index=..., n_goals=..., dt_s=...)`` and
``act(view) -> JoystickInput``; it sees a :class:`UserView` (EE pose, fingers, current
joystick mode, the candidate goals and which one it pursues) and drives the joystick in
its own axes, so it has to switch modes to rotate. :class:`GoalDirectedUser` is the
competent base user (``goal_directed.py``); the other models wrap a user and degrade
or change what it sends (``wrappers.py``: noise, lag, direction noise, coloured noise,
Boltzmann-rational choice, goal switching), so they compose:
``LaggyUser(NoisyUser(GoalDirectedUser()))``.

Numbers and their sources: Javdani et al. 2018 (P-controller user), Reddy et al. 2018 /
Schaff & Walter 2020 / Yoneda et al. 2023 (noisy p in {0.15, 0.5, 0.8}, laggy p = 0.8),
Gopinath et al. 2017 (vMF direction noise kappa = 20, drop-outs), Herlant et al. 2016
(able-bodied Jaco users spend 17.4 % of task time switching modes).
"""

from __future__ import annotations

from jaco_env.users import core, goal_directed, wrappers
from jaco_env.users.core import *  # noqa: F403
from jaco_env.users.goal_directed import *  # noqa: F403
from jaco_env.users.wrappers import *  # noqa: F403

__all__ = [*core.__all__, *goal_directed.__all__, *wrappers.__all__]
