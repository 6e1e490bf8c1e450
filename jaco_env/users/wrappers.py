"""Models that wrap a user and degrade or change what it sends, so they compose:
``LaggyUser(NoisyUser(GoalDirectedUser()))``.

Sources: random input with probability p (Reddy et al. 2018, Schaff & Walter 2020,
Yoneda et al. 2023: p in {0.15, 0.5, 0.8}; lag p = 0.8), von Mises-Fisher direction
noise and drop-outs (Gopinath et al. 2017: kappa = 20), Boltzmann-rational choice
(Dragan & Srinivasa 2013, Javdani et al. 2018).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jaco_env.users.core import UserModel, UserWrapper
from jaco_env.users.joystick import JoystickInput, vector_norm


@dataclass(frozen=True)
class NoisyParams:
    """Noisy user: replaces its input by a random one with probability ``noise_prob``
    (Reddy et al. 2018, Schaff & Walter 2020, Yoneda et al. 2023)."""

    noise_prob: float = 0.15
    """Probability per step of a random input; the papers use 0.15, 0.5 and 0.8."""
    noise_button_prob: float = 0.05
    """Probability that a random input presses each button (accidental mode switches;
    both at once send the arm home)."""

    def __post_init__(self):
        _check_probabilities(self)


class NoisyUser(UserWrapper):
    """With probability ``noise_prob`` the stick is uniform in [-1, 1]^3 and each button
    is pressed with ``noise_button_prob``; otherwise the inner user's input."""

    def __init__(self, inner: UserModel, params: NoisyParams | None = None):
        super().__init__(inner)
        self.params = params or NoisyParams()

    def act(self, view):
        intended = self.inner.act(view)
        if self.rng.random() >= self.params.noise_prob:
            return intended
        b = self.rng.random(2) < self.params.noise_button_prob
        return JoystickInput(axes=self.rng.uniform(-1.0, 1.0, 3), buttons=(bool(b[0]), bool(b[1])))


@dataclass(frozen=True)
class LaggyParams:
    """Laggy user: repeats its previous input with probability ``lag_prob`` (Reddy et
    al. 2018; Yoneda et al. 2023 use 0.8)."""

    lag_prob: float = 0.8
    """Probability per step that the previous input is sent again (the user's decision
    is not updated; a held button does not press again)."""

    def __post_init__(self):
        _check_probabilities(self)


class LaggyUser(UserWrapper):
    """Sends its previous input again with probability ``lag_prob``."""

    def __init__(self, inner: UserModel, params: LaggyParams | None = None):
        super().__init__(inner)
        self.params = params or LaggyParams()
        self._last = JoystickInput()

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self._last = JoystickInput()

    def act(self, view):
        if self.rng.random() >= self.params.lag_prob:
            self._last = self.inner.act(view)
        return self._last


@dataclass(frozen=True)
class DirectionNoiseParams:
    """Direction noise: the stick direction is drawn from a von Mises-Fisher
    distribution around the intended one, and the stick drops out at random
    (Gopinath et al. 2017: kappa = 20)."""

    kappa: float = 20.0
    """vMF concentration (larger is more precise; 20 is about 13 degrees rms)."""
    dropout_prob: float = 0.02
    """Probability per step that a drop-out (stick released) starts."""
    dropout_duration_s: float = 0.5
    """Length of a drop-out (s)."""

    def __post_init__(self):
        if not self.kappa > 0.0:
            raise ValueError(f"kappa must be positive, got {self.kappa}")
        if not 0.0 <= self.dropout_prob <= 1.0:
            raise ValueError(f"dropout_prob must be in [0, 1], got {self.dropout_prob}")
        if not self.dropout_duration_s >= 0.0:
            raise ValueError(f"dropout_duration_s must be >= 0, got {self.dropout_duration_s}")


def _cross(a, b) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same products and differences in plain float
    arithmetic (np.cross costs ~15 us a call)."""
    a0, a1, a2 = (float(v) for v in a)
    b0, b1, b2 = (float(v) for v in b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def sample_vmf(rng: np.random.Generator, mean_dir: np.ndarray, kappa: float) -> np.ndarray:
    """One unit vector from the 3-D von Mises-Fisher distribution (Wood 1994)."""
    u = rng.random()
    w = 1.0 + math.log(u + (1.0 - u) * math.exp(-2.0 * kappa)) / kappa
    mu = mean_dir / vector_norm(mean_dir)
    helper = (1.0, 0.0, 0.0) if abs(mu[0]) < 0.9 else (0.0, 1.0, 0.0)
    e1 = _cross(mu, helper)
    e1 /= vector_norm(e1)
    e2 = _cross(mu, e1)
    phi = rng.uniform(0.0, 2.0 * math.pi)
    s = math.sqrt(max(1.0 - w * w, 0.0))
    return w * mu + s * (math.cos(phi) * e1 + math.sin(phi) * e2)


class DirectionNoiseUser(UserWrapper):
    """Keeps the deflection's magnitude, perturbs its direction (vMF), and releases the
    stick during random drop-outs; buttons pass through."""

    def __init__(self, inner: UserModel, params: DirectionNoiseParams | None = None):
        super().__init__(inner)
        self.params = params or DirectionNoiseParams()
        self._dropout_left = 0

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self._dropout_left = 0

    def act(self, view):
        intended = self.inner.act(view)
        p = self.params
        if self._dropout_left == 0 and self.rng.random() < p.dropout_prob:
            self._dropout_left = max(round(p.dropout_duration_s / self.dt_s), 1)
        if self._dropout_left > 0:
            self._dropout_left -= 1
            return JoystickInput(buttons=intended.buttons)
        n = vector_norm(intended.axes)
        if n == 0.0:
            return intended
        axes = n * sample_vmf(self.rng, intended.axes, p.kappa)
        return JoystickInput(axes=np.clip(axes, -1.0, 1.0), buttons=intended.buttons)


@dataclass(frozen=True)
class ColouredNoiseParams:
    """Coloured noise: additive stick noise with power spectral density 1/f^exponent
    (0 white, 1 pink, 2 red/Brownian), e.g. tremor and drift."""

    noise_std: float = 0.2
    """Standard deviation of the added noise per axis (stick units)."""
    noise_exponent: float = 1.0
    """Spectral exponent beta of the noise (1 = pink)."""
    buffer_steps: int = 1024
    """Length of each generated noise block (steps)."""

    def __post_init__(self):
        if not self.noise_std >= 0.0:
            raise ValueError(f"noise_std must be >= 0, got {self.noise_std}")
        if not self.buffer_steps >= 8:
            raise ValueError(f"buffer_steps must be >= 8, got {self.buffer_steps}")


def powerlaw_noise(rng: np.random.Generator, exponent: float, n: int, dims: int) -> np.ndarray:
    """Gaussian noise (n, dims) with unit variance and PSD proportional to 1/f^exponent,
    by shaping white noise in the frequency domain (Timmer & Koenig 1995)."""
    f = np.fft.rfftfreq(n)
    f[0] = f[1]
    amp = f ** (-exponent / 2.0)
    spec = amp[:, None] * (
        rng.standard_normal((f.size, dims)) + 1j * rng.standard_normal((f.size, dims))
    )
    x = np.fft.irfft(spec, n=n, axis=0)
    x -= x.mean(axis=0)
    return x / np.maximum(x.std(axis=0), 1e-12)


class ColouredNoiseUser(UserWrapper):
    """Adds coloured noise to the stick (not the buttons), clipped to [-1, 1]."""

    def __init__(self, inner: UserModel, params: ColouredNoiseParams | None = None):
        super().__init__(inner)
        self.params = params or ColouredNoiseParams()
        self._buffer = np.zeros((0, 3))
        self._i = 0

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self._buffer = np.zeros((0, 3))
        self._i = 0

    def act(self, view):
        intended = self.inner.act(view)
        if self._i >= len(self._buffer):
            p = self.params
            self._buffer = powerlaw_noise(self.rng, p.noise_exponent, p.buffer_steps, 3)
            self._i = 0
        noise = self.params.noise_std * self._buffer[self._i]
        self._i += 1
        axes = np.clip(intended.axes + noise, -1.0, 1.0)
        return JoystickInput(axes=axes, buttons=intended.buttons)


@dataclass(frozen=True)
class BoltzmannParams:
    """Boltzmann-rational user: picks among discrete stick directions with probability
    proportional to exp(-(Q(u) - V) / temperature), Q - V approximated by the squared
    distance to the inner user's optimal deflection (Dragan & Srinivasa 2013, Javdani
    et al. 2018)."""

    temperature: float = 0.3
    """Boltzmann temperature beta (stick units squared); 0 picks the best candidate,
    large values are uniform over the candidates."""

    def __post_init__(self):
        if not self.temperature >= 0.0:
            raise ValueError(f"temperature must be >= 0, got {self.temperature}")


#: The 26 stick directions of a 3x3x3 grid, normalised, as Boltzmann candidates.
_GRID = np.array(
    [
        (i, j, k)
        for i in (-1, 0, 1)
        for j in (-1, 0, 1)
        for k in (-1, 0, 1)
        if (i, j, k) != (0, 0, 0)
    ],
    dtype=float,
)
CANDIDATE_DIRECTIONS = _GRID / np.linalg.norm(_GRID, axis=1, keepdims=True)


class BoltzmannUser(UserWrapper):
    """Noisily-rational choice of the stick direction; magnitude and buttons kept."""

    def __init__(self, inner: UserModel, params: BoltzmannParams | None = None):
        super().__init__(inner)
        self.params = params or BoltzmannParams()

    def act(self, view):
        intended = self.inner.act(view)
        n = vector_norm(intended.axes)
        if n == 0.0:
            return intended
        candidates = np.vstack([np.zeros(3), n * CANDIDATE_DIRECTIONS])
        cost = np.sum((candidates - intended.axes) ** 2, axis=1)
        t = self.params.temperature
        if t == 0.0:
            k = int(np.argmin(cost))
        else:
            logits = -(cost - cost.min()) / t
            prob = np.exp(logits)
            k = int(self.rng.choice(len(candidates), p=prob / prob.sum()))
        axes = np.clip(candidates[k], -1.0, 1.0)
        return JoystickInput(axes=axes, buttons=intended.buttons)


@dataclass(frozen=True)
class GoalSwitchingParams:
    """Goal-switching user: changes its mind about which object it wants."""

    goal_switch_rate_per_s: float = 0.1
    """Hazard rate of a change of goal (1/s)."""
    max_goal_switches: int = 1
    """Most changes of goal per episode."""

    def __post_init__(self):
        if not self.goal_switch_rate_per_s >= 0.0:
            raise ValueError(
                f"goal_switch_rate_per_s must be >= 0, got {self.goal_switch_rate_per_s}"
            )
        if not self.max_goal_switches >= 0:
            raise ValueError(f"max_goal_switches must be >= 0, got {self.max_goal_switches}")


class GoalSwitchingUser(UserWrapper):
    """At a random time switches the inner user's goal to another candidate, never while
    the hand holds an object: a change of mind about an object already in the air
    would count as a wrong object for any policy quick enough to lift it (the pick-up's
    wrong lifts of the goal-switching user on tuning seeds 81000-81025 were all such
    switches, 12-14 cm up), which says nothing of the assistance."""

    def __init__(self, inner: UserModel, params: GoalSwitchingParams | None = None):
        super().__init__(inner)
        self.params = params or GoalSwitchingParams()
        self.n_goals = 1
        self.n_goal_switches = 0

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self.n_goals = int(n_goals)
        self.n_goal_switches = 0

    def act(self, view):
        p = self.params
        hazard = 1.0 - math.exp(-p.goal_switch_rate_per_s * self.dt_s)
        if (
            self.n_goals > 1
            and self.n_goal_switches < p.max_goal_switches
            and view.held_index is None
            and self.rng.random() < hazard
        ):
            others = [i for i in range(self.n_goals) if i != self.goal_index]
            self.goal_index = others[int(self.rng.integers(len(others)))]
            self.n_goal_switches += 1
        return self.inner.act(view)


def _check_probabilities(params) -> None:
    for name, value in params.__dict__.items():
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must be a probability in [0, 1], got {value}")


__all__ = [
    "CANDIDATE_DIRECTIONS",
    "BoltzmannParams",
    "BoltzmannUser",
    "ColouredNoiseParams",
    "ColouredNoiseUser",
    "DirectionNoiseParams",
    "DirectionNoiseUser",
    "GoalSwitchingParams",
    "GoalSwitchingUser",
    "LaggyParams",
    "LaggyUser",
    "NoisyParams",
    "NoisyUser",
    "powerlaw_noise",
    "sample_vmf",
]
