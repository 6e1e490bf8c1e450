"""The soak's adversaries (``benchmarks.soak``): joystick users that press at random,
thrash the modes, hold both buttons or send extreme but finite stick values, and
random actions that a rerun of the same seed repeats."""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np

from jaco_env.users import JoystickInput, UserModel


# -- adversarial users -------------------------------------------------------------------
def _buttons(rng: np.random.Generator, rate: float) -> tuple[bool, bool]:
    """No button, or with probability ``rate`` left, right or both."""
    if rng.random() >= rate:
        return (False, False)
    return ((True, False), (False, True), (True, True))[int(rng.integers(3))]


class RandomStickUser(UserModel):
    """New random stick deflections and button presses at rates drawn per episode."""

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self.rng, self.axes = rng, np.zeros(3)
        self.stick_rate, self.button_rate = rng.uniform(0.05, 1.0), rng.uniform(0.0, 0.5)

    def act(self, view):
        if self.rng.random() < self.stick_rate:
            self.axes = self.rng.uniform(-1.0, 1.0, 3)
        return JoystickInput(self.axes.copy(), _buttons(self.rng, self.button_rate))


class ModeThrashUser(UserModel):
    """Toggles the mode every 1-3 steps (right, then left) with the stick fully pushed."""

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self.rng, self.t, self.period = rng, 0, int(rng.integers(1, 4))

    def act(self, view):
        self.t += 1
        phase = self.t % (2 * self.period)
        axes = np.sign(self.rng.uniform(-1.0, 1.0, 3))
        return JoystickInput(axes, (phase == self.period, phase == 0))


class BothButtonsUser(UserModel):
    """Holds both buttons (the home request) for 1-40 steps, pushes for 0-10, again."""

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self.rng, self.t = rng, 0
        self.hold, self.push = int(rng.integers(1, 41)), int(rng.integers(0, 11))

    def act(self, view):
        self.t = (self.t + 1) % (self.hold + self.push)
        if self.t < self.hold:
            return JoystickInput(np.zeros(3), (True, True))
        return JoystickInput(self.rng.uniform(-1.0, 1.0, 3), (False, False))


#: Finite inputs at the edges: full deflection, the 1e-9 tolerance over it, subnormals,
#: negative zero, the dead-zone boundary and its neighbours.
EXTREME_AXES = (1.0, -1.0, 1.0 + 5e-10, -1.0 - 5e-10, 5e-324, -5e-324, -0.0, 0.05)
EXTREME_AXES += (0.05 + 1e-12, -0.05 + 1e-12, 1.0 - 1e-16, 1e-300, 0.0)


class ExtremeInputUser(UserModel):
    """Stick values from :data:`EXTREME_AXES`, the sign flipped every step, buttons at a
    random rate."""

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self.rng, self.sign, self.button_rate = rng, 1.0, rng.uniform(0.0, 0.3)

    def act(self, view):
        self.sign = -self.sign
        axes = self.sign * np.array([EXTREME_AXES[i] for i in self.rng.integers(0, 13, 3)])
        return JoystickInput(axes, _buttons(self.rng, self.button_rate))


ADVERSARIES: dict[str, type[UserModel]] = {
    c.__name__: c for c in (RandomStickUser, ModeThrashUser, BothButtonsUser, ExtremeInputUser)
}


# -- random actions ---------------------------------------------------------------------
class RandomActions:
    """Random actions, seeded from the episode's first observation (a rerun repeats
    them): uniform in the box, bang-bang at its bounds, or ten times beyond them
    (the env clips), held for random durations."""

    def __init__(self, space: gym.spaces.Box):
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            seed = hashlib.sha1(np.asarray(observation["observation"]).tobytes()).digest()
            self.rng = np.random.default_rng(int.from_bytes(seed[:8], "little"))
            self.kind, self.action, self.left = int(self.rng.integers(3)), None, 0
        if self.left <= 0:
            u = self.rng.uniform(self.low, self.high)
            if self.kind == 1:
                u = np.where(u > 0.5 * (self.low + self.high), self.high, self.low)
            self.action = u * (10.0 if self.kind == 2 else 1.0)
            self.left = int(self.rng.integers(1, 20))
        self.left -= 1
        return self.action.astype(np.float32), state


__all__ = [
    "ADVERSARIES",
    "EXTREME_AXES",
    "BothButtonsUser",
    "ExtremeInputUser",
    "ModeThrashUser",
    "RandomActions",
    "RandomStickUser",
]
