"""Simulated joystick users: one interface, seeded from the environment's generator.

Every user answers ``reset(rng, goal_index=..., n_goals=..., dt_s=...)`` and
``act(view) -> JoystickInput``; it sees a :class:`UserView` (EE pose, fingers, current
joystick mode, its own goal and the candidate goals) and drives the joystick in its
own axes, so it has to switch modes to rotate. :class:`GoalDirectedUser` is the
competent base user; the other models wrap a user and degrade or change what it sends
(noise, lag, direction noise, coloured noise, Boltzmann-rational choice, goal
switching), so they compose: ``LaggyUser(NoisyUser(GoalDirectedUser()))``.

Numbers and their sources (FACTS section 5): Javdani et al. 2018 (P-controller user),
Reddy et al. 2018 / Schaff & Walter 2020 / Yoneda et al. 2023 (noisy p in {0.15, 0.5,
0.8}, laggy p = 0.8), Gopinath et al. 2017 (vMF direction noise kappa = 20, drop-outs),
Herlant et al. 2016 (able-bodied Jaco users spend 17.4 % of task time switching modes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import intuitive_frame, rotation_error
from jaco_env.users.joystick import (
    AXIS_LEFT,
    JoystickInput,
    Mode,
    angular_ee2_to_axes,
    button_for_mode,
    linear_to_axes,
)


@dataclass(frozen=True)
class UserView:
    """What a simulated user perceives at one control step.

    Attributes:
        ee_pos: EE position (3,), m, base frame.
        ee_rot: EE rotation matrix (3, 3), base frame.
        ee_quat: EE orientation (4,), unit quaternion w first.
        finger_qpos: finger joint positions (3,), rad; larger is more closed.
        mode: current joystick mode (as the display/LEDs show it).
        goal: pose (7,) of the goal the environment thinks the user pursues.
        candidate_goals: (n, 7) grasp poses of every candidate object.
        goal_index: index of ``goal`` in ``candidate_goals``.
        time_s: time since the episode started (s).
        homing: the arm is moving home and ignores the joystick.
        grasp: the task asks to close the fingers on the goal once it is reached.
    """

    ee_pos: np.ndarray
    ee_rot: np.ndarray
    ee_quat: np.ndarray
    finger_qpos: np.ndarray
    mode: Mode
    goal: np.ndarray
    candidate_goals: np.ndarray
    goal_index: int
    time_s: float
    homing: bool = False
    grasp: bool = False


def clip_norm(v: np.ndarray, max_norm: float) -> np.ndarray:
    """Scale ``v`` down so that its Euclidean norm is at most ``max_norm``."""
    n = float(np.linalg.norm(v))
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


# -- the competent user ------------------------------------------------------------


@dataclass(frozen=True)
class GoalDirectedParams:
    """Goal-directed user: a P-controller in the joystick's own axes (Javdani et al.
    2018: ``u = clip_norm(10 (p_goal - p_ee), .)``) that works one mode at a time."""

    position_gain_per_m: float = 10.0
    """Stick deflection per metre of position error (Javdani et al. 2018 use 10)."""
    orientation_gain_per_rad: float = 5.0
    """Stick deflection per radian of orientation error (same 2 s^-1 closed-loop rate as
    the position gain at the thesis scaling 0.2 m/s and 0.4 rad/s)."""
    max_deflection: float = 1.0
    """Largest stick deflection (norm) the user applies."""
    position_done_m: float = 0.008
    """Position error at which the user considers the translation done (m)."""
    orientation_done_rad: float = 0.05
    """Orientation error at which the user considers the rotation done (rad)."""
    position_redo_m: float = 0.015
    """Position error that makes a user who finished translating translate again (m)."""
    orientation_redo_rad: float = 0.1
    """Orientation error that makes a user who finished rotating rotate again (rad)."""
    rotate_first_rad: float = 0.2
    """Above this orientation error the user rotates before translating, away from the
    objects (rad)."""
    switch_time_s: float = 0.65
    """Idle time before each mode-switch press: deciding, looking at the mode display
    and reaching the button (s). Calibrated so that a reach needing a change of
    orientation spends 15-20 % of its time switching (Herlant et al. 2016: 17.4 %)."""

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not value >= 0.0:
                raise ValueError(f"{name} must be non-negative, got {value}")
        if not 0.0 < self.max_deflection <= 1.0:
            raise ValueError(f"max_deflection must be in (0, 1], got {self.max_deflection}")


class GoalDirectedUser(UserModel):
    """Drives towards its goal one mode at a time and pays time to switch modes.

    Strategy (mode 1 at the start): if the orientation is far off, switch to mode 2 and
    rotate; then translate in mode 1; correct residual orientation in mode 2; with a
    grasp task close the fingers in mode 3. Each switch is ``switch_time_s`` of idle
    stick followed by one button press. The mode is read from the view, so presses
    lost to lag or extra presses from noise are corrected.
    """

    def __init__(self, params: GoalDirectedParams | None = None):
        self.params = params or GoalDirectedParams()
        self._switch_steps = 0
        self._pause_left = -1
        self._switching = False

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self._switch_steps = max(round(self.params.switch_time_s / dt_s), 0)
        self._pause_left = -1
        self._switching = False

    @property
    def is_switching(self) -> bool:
        return self._switching

    def errors(self, view: UserView) -> tuple[np.ndarray, np.ndarray]:
        """Position error (3,), m, and rotation vector (3,), rad, to the user's goal."""
        goal = np.asarray(view.candidate_goals[self._goal_index], dtype=float)
        return goal[:3] - view.ee_pos, rotation_error(goal[3:7], view.ee_quat)

    def desired_mode(self, view: UserView) -> Mode | None:
        """The mode the user wants to be in; ``None`` when it has nothing left to do."""
        p = self.params
        e_pos, e_rot = self.errors(view)
        pos, rot = float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))
        mode = view.mode
        if mode == Mode.ORIENTATION and rot > p.orientation_done_rad:
            return Mode.ORIENTATION
        if mode == Mode.POSITION and pos > p.position_done_m and rot <= p.rotate_first_rad:
            return Mode.POSITION
        if rot > p.rotate_first_rad:
            return Mode.ORIENTATION
        if pos > p.position_redo_m:
            return Mode.POSITION
        if rot > p.orientation_redo_rad:
            return Mode.ORIENTATION
        return Mode.FINGERS if view.grasp else None

    def drive(self, view: UserView, mode: Mode) -> np.ndarray:
        """Stick deflection (3,) that moves towards the goal in ``mode``."""
        p = self.params
        e_pos, e_rot = self.errors(view)
        if mode == Mode.POSITION:
            axes = linear_to_axes(p.position_gain_per_m * e_pos)
        elif mode == Mode.ORIENTATION:
            frame = intuitive_frame(np.asarray(view.ee_rot, dtype=float))
            axes = angular_ee2_to_axes(frame.T @ (p.orientation_gain_per_rad * e_rot))
        else:
            axes = np.zeros(3)
            axes[AXIS_LEFT] = 1.0
        return clip_norm(axes, p.max_deflection)

    def act(self, view: UserView) -> JoystickInput:
        if view.homing:
            self._pause_left, self._switching = -1, False
            return JoystickInput()
        target = self.desired_mode(view)
        if target is None or target == view.mode:
            self._pause_left, self._switching = -1, False
            if target is None:
                return JoystickInput()
            return JoystickInput(axes=self.drive(view, target))
        self._switching = True
        if self._pause_left < 0:
            self._pause_left = self._switch_steps
        if self._pause_left > 0:
            self._pause_left -= 1
            return JoystickInput()
        self._pause_left = -1
        return JoystickInput.press(button_for_mode(view.mode, target))


# -- wrappers ----------------------------------------------------------------------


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
        return JoystickInput(axes=self.rng.uniform(-1.0, 1.0, 3), buttons=(b[0], b[1]))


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


def sample_vmf(rng: np.random.Generator, mean_dir: np.ndarray, kappa: float) -> np.ndarray:
    """One unit vector from the 3-D von Mises-Fisher distribution (Wood 1994)."""
    u = rng.random()
    w = 1.0 + math.log(u + (1.0 - u) * math.exp(-2.0 * kappa)) / kappa
    mu = mean_dir / np.linalg.norm(mean_dir)
    helper = np.array([1.0, 0.0, 0.0]) if abs(mu[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(mu, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(mu, e1)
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
        n = float(np.linalg.norm(intended.axes))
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
        n = float(np.linalg.norm(intended.axes))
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
    """At a random time switches the inner user's goal to another candidate."""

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
