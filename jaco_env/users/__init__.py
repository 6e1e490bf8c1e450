"""Simulated joystick users and the thesis joystick interface.

``make_user(name, **kwargs)`` builds a user by name; names join with ``+`` to stack
wrappers around the goal-directed user, outermost first (``"laggy+noisy"`` is a laggy
user whose inner user is noisy). Keyword arguments are fields of the parameter
dataclasses of the models in the name (and of :class:`GoalDirectedParams`).
"""

from __future__ import annotations

import dataclasses

from jaco_env.users import joystick, models
from jaco_env.users import wrappers as _w
from jaco_env.users.core import UserModel, UserWrapper
from jaco_env.users.goal_directed import GoalDirectedParams, GoalDirectedUser
from jaco_env.users.joystick import *  # noqa: F403  (the interface, its layout and modes)
from jaco_env.users.models import *  # noqa: F403  (every user model and its parameters)

BASE_USER = "goal_directed"

#: Wrapper name -> (class, parameter dataclass).
_WRAPPERS: dict[str, tuple[type[UserWrapper], type]] = {
    "noisy": (_w.NoisyUser, _w.NoisyParams),
    "laggy": (_w.LaggyUser, _w.LaggyParams),
    "direction_noise": (_w.DirectionNoiseUser, _w.DirectionNoiseParams),
    "coloured_noise": (_w.ColouredNoiseUser, _w.ColouredNoiseParams),
    "boltzmann": (_w.BoltzmannUser, _w.BoltzmannParams),
    "goal_switching": (_w.GoalSwitchingUser, _w.GoalSwitchingParams),
}

#: Names ``make_user`` accepts on their own; any ``+``-join of wrapper names (optionally
#: ending in ``+goal_directed``) is accepted too, e.g. ``"laggy+noisy"``.
USER_MODELS: tuple[str, ...] = (BASE_USER, *_WRAPPERS, "laggy+noisy")


def _parse(name: str) -> list[str]:
    if not isinstance(name, str) or not name:
        raise ValueError(f"user name must be a non-empty string, got {name!r}")
    parts = [p.strip() for p in name.split("+")]
    if parts[-1] == BASE_USER:
        parts = parts[:-1]
    bad = [p for p in parts if p not in _WRAPPERS]
    if bad:
        raise ValueError(
            f"unknown user model {bad[0]!r} in {name!r}; valid models: "
            f"{', '.join((BASE_USER, *_WRAPPERS))} (join wrappers with '+', e.g. "
            "'laggy+noisy')"
        )
    if len(set(parts)) != len(parts):
        raise ValueError(f"user model {name!r} repeats a wrapper")
    return parts


def user_keywords(name: str) -> tuple[str, ...]:
    """The keyword arguments ``make_user(name, ...)`` accepts."""
    params = [GoalDirectedParams] + [_WRAPPERS[p][1] for p in _parse(name)]
    return tuple(f.name for cls in params for f in dataclasses.fields(cls))


def make_user(name: str = BASE_USER, **kwargs) -> UserModel:
    """Build a simulated user by name.

    Args:
        name: one of ``USER_MODELS`` or a ``+``-join of wrapper names.
        **kwargs: parameter fields of the models in ``name``.

    Returns:
        The user; call ``reset(rng, ...)`` before ``act``.

    Raises:
        ValueError: for an unknown name or keyword (the message lists the valid ones),
            or an invalid parameter value.
    """
    parts = _parse(name)
    valid = user_keywords(name)
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise ValueError(
            f"unknown keyword(s) {unknown} for user {name!r}; valid: {', '.join(valid)}"
        )

    def take(cls):
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in kwargs.items() if k in fields})

    user: UserModel = GoalDirectedUser(take(GoalDirectedParams))
    for part in reversed(parts):
        wrapper, params = _WRAPPERS[part]
        user = wrapper(user, take(params))
    return user


__all__ = [*joystick.__all__, *models.__all__, "USER_MODELS", "make_user", "user_keywords"]
