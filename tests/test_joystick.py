"""The joystick interface against thesis section 4.4: mode state machine, scaling, axis
directions, home behaviour, dead zone, malformed input; and the person adapters."""

from __future__ import annotations

import numpy as np
import pytest

from jaco_env.kinematics import intuitive_frame
from jaco_env.users.adapters import (
    KEY_DOWN,
    KEY_LEFT,
    KEY_STOP,
    KEY_UP,
    GamepadAdapter,
    GamepadLayout,
    KeyboardAdapter,
)
from jaco_env.users.joystick import (
    BUTTON_LEFT,
    BUTTON_RIGHT,
    COMMAND_DIM,
    COMMAND_LAYOUT,
    JoystickCommand,
    JoystickConfig,
    JoystickInput,
    JoystickInterface,
    Mode,
    ee2_frame,
    vector_norm,
)

EYE = np.eye(3)
LEFT, RIGHT, BOTH = (True, False), (False, True), (True, True)


def _press(iface, buttons, rot=EYE):
    """A press followed by a release, as a person's finger does."""
    cmd = iface.step(JoystickInput(buttons=buttons), rot)
    iface.step(JoystickInput(), rot)
    return cmd


def _push(iface, axes, rot=EYE):
    return iface.step(JoystickInput(axes=axes), rot)


# -- state machine -----------------------------------------------------------------


def test_right_button_toggles_modes_1_and_2():
    iface = JoystickInterface()
    assert iface.mode == Mode.POSITION
    assert _press(iface, RIGHT).mode == Mode.ORIENTATION
    assert _press(iface, RIGHT).mode == Mode.POSITION
    assert iface.n_mode_switches == 2


def test_left_button_toggles_modes_1_and_3():
    iface = JoystickInterface()
    assert _press(iface, LEFT).mode == Mode.FINGERS
    assert _press(iface, LEFT).mode == Mode.POSITION


def test_third_mode_is_one_press_away():
    iface = JoystickInterface()
    _press(iface, RIGHT)
    assert _press(iface, LEFT).mode == Mode.FINGERS
    assert _press(iface, RIGHT).mode == Mode.ORIENTATION


def test_holding_a_button_switches_once():
    iface = JoystickInterface()
    cmds = [iface.step(JoystickInput(buttons=RIGHT), EYE) for _ in range(5)]
    assert [c.mode_switched for c in cmds] == [True, False, False, False, False]
    assert iface.mode == Mode.ORIENTATION


def test_both_buttons_request_home_and_block_every_command():
    iface = JoystickInterface()
    _press(iface, RIGHT)
    cmd = _press(iface, BOTH)
    assert cmd.home_request and not cmd.mode_switched
    for buttons in (LEFT, RIGHT, BOTH):
        c = iface.step(JoystickInput(axes=[1, 1, 1], buttons=buttons), EYE)
        assert c.home_request
        assert not np.any(c.twist) and c.finger_vel == 0.0
        iface.step(JoystickInput(), EYE)
    assert iface.n_mode_switches == 1
    iface.home_reached()
    cmd = _push(iface, [0, 1, 0])
    assert not cmd.home_request and cmd.mode == Mode.POSITION
    assert np.linalg.norm(cmd.twist[:3]) == pytest.approx(0.2)


# -- scaling and directions -----------------------------------------------------------


@pytest.mark.parametrize(
    ("axes", "direction"),
    [
        ([0, 1, 0], [0, -1, 0]),  # forward push: -Y of the base
        ([1, 0, 0], [1, 0, 0]),  # left push: +X
        ([0, 0, 1], [0, 0, 1]),  # counter-clockwise twist: +Z (up)
        ([-1, -1, -1], np.array([-1, 1, -1]) / np.sqrt(3)),
    ],
)
def test_mode1_axis_directions_in_base_frame(axes, direction):
    cmd = _push(JoystickInterface(), axes)
    np.testing.assert_allclose(cmd.twist[:3] / 0.2, direction, atol=1e-12)
    assert not np.any(cmd.twist[3:])


def test_mode1_speed_is_scaled_to_0_2_mps():
    iface = JoystickInterface(JoystickConfig(dead_zone=0.0))
    rng = np.random.default_rng(0)
    for axes in rng.uniform(-1, 1, (200, 3)):
        assert np.linalg.norm(_push(iface, axes).twist[:3]) <= 0.2 + 1e-12
    half = _push(iface, [0.5, 0, 0]).twist[:3]
    np.testing.assert_allclose(half, [0.1, 0, 0])


def test_mode2_rotates_about_the_intuitive_frame_within_0_4_rps():
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    frame = intuitive_frame(rot)
    iface = JoystickInterface()
    _press(iface, RIGHT, rot)
    for axes, column in (([0, 1, 0], 0), ([1, 0, 0], 1), ([0, 0, 1], 2)):
        cmd = _push(iface, axes, rot)
        # forward = roll about x2, left = pitch about y2, twist = yaw about z2
        np.testing.assert_allclose(cmd.twist[3:], 0.4 * frame[:, column], atol=1e-12)
        assert not np.any(cmd.twist[:3])
    assert np.linalg.norm(_push(iface, [1, 1, 1], rot).twist[3:]) <= 0.4 + 1e-12


def test_mode3_tilt_left_closes_right_opens():
    iface = JoystickInterface()
    _press(iface, LEFT)
    assert _push(iface, [1, 0, 0]).finger_vel > 0
    assert _push(iface, [-1, 0, 0]).finger_vel < 0
    assert _push(iface, [0, 1, 1]).finger_vel == 0.0
    assert not np.any(_push(iface, [1, 1, 1]).twist)


def test_dead_zone_is_configurable_and_continuous():
    iface = JoystickInterface(JoystickConfig(dead_zone=0.2))
    assert not np.any(_push(iface, [0.19, 0, 0]).twist)
    small = np.linalg.norm(_push(iface, [0.21, 0, 0]).twist)
    assert 0 < small < 0.01
    assert np.linalg.norm(_push(iface, [1, 0, 0]).twist) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="dead_zone"):
        JoystickConfig(dead_zone=1.0)


def test_command_vector_layout():
    iface = JoystickInterface()
    _press(iface, RIGHT)
    cmd = iface.step(JoystickInput(axes=[0.5, 0, 0], buttons=LEFT), EYE)
    v = cmd.to_vector()
    assert v.shape == (COMMAND_DIM,)
    np.testing.assert_array_equal(v[COMMAND_LAYOUT["mode_one_hot"]], [0, 0, 1])
    np.testing.assert_array_equal(v[COMMAND_LAYOUT["axes"]], [0.5, 0, 0])
    np.testing.assert_array_equal(v[COMMAND_LAYOUT["buttons"]], [1, 0])
    low, high = iface.config.command_bounds()
    assert np.all(low <= v) and np.all(v <= high)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"axes": [0, 0]}, "shape"),
        ({"axes": [0, np.nan, 0]}, "finite"),
        ({"axes": [0, 1.5, 0]}, r"\[-1, 1\]"),
        ({"axes": "abc"}, "axes"),
        ({"buttons": (True,)}, "pair"),
        ({"buttons": ("yes", 0)}, "booleans"),
    ],
)
def test_malformed_input_raises_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        JoystickInput(**kwargs)


def test_input_is_an_immutable_copy_of_what_was_given():
    source = np.array([0.5, -0.25, 1.0])
    inp = JoystickInput(axes=source, buttons=(True, False))
    source[0] = 0.0
    np.testing.assert_array_equal(inp.axes, [0.5, -0.25, 1.0])
    with pytest.raises(ValueError):
        inp.axes[0] = 0.1
    # other types and a hair beyond full deflection take the checked path, same result
    assert JoystickInput(axes=[0.5, -0.25, 1.0 + 1e-12], buttons=(1, np.bool_(False))) == inp
    assert JoystickInput(axes=np.float32([0.5, -0.25, 1.0]), buttons=[True, False]) == inp


@pytest.mark.parametrize("mode_button", [None, RIGHT, LEFT])
def test_command_vector_round_trip(mode_button):
    iface = JoystickInterface()
    if mode_button is not None:
        _press(iface, mode_button)
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    cmd = iface.step(JoystickInput(axes=[0.3, -0.6, 0.2], buttons=LEFT), rot)
    back = JoystickCommand.from_vector(cmd.to_vector())
    np.testing.assert_array_equal(back.twist, cmd.twist)
    np.testing.assert_array_equal(back.axes, cmd.axes)
    assert (back.finger_vel, back.mode, back.home_request, back.buttons) == (
        cmd.finger_vel,
        cmd.mode,
        cmd.home_request,
        cmd.buttons,
    )
    assert not back.mode_switched
    np.testing.assert_array_equal(
        JoystickCommand.from_vector(cmd.to_vector()[None]).twist, back.twist
    )
    _press(iface, BOTH)
    assert JoystickCommand.from_vector(iface.step(JoystickInput(), rot).to_vector()).home_request


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda v: v[:-1], "shape"),
        (lambda v: np.stack([v, v]), "shape"),
        (lambda v: np.where(np.arange(COMMAND_DIM) == 3, np.nan, v), "NaN"),
        (lambda v: np.where(np.arange(COMMAND_DIM) == 0, np.inf, v), "NaN or inf"),
        (lambda v: np.where(np.isin(np.arange(COMMAND_DIM), [7, 8, 9]), 0.0, v), "no active mode"),
    ],
)
def test_command_vector_decoding_errors(edit, message):
    vector = JoystickInterface().step(JoystickInput(axes=[0, 1, 0]), EYE).to_vector()
    with pytest.raises(ValueError, match=message):
        JoystickCommand.from_vector(edit(vector))


def test_vector_norm_is_numpys_to_the_bit():
    rng = np.random.default_rng(3)
    vectors = rng.standard_normal((2000, 6)) * rng.uniform(1e-6, 1e3, (2000, 1))
    for v in vectors:
        assert vector_norm(v[:3]) == float(np.linalg.norm(v[:3]))
        assert vector_norm(v[::2]) == float(np.linalg.norm(v[::2]))  # strided: numpy's path
    assert vector_norm([3, 4]) == 5.0


def test_ee2_frame_is_the_intuitive_frame_read_only():
    rng = np.random.default_rng(4)
    for _ in range(50):
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        rot = q * np.sign(np.linalg.det(q))
        frame = ee2_frame(rot)
        np.testing.assert_array_equal(frame, intuitive_frame(rot))
        np.testing.assert_array_equal(ee2_frame(rot, 0.5), intuitive_frame(rot, 0.5))
        assert not frame.flags.writeable
    with pytest.raises(ValueError, match="3, 3"):
        ee2_frame(np.eye(4))


def test_interface_rejects_non_input():
    with pytest.raises(ValueError, match="JoystickInput"):
        JoystickInterface().step(np.zeros(3), EYE)


# -- adapters with injected events ------------------------------------------------


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_keyboard_adapter_holds_axes_and_releases_after_timeout():
    clock = _Clock()
    kb = KeyboardAdapter(hold_s=0.5, clock=clock)
    kb.key_callback(KEY_UP)
    kb.key_callback(KEY_LEFT)
    np.testing.assert_array_equal(kb.poll().axes, [1, 1, 0])
    clock.t = 0.4
    kb.key_callback(KEY_UP)  # auto-repeat keeps it deflected
    clock.t = 0.7
    np.testing.assert_array_equal(kb.poll().axes, [0, 1, 0])
    kb.key_callback(KEY_DOWN)
    np.testing.assert_array_equal(kb.poll().axes, [0, -1, 0])
    kb.key_callback(KEY_STOP)
    np.testing.assert_array_equal(kb.poll().axes, [0, 0, 0])
    kb.key_callback(12345)  # unknown keys are ignored
    assert kb.poll() == JoystickInput()


def test_keyboard_buttons_give_one_rising_edge_each_and_drive_the_interface():
    kb = KeyboardAdapter(clock=_Clock())
    iface = JoystickInterface()
    kb.key_callback(ord("L"))
    kb.key_callback(ord("L"))
    polls = [kb.poll() for _ in range(5)]
    released = (False, False)
    assert [p.buttons for p in polls] == [RIGHT, released, RIGHT, released, released]
    for p in polls:
        iface.step(p, EYE)
    assert iface.mode == Mode.POSITION and iface.n_mode_switches == 2
    kb.key_callback(ord("H"))
    assert iface.step(kb.poll(), EYE).home_request


class _FakePad:
    def __init__(self, axes, buttons):
        self.axes, self.buttons = axes, buttons
        self.pumped = 0

    def get_axis(self, i):
        return self.axes[i]

    def get_button(self, i):
        return self.buttons[i]


def test_gamepad_adapter_maps_axes_signs_and_buttons():
    pad = _FakePad(axes=[-0.5, -1.0, 0.3, 0.9], buttons=[0, 0, 0, 0, 1, 0])
    calls = []
    adapter = GamepadAdapter(pad, pump=lambda: calls.append(1))
    inp = adapter.poll()
    np.testing.assert_allclose(inp.axes, [0.5, 1.0, -0.3])  # SDL: left/up negative
    assert inp.buttons == (True, False) and calls == [1]
    layout = GamepadLayout(axes=(0, 1, 3), signs=(-1, -1, 1), buttons=(5, 4), dead_zone=0.6)
    inp = GamepadAdapter(pad, layout=layout).poll()
    np.testing.assert_allclose(inp.axes, [0.0, 1.0, 0.9])
    assert inp.buttons == (False, True)
    assert BUTTON_LEFT == 0 and BUTTON_RIGHT == 1
