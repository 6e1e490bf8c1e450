"""The observation arrow of the control step: a ``JacoTeleop-v0`` /
``JacoSharedAutonomy-v0`` dict observation split into named parts."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from jaco_env.obstacles import obstacle_array
from jaco_env.robot import STATE_DIM, STATE_LAYOUT
from jaco_env.users.joystick import JoystickCommand, Mode

__all__ = [
    "ParsedObservation",
    "check_observation",
    "finite_entry",
    "is_episode_start",
    "obstacle_rows",
    "parse_observation",
    "require_keys",
]


@dataclass(frozen=True)
class ParsedObservation:
    """The parts of one teleoperation / shared-autonomy observation."""

    qpos: np.ndarray
    """Joint angles (6,), rad."""
    ee_pos: np.ndarray
    """EE position (3,), m."""
    ee_quat: np.ndarray
    """EE orientation (4,), w first."""
    goals: np.ndarray
    """Candidate grasp poses (n, 7)."""
    twist: np.ndarray
    """User twist (6,), [m/s; rad/s], base frame."""
    finger_vel: float
    """User finger velocity (rad/s)."""
    mode: Mode
    """User joystick mode."""
    home: bool
    """The user requested the home pose."""
    desired_goal: np.ndarray | None
    """The user's goal (7,) if the environment reveals it (oracle), else None."""
    qvel: np.ndarray | None = None
    """Measured joint velocities (6,), rad/s (the homing's rate limit starts from them)."""
    obstacles: np.ndarray | None = None
    """The objects as obstacle capsules (k, 5) (``jaco_env.obstacles``), if observed."""
    finger_qpos: np.ndarray | None = None
    """Finger joint angles (3,), rad (the NMPC's grasp admission)."""
    mouth: np.ndarray | None = None
    """A person's mouth (3,), m, where the task has one (the drink's ``mouth``; the
    head is then the second-last ``obstacles`` row): the NMPC slows near the face."""


def require_keys(observation, keys: tuple[str, ...], who: str) -> None:
    """Raise a clear error unless ``observation`` is a mapping holding ``keys``.

    Raises:
        TypeError: not a dict observation.
        KeyError: a key is missing (the message names it and the keys present).
    """
    if not isinstance(observation, Mapping):
        raise TypeError(f"{who} needs a dict observation, got {type(observation).__name__}")
    missing = [k for k in keys if k not in observation]
    if missing:
        raise KeyError(
            f"{who} needs observation keys {list(keys)}; missing {missing}, "
            f"got {sorted(observation)}"
        )


def parse_observation(observation) -> ParsedObservation:
    """Split one (unbatched, or a batch of one) dict observation into named parts.

    Raises:
        TypeError, KeyError: not a dict, or a key missing (:func:`require_keys`).
        ValueError: a batch of more than one (the policies that parse observations keep
            a belief or a warm start per episode: run one policy per environment), or
            a malformed robot state or user command.
    """
    require_keys(observation, ("observation", "user_command", "candidate_goals"), "this policy")
    robot = np.asarray(observation["observation"], dtype=float)
    if robot.ndim != 1:
        if robot.shape[0] != 1:
            raise ValueError(
                "shared-autonomy policies keep a belief per episode; pass one observation "
                f"at a time, got a batch of {robot.shape[0]}"
            )
        observation = {k: np.asarray(v)[0] for k, v in observation.items()}
        robot = robot[0]
    if robot.shape != (STATE_DIM,):
        raise ValueError(f"'observation' must have shape ({STATE_DIM},), got {robot.shape}")
    if not np.isfinite(robot).all():
        raise ValueError(f"'observation' (the robot state) contains NaN or inf: {robot}")
    cmd = JoystickCommand.from_vector(observation["user_command"])
    goals = finite_entry(observation, "candidate_goals")
    if goals.size == 0 or goals.size % 7:
        raise ValueError(
            f"'candidate_goals' must hold n grasp poses of 7 values, got {goals.size} values"
        )
    desired = observation.get("desired_goal")
    if desired is not None:
        desired = finite_entry(observation, "desired_goal")
    return ParsedObservation(
        qpos=robot[STATE_LAYOUT["qpos"]],
        ee_pos=robot[STATE_LAYOUT["ee_pos"]],
        ee_quat=robot[STATE_LAYOUT["ee_quat"]],
        goals=goals.reshape(-1, 7),
        twist=cmd.twist,
        finger_vel=cmd.finger_vel,
        mode=cmd.mode,
        home=cmd.home_request,
        desired_goal=desired,
        qvel=robot[STATE_LAYOUT["qvel"]],
        obstacles=obstacle_rows(observation),
        finger_qpos=robot[STATE_LAYOUT["finger_qpos"]],
        mouth=finite_entry(observation, "mouth") if "mouth" in observation else None,
    )


def finite_entry(observation, key: str) -> np.ndarray:
    """``observation[key]`` as floats, or a ValueError naming the key if it holds NaN,
    inf or something that is not numbers."""
    try:
        value = np.asarray(observation[key], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{key!r} must hold numbers, got {observation[key]!r}") from exc
    if not np.isfinite(value).all():
        raise ValueError(f"{key!r} contains NaN or inf: {value}")
    return value


def check_observation(observation, shapes, who: str) -> bool:
    """Check a dict observation (or a batch) against per-sample ``shapes`` before a
    learned policy reads it; returns whether it is a batch.

    Raises:
        TypeError, KeyError: not a dict, or a key missing (:func:`require_keys`).
        ValueError: an entry of the wrong shape (or batch size), or with NaN or inf;
            the message names the entry.
    """
    require_keys(observation, tuple(shapes), who)
    first = next(iter(shapes))
    batch = np.ndim(observation[first]) == len(shapes[first]) + 1
    lead = (np.shape(observation[first])[0],) if batch else ()
    for key, shape in shapes.items():
        want = lead + tuple(shape)
        got = np.shape(observation[key])
        if got != want:
            raise ValueError(f"{who}: observation[{key!r}] must have shape {want}, got {got}")
        finite_entry(observation, key)
    return batch


def obstacle_rows(observation) -> np.ndarray | None:
    """The observation's ``obstacles`` (k, 5) as floats, None if it has none."""
    rows = observation.get("obstacles")
    return None if rows is None else obstacle_array(rows)


def is_episode_start(episode_start) -> bool:
    """Whether an SB3 ``episode_start`` flag (None, bool or array) marks a new episode."""
    return episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0])
