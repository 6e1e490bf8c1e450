"""The 3-axis, 2-button joystick of the thesis (section 4.4) and its mode state machine.

Raw input (:class:`JoystickInput`) is three axes in [-1, 1] and two buttons. The
:class:`JoystickInterface` turns it into a :class:`JoystickCommand`:

- the right button (rising edge) toggles mode 1 <-> 2, the left one 1 <-> 3; both at
  once request the home pose, and no other command is accepted until the environment
  calls :meth:`JoystickInterface.home_reached`;
- mode 1 (position): EE linear velocity in the base frame, at most 0.2 m/s; forward
  push -> -Y, left push -> +X, counter-clockwise twist -> +Z;
- mode 2 (orientation): EE angular velocity in the intuitive frame EE2, at most
  0.4 rad/s; forward push -> roll about x2, left push -> pitch about y2, twist -> yaw
  about z2; the command is returned in the base frame;
- mode 3 (fingers): tilt left closes, tilt right opens.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from jaco_env.kinematics import EE2_MIN_ANGLE_RAD, intuitive_frame

#: Axis indices of :attr:`JoystickInput.axes`.
AXIS_LEFT, AXIS_FORWARD, AXIS_TWIST = 0, 1, 2
#: Button indices of :attr:`JoystickInput.buttons`.
BUTTON_LEFT, BUTTON_RIGHT = 0, 1


class Mode(enum.IntEnum):
    """Joystick control modes of the thesis (section 4.4.1)."""

    POSITION = 1
    ORIENTATION = 2
    FINGERS = 3


def mode_after_press(mode: Mode, button: int) -> Mode:
    """The mode a rising edge of ``button`` leads to from ``mode``.

    The right button toggles 1 <-> 2 and the left one 1 <-> 3; from the third mode a
    button leads to its own mode (right from 3 -> 2, left from 2 -> 3), which keeps
    every mode one press from every other.
    """
    own = Mode.ORIENTATION if button == BUTTON_RIGHT else Mode.FINGERS
    return Mode.POSITION if mode == own else own


def button_for_mode(current: Mode, target: Mode) -> int | None:
    """The button whose press goes from ``current`` to ``target`` (``None`` if equal)."""
    if current == target:
        return None
    for b in (BUTTON_LEFT, BUTTON_RIGHT):
        if mode_after_press(current, b) == target:
            return b
    raise AssertionError("every mode is one press from every other")  # pragma: no cover


def vector_norm(v: np.ndarray) -> float:
    """Euclidean norm of a vector, equal to the bit to ``float(np.linalg.norm(v))``.

    For a contiguous 1-D float64 array it takes numpy's own path (the same BLAS dot,
    then a square root) without ``norm``'s dispatch, which costs ten times the sum.
    """
    if type(v) is np.ndarray and v.ndim == 1 and v.dtype == np.float64 and v.flags.c_contiguous:
        return math.sqrt(v.dot(v))
    return float(np.linalg.norm(v))


@functools.lru_cache(maxsize=4)
def _ee2_frame(rotation: bytes, min_angle_rad: float) -> np.ndarray:
    frame = intuitive_frame(np.frombuffer(rotation).reshape(3, 3), min_angle_rad)
    frame.flags.writeable = False
    return frame


def ee2_frame(ee_rot: np.ndarray, min_angle_rad: float = EE2_MIN_ANGLE_RAD) -> np.ndarray:
    """The intuitive frame EE2 (:func:`jaco_env.kinematics.intuitive_frame`) of an EE
    rotation (3, 3), read-only and memoised by value: in one control step the simulated
    user and the interface both need the frame of the same rotation."""
    rot = np.ascontiguousarray(ee_rot, dtype=np.float64)
    if rot.shape != (3, 3):
        raise ValueError(f"ee_rot must be a (3, 3) rotation matrix, got shape {rot.shape}")
    return _ee2_frame(rot.tobytes(), float(min_angle_rad))


@dataclass(frozen=True, eq=False)
class JoystickInput:
    """One sample of the raw joystick.

    Attributes:
        axes: (3,) in [-1, 1]: [left/right tilt (+1 = left), forward/back (+1 =
            forward), twist (+1 = counter-clockwise)].
        buttons: (left, right) pressed states.
    """

    axes: np.ndarray = field(default_factory=lambda: np.zeros(3))
    buttons: tuple[bool, bool] = (False, False)

    def __post_init__(self):
        axes, buttons = self.axes, self.buttons
        if (  # the common case, e.g. a simulated user's output: checked in plain floats
            type(axes) is np.ndarray
            and axes.shape == (3,)
            and axes.dtype == np.float64
            and type(buttons) is tuple
            and len(buttons) == 2
            and type(buttons[0]) is bool
            and type(buttons[1]) is bool
        ):
            x, y, z = axes.tolist()
            if -1.0 <= x <= 1.0 and -1.0 <= y <= 1.0 and -1.0 <= z <= 1.0:
                axes = axes.copy()
                axes.flags.writeable = False
                object.__setattr__(self, "axes", axes)
                return
        self._check_and_store()

    def _check_and_store(self) -> None:
        try:
            axes = np.array(self.axes, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"joystick axes must be 3 numbers in [-1, 1], got {self.axes!r}"
            ) from exc
        if axes.shape != (3,):
            raise ValueError(
                "joystick axes must have shape (3,) = [left, forward, twist], "
                f"got shape {axes.shape}"
            )
        if not np.all(np.isfinite(axes)):
            raise ValueError(f"joystick axes must be finite, got {axes}")
        if np.any(np.abs(axes) > 1.0 + 1e-9):
            raise ValueError(f"joystick axes must lie in [-1, 1], got {axes}")
        buttons = tuple(self.buttons) if np.ndim(self.buttons) == 1 else None
        if buttons is None or len(buttons) != 2:
            raise ValueError(f"joystick buttons must be a pair (left, right), got {self.buttons!r}")
        if not all(isinstance(b, (bool, np.bool_)) or b in (0, 1) for b in buttons):
            raise ValueError(f"joystick buttons must be booleans, got {self.buttons!r}")
        axes = np.clip(axes, -1.0, 1.0)
        axes.setflags(write=False)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "buttons", (bool(buttons[0]), bool(buttons[1])))

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, JoystickInput)
            and self.buttons == other.buttons
            and bool(np.array_equal(self.axes, other.axes))
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def neutral(cls) -> JoystickInput:
        """Stick centred, no button pressed."""
        return cls()

    @classmethod
    def press(cls, button: int) -> JoystickInput:
        """Stick centred, one button (``BUTTON_LEFT`` or ``BUTTON_RIGHT``) pressed."""
        return cls(buttons=(button == BUTTON_LEFT, button == BUTTON_RIGHT))


@dataclass(frozen=True)
class JoystickConfig:
    """Scaling of the joystick interface (thesis section 4.4.1): the speed a full push
    commands in each mode, the dead zone and the intuitive frame's threshold angle."""

    max_linear_speed_mps: float = 0.2
    """Largest EE linear speed a full push commands in mode 1 (m/s; thesis: 0.2)."""
    max_angular_speed_rps: float = 0.4
    """Largest EE angular speed a full push commands in mode 2 (rad/s; thesis: 0.4)."""
    max_finger_speed_rps: float = 1.0
    """Finger joint speed of a full tilt in mode 3 (rad/s; the finger servos' range)."""
    dead_zone: float = 0.05
    """Radial dead zone as a fraction of full deflection; the rest is rescaled to
    [0, 1] so the command is continuous."""
    ee2_min_angle_rad: float = EE2_MIN_ANGLE_RAD
    """Threshold angle alpha_min of the intuitive frame (thesis eq. 4.2, rad)."""

    def __post_init__(self):
        if not 0.0 <= self.dead_zone < 1.0:
            raise ValueError(f"dead_zone must be in [0, 1), got {self.dead_zone}")
        for name in ("max_linear_speed_mps", "max_angular_speed_rps", "max_finger_speed_rps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    def twist_scale(self) -> np.ndarray:
        """Full-scale user twist per axis (6,): [m/s] x 3, [rad/s] x 3; normalises twists."""
        return np.repeat([self.max_linear_speed_mps, self.max_angular_speed_rps], 3)

    def command_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Low/high bounds (``COMMAND_LAYOUT``) of :meth:`JoystickCommand.to_vector`."""
        high = np.ones(COMMAND_DIM)
        high[COMMAND_LAYOUT["twist"]] = self.twist_scale()
        high[COMMAND_LAYOUT["finger_vel"]] = self.max_finger_speed_rps
        low = -high
        for name in ("mode_one_hot", "home_request", "buttons"):
            low[COMMAND_LAYOUT[name]] = 0.0
        return low, high


@dataclass(frozen=True, eq=False)
class JoystickCommand:
    """What the joystick interface sends to the controller at one step.

    Attributes:
        twist: (6,) user twist [linear m/s; angular rad/s] in the base frame.
        finger_vel: finger joint velocity (rad/s), positive closes.
        mode: the mode in which the command was interpreted (after any switch).
        home_request: the arm is going home; every other command is ignored.
        axes: the raw axes (3,).
        buttons: the raw buttons (left, right).
        mode_switched: the mode changed at this step.
    """

    twist: np.ndarray
    finger_vel: float
    mode: Mode
    home_request: bool
    axes: np.ndarray
    buttons: tuple[bool, bool]
    mode_switched: bool = False

    def to_vector(self) -> np.ndarray:
        """The command as a flat vector laid out as ``COMMAND_LAYOUT`` (float64)."""
        out = np.zeros(COMMAND_DIM)
        out[COMMAND_LAYOUT["twist"]] = self.twist
        out[COMMAND_LAYOUT["finger_vel"]] = self.finger_vel
        out[COMMAND_LAYOUT["mode_one_hot"].start + int(self.mode) - 1] = 1.0
        out[COMMAND_LAYOUT["home_request"]] = float(self.home_request)
        out[COMMAND_LAYOUT["axes"]] = self.axes
        out[COMMAND_LAYOUT["buttons"]] = self.buttons
        return out

    @classmethod
    def from_vector(cls, vector) -> JoystickCommand:
        """Decode a ``COMMAND_LAYOUT`` vector (as in the ``user_command`` observation).

        The mode is the hot entry of the one-hot block. ``mode_switched`` is not part
        of the vector and decodes as False.

        Raises:
            ValueError: wrong shape, NaN/inf entries, no active mode or several.
        """
        v = np.asarray(vector, dtype=np.float64)
        if v.shape != (COMMAND_DIM,):
            if v.size == COMMAND_DIM and v.ndim == 2 and 1 in v.shape:
                v = v.reshape(COMMAND_DIM)
            else:
                raise ValueError(
                    f"user_command must have shape ({COMMAND_DIM},) (COMMAND_LAYOUT), "
                    f"got shape {v.shape}"
                )
        if not np.isfinite(v).all():
            raise ValueError(f"user_command contains NaN or inf: {v}")
        onehot = v[COMMAND_LAYOUT["mode_one_hot"]]
        if onehot.max() <= 0.5:
            raise ValueError(f"user_command has no active mode in its one-hot block: {onehot}")
        if np.count_nonzero(onehot > 0.5) > 1:
            raise ValueError(
                f"user_command has several active modes in its one-hot block: {onehot}"
            )
        buttons = v[COMMAND_LAYOUT["buttons"]] > 0.5
        return cls(
            twist=v[COMMAND_LAYOUT["twist"]].copy(),
            finger_vel=float(v[COMMAND_LAYOUT["finger_vel"]][0]),
            mode=Mode(int(np.argmax(onehot)) + 1),
            home_request=bool(v[COMMAND_LAYOUT["home_request"]][0] > 0.5),
            axes=v[COMMAND_LAYOUT["axes"]].copy(),
            buttons=(bool(buttons[0]), bool(buttons[1])),
        )


#: Layout of :meth:`JoystickCommand.to_vector`: name -> slice.
COMMAND_LAYOUT = {
    "twist": slice(0, 6),
    "finger_vel": slice(6, 7),
    "mode_one_hot": slice(7, 10),
    "home_request": slice(10, 11),
    "axes": slice(11, 14),
    "buttons": slice(14, 16),
}
COMMAND_DIM = 16


def apply_dead_zone(axes: np.ndarray, dead_zone: float) -> np.ndarray:
    """Radial dead zone: deflections of norm <= ``dead_zone`` give zero, the rest is
    rescaled so that the norm grows continuously from 0; the result has norm <= 1."""
    a = np.asarray(axes, dtype=np.float64)
    n = vector_norm(a)
    if n <= dead_zone:
        return np.zeros(3)
    scale = min((n - dead_zone) / (1.0 - dead_zone), 1.0) / n
    return a * scale


def axes_to_linear(axes: np.ndarray) -> np.ndarray:
    """Mode 1 direction (base frame, unscaled): left -> +X, forward -> -Y, CCW -> +Z."""
    return np.array([axes[AXIS_LEFT], -axes[AXIS_FORWARD], axes[AXIS_TWIST]])


def linear_to_axes(direction: np.ndarray) -> np.ndarray:
    """Inverse of :func:`axes_to_linear`."""
    return np.array([direction[0], -direction[1], direction[2]])


def axes_to_angular_ee2(axes: np.ndarray) -> np.ndarray:
    """Mode 2 direction in EE2: forward -> roll (x2), left -> pitch (y2), CCW -> yaw."""
    return np.array([axes[AXIS_FORWARD], axes[AXIS_LEFT], axes[AXIS_TWIST]])


def angular_ee2_to_axes(direction: np.ndarray) -> np.ndarray:
    """Inverse of :func:`axes_to_angular_ee2`."""
    return np.array([direction[1], direction[0], direction[2]])


class JoystickInterface:
    """The thesis mode state machine and command scaling.

    Args:
        config: scaling and dead zone; defaults to the thesis values.
    """

    def __init__(self, config: JoystickConfig | None = None):
        self.config = config or JoystickConfig()
        self.reset()

    def reset(self, mode: Mode = Mode.POSITION) -> None:
        """Start in ``mode`` with no button held and no homing."""
        self.mode = Mode(mode)
        self.homing = False
        self.n_mode_switches = 0
        self._prev_buttons = (False, False)

    def home_reached(self) -> None:
        """Called by the environment once the arm is home: commands are accepted again
        and the mode returns to 1 (position)."""
        self.homing = False
        self.mode = Mode.POSITION

    def step(self, joystick_input: JoystickInput, ee_rot: np.ndarray) -> JoystickCommand:
        """Interpret one input sample.

        Args:
            joystick_input: raw axes and buttons.
            ee_rot: current EE rotation matrix (3, 3), base frame (for the EE2 frame).

        Returns:
            The command; zero twist and finger velocity while homing.
        """
        if not isinstance(joystick_input, JoystickInput):
            raise ValueError(
                f"expected a JoystickInput, got {type(joystick_input).__name__}: {joystick_input!r}"
            )
        buttons = joystick_input.buttons
        held_left, held_right = self._prev_buttons
        rise_left = buttons[BUTTON_LEFT] and not held_left
        rise_right = buttons[BUTTON_RIGHT] and not held_right
        self._prev_buttons = buttons
        switched = False
        if not self.homing and (rise_left or rise_right):
            if buttons[BUTTON_LEFT] and buttons[BUTTON_RIGHT]:
                self.homing = True
            else:
                pressed = BUTTON_RIGHT if rise_right else BUTTON_LEFT
                self.mode = mode_after_press(self.mode, pressed)
                self.n_mode_switches += 1
                switched = True
        twist = np.zeros(6)
        finger_vel = 0.0
        if not self.homing:
            cfg = self.config
            a = apply_dead_zone(joystick_input.axes, cfg.dead_zone)
            if self.mode == Mode.POSITION:
                twist[:3] = cfg.max_linear_speed_mps * axes_to_linear(a)
            elif self.mode == Mode.ORIENTATION:
                frame = ee2_frame(ee_rot, cfg.ee2_min_angle_rad)
                twist[3:] = frame @ (cfg.max_angular_speed_rps * axes_to_angular_ee2(a))
            else:
                finger_vel = cfg.max_finger_speed_rps * float(a[AXIS_LEFT])
        return JoystickCommand(
            twist=twist,
            finger_vel=finger_vel,
            mode=self.mode,
            home_request=self.homing,
            axes=joystick_input.axes,
            buttons=buttons,
            mode_switched=switched,
        )


def neutral_command() -> JoystickCommand:
    """The command of an idle joystick in mode 1 (for observations before any input)."""
    return JoystickCommand(
        twist=np.zeros(6),
        finger_vel=0.0,
        mode=Mode.POSITION,
        home_request=False,
        axes=np.zeros(3),
        buttons=(False, False),
    )


__all__ = [
    "AXIS_FORWARD",
    "AXIS_LEFT",
    "AXIS_TWIST",
    "BUTTON_LEFT",
    "BUTTON_RIGHT",
    "COMMAND_DIM",
    "COMMAND_LAYOUT",
    "JoystickCommand",
    "JoystickConfig",
    "JoystickInput",
    "JoystickInterface",
    "Mode",
    "angular_ee2_to_axes",
    "apply_dead_zone",
    "axes_to_angular_ee2",
    "axes_to_linear",
    "button_for_mode",
    "ee2_frame",
    "linear_to_axes",
    "mode_after_press",
    "neutral_command",
    "vector_norm",
]
