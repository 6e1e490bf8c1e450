"""A person at the controls: keyboard and gamepad/joystick adapters.

Each adapter answers ``poll() -> JoystickInput`` like a simulated user's ``act``, and
:class:`PersonUser` plugs an adapter into the environments' ``user=`` slot. Devices
are injected (a pygame joystick, a key-event callback), so the adapters are tested
without hardware.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from jaco_env.users.core import UserModel, UserView
from jaco_env.users.joystick import (
    AXIS_FORWARD,
    AXIS_LEFT,
    AXIS_TWIST,
    JoystickInput,
)

# GLFW key codes (what ``mujoco.viewer``'s ``key_callback`` receives).
KEY_UP, KEY_DOWN, KEY_LEFT, KEY_RIGHT = 265, 264, 263, 262

# The MuJoCo viewer binds nearly every letter to a display option: the layout uses
# letters whose option lives in ``MjvOption`` (the session puts it back after each
# key) and none of the rendering ones (S, W, R, L, K, G, /, comma), which it cannot.

#: Default keyboard layout: key code -> (axis, value) for the stick.
DEFAULT_AXIS_KEYS: dict[int, tuple[int, float]] = {
    KEY_UP: (AXIS_FORWARD, 1.0),
    KEY_DOWN: (AXIS_FORWARD, -1.0),
    KEY_LEFT: (AXIS_LEFT, 1.0),
    KEY_RIGHT: (AXIS_LEFT, -1.0),
    ord("Q"): (AXIS_TWIST, 1.0),
    ord("E"): (AXIS_TWIST, -1.0),
}
#: Default keyboard layout: key code -> buttons it presses (left, right). ``L`` is the
#: right button of the first layout, still accepted (in the viewer it also toggles
#: additive rendering, so the help names ``X``).
DEFAULT_BUTTON_KEYS: dict[int, tuple[bool, bool]] = {
    ord("Z"): (True, False),
    ord("X"): (False, True),
    ord("H"): (True, True),
    ord("L"): (False, True),
}
#: Key that centres the stick at once.
KEY_STOP = ord("C")

#: The default layout in words: (keys, what they do), for help texts.
KEYBOARD_HELP: tuple[tuple[str, str], ...] = (
    ("Arrows", "stick: up = forward, left = left"),
    ("Q / E", "twist: counter-clockwise / clockwise"),
    ("Z", "left button: mode 1 <-> 3 (fingers)"),
    ("X", "right button: mode 1 <-> 2 (orientation)"),
    ("H", "both buttons: home"),
    ("C", "centre the stick"),
)


class KeyboardAdapter:
    """Joystick from key presses (e.g. the MuJoCo viewer's ``key_callback``).

    A window system reports presses and auto-repeats but not releases, so a stick
    key deflects its axis fully for ``hold_s`` after its last press or repeat;
    holding the key keeps the axis deflected, the opposite key or ``C`` centres it.
    A button key presses its button(s) for exactly one poll (one rising edge); ``H``
    presses both (home). :data:`KEYBOARD_HELP` describes the default layout.

    Args:
        hold_s: how long a key press deflects the stick (s); longer than the
            keyboard's auto-repeat delay.
        clock: monotonic clock (s), injectable for tests.
        axis_keys: key code -> (axis index, value).
        button_keys: key code -> (left, right) pressed.
    """

    def __init__(
        self,
        hold_s: float = 0.6,
        clock: Callable[[], float] = time.monotonic,
        axis_keys: dict[int, tuple[int, float]] | None = None,
        button_keys: dict[int, tuple[bool, bool]] | None = None,
    ):
        self.hold_s = float(hold_s)
        self.clock = clock
        self.axis_keys = dict(DEFAULT_AXIS_KEYS if axis_keys is None else axis_keys)
        self.button_keys = dict(DEFAULT_BUTTON_KEYS if button_keys is None else button_keys)
        self._lock = threading.Lock()
        self._axis_value = np.zeros(3)
        self._axis_until = np.full(3, -np.inf)
        self._pending: list[tuple[bool, bool]] = []
        self._pressed_last = False

    @property
    def keys(self) -> frozenset[int]:
        """Every key code of the layout (stick, buttons and the centring key)."""
        return frozenset((*self.axis_keys, *self.button_keys, KEY_STOP))

    def key_callback(self, keycode: int) -> None:
        """Handle one key press or auto-repeat (unknown keys are ignored)."""
        now = self.clock()
        with self._lock:
            if keycode in self.axis_keys:
                axis, value = self.axis_keys[keycode]
                self._axis_value[axis] = value
                self._axis_until[axis] = now + self.hold_s
            elif keycode in self.button_keys:
                self._pending.append(self.button_keys[keycode])
            elif keycode == KEY_STOP:
                self._axis_until[:] = -np.inf

    def poll(self) -> JoystickInput:
        """The joystick state now; each queued button press is reported once."""
        now = self.clock()
        with self._lock:
            axes = np.where(self._axis_until > now, self._axis_value, 0.0)
            if self._pending and not self._pressed_last:
                buttons = self._pending.pop(0)
                self._pressed_last = True
            else:
                # A released poll after each press, so the next press is a new edge.
                buttons = (False, False)
                self._pressed_last = False
        return JoystickInput(axes=axes, buttons=buttons)


@dataclass(frozen=True)
class GamepadLayout:
    """Which device axes and buttons make the thesis joystick (SDL/pygame numbering)."""

    axes: tuple[int, int, int] = (0, 1, 2)
    """Device axis of [left/right, forward/back, twist]; a 3-axis stick has twist on
    axis 2, a gamepad might use the right stick's x (often 3)."""
    signs: tuple[float, float, float] = (-1.0, -1.0, -1.0)
    """Sign turning each device axis into the convention (+ left, + forward, + CCW);
    SDL reports right, back and clockwise as positive."""
    buttons: tuple[int, int] = (4, 5)
    """Device buttons of (left, right); 4/5 are the shoulder buttons of most pads."""
    dead_zone: float = 0.0
    """Extra per-axis dead zone of a worn device (fraction), before the interface's."""


class GamepadAdapter:
    """Joystick from a real joystick or gamepad through pygame (optional dependency).

    Args:
        device: an object with ``get_axis(i)`` and ``get_button(i)`` (a
            ``pygame.joystick.Joystick``); opened with pygame if None.
        layout: axis and button mapping.
        pump: called before each read to process device events (``pygame.event.pump``
            if the device was opened here).
    """

    def __init__(self, device=None, layout: GamepadLayout | None = None, pump=None):
        self.layout = layout or GamepadLayout()
        if device is None:
            device, pump = _open_pygame_joystick()
        self.device = device
        self.pump = pump

    def poll(self) -> JoystickInput:
        """The device's current axes and buttons in the thesis convention."""
        if self.pump is not None:
            self.pump()
        lay = self.layout
        raw = np.array([float(self.device.get_axis(i)) for i in lay.axes])
        axes = np.clip(raw * np.asarray(lay.signs), -1.0, 1.0)
        axes[np.abs(axes) < lay.dead_zone] = 0.0
        buttons = tuple(bool(self.device.get_button(i)) for i in lay.buttons)
        return JoystickInput(axes=axes, buttons=buttons)


def _open_pygame_joystick():
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - depends on the machine
        raise ImportError(
            "GamepadAdapter needs pygame for a real device: pip install pygame"
        ) from exc
    pygame.init()
    pygame.joystick.init()
    if pygame.joystick.get_count() == 0:  # pragma: no cover - needs hardware
        raise RuntimeError("no joystick or gamepad found by pygame")
    device = pygame.joystick.Joystick(0)
    device.init()
    return device, pygame.event.pump


class PersonUser(UserModel):
    """A person driving through an adapter, usable as an environment's ``user``.

    Args:
        adapter: anything with ``poll() -> JoystickInput``.
    """

    def __init__(self, adapter):
        self.adapter = adapter

    def act(self, view: UserView) -> JoystickInput:
        return self.adapter.poll()

    def __getstate__(self):
        raise TypeError("a PersonUser holds a live input device and cannot be pickled")

    def __deepcopy__(self, memo):
        # One person, one device: a copy (e.g. of the env spec by gymnasium) shares them.
        return self


__all__ = [
    "DEFAULT_AXIS_KEYS",
    "DEFAULT_BUTTON_KEYS",
    "KEYBOARD_HELP",
    "KEY_STOP",
    "GamepadAdapter",
    "GamepadLayout",
    "KeyboardAdapter",
    "PersonUser",
]
