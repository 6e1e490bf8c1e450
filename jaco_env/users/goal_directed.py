"""The competent simulated user: a P-controller in the joystick's own axes that works
one mode at a time and pays time to switch modes (Javdani et al. 2018; switching time
after Herlant et al. 2016)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import rotation_error
from jaco_env.users.core import UserModel, UserView, clip_norm
from jaco_env.users.joystick import (
    AXIS_LEFT,
    JoystickInput,
    Mode,
    angular_ee2_to_axes,
    button_for_mode,
    ee2_frame,
    linear_to_axes,
    vector_norm,
)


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
    squeeze_time_s: float = 0.3
    """Pick-up: how long the user keeps closing the hand after it holds the object,
    before switching to mode 1 to lift (s)."""
    lift_margin_m: float = 0.03
    """Pick-up: the user lifts to ``lift_height_m`` plus this margin (m)."""
    place_carry_lift_m: float = 0.30
    """With ``task="place"``: the lift (m) at which the user carries the object (its
    base over the tallest object of the scene, the bottle's 0.265 m) ..."""
    place_over_m: float = 0.015
    """... it lowers once the hand is this near the spot in the table plane (m) ..."""
    place_set_down_m: float = 0.01
    """... opens the hand once the object is this near its rest height (m) ..."""
    place_open_s: float = 0.5
    """... keeps opening this long after the object left the grasp (s) ..."""
    place_withdraw_m: float = 0.12
    """... and, the object let go, draws the hand back this far along its approach axis
    (m) ..."""
    place_withdraw_up_m: float = 0.04
    """... and up this much (m), then stops."""
    drink_gap_m: float = 0.01
    """With ``task="drink"``: the user brings the rim this far in front of the mouth
    (m) ..."""
    drink_turn_m: float = 0.30
    """... turns the hand to the drink pose with the rim this far out in front of the
    face (m: turned where it was grasped, over the table, the hand hit the arm's joint
    boxes and slid away; nearer the face, the turning hand swept into it) ..."""
    drink_turn_near_m: float = 0.03
    """... once the rim is this near that point (m) ..."""
    drink_level_rad: float = 0.17
    """... levelling the hand on the way whenever it tilts more than this (rad; the task
    fails a cup tilted 15 deg) ..."""
    drink_stand_off_m: float = 0.12
    """... through the point this much farther out along the face's direction (m) ..."""
    drink_done_m: float = 0.004
    """... and lets go of the stick once the rim is this near its point (m) ..."""
    drink_slow_m: float = 0.20
    """... moving at most ``drink_slow_deflection`` of a full push while the rim is
    within this distance of the mouth (m) ..."""
    drink_slow_deflection: float = 0.35
    """... (0.07 m/s with the default joystick, under the task's 0.1 m/s near the
    face)."""
    pickup_min_deflection: float = 0.15
    """Pick-up: the least stick deflection the user applies while it still corrects
    (the grasp needs the last millimetres, which a pure P-controller would leave to
    deflections inside the joystick's dead zone, and stall)."""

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
    grasp task close the fingers in mode 3. With the pick-up task
    (``view.task == "pickup"``), once the hand holds the object the user keeps closing
    for ``squeeze_time_s``, switches back to mode 1 and lifts (a P-controller on the
    lift, to ``view.lift_height_m + lift_margin_m``), then lets go of the stick; holding
    an object that is not (or no longer) its goal, it opens the hand in mode 3. With the
    place task (``view.task == "place"``) it grasps the same way, then in mode 1 lifts
    to ``place_carry_lift_m``, carries the object over ``view.place_target``, lowers
    it until it is ``place_set_down_m`` from its rest height, opens the hand in mode 3
    (``place_open_s`` longer once the object is out of the grasp) and, in mode 1,
    draws the hand back ``place_withdraw_m`` along its approach axis and
    ``place_withdraw_up_m`` up. Each switch is ``switch_time_s`` of idle stick followed
    by one button press. The mode is read from the view, so presses lost to lag or
    extra presses from noise are corrected.
    """

    def __init__(self, params: GoalDirectedParams | None = None):
        self.params = params or GoalDirectedParams()
        self._switch_steps = 0
        self._pause_left = -1
        self._switching = False
        self._squeeze_steps = 0
        self._held_steps = 0
        self._lowering = False
        self._opening = False
        self._withdraw_to: np.ndarray | None = None
        self._open_steps = 0
        self._drink_stage = "lift"
        self._drink_returning = False

    def reset(self, rng, *, goal_index=0, n_goals=1, dt_s):
        super().reset(rng, goal_index=goal_index, n_goals=n_goals, dt_s=dt_s)
        self._switch_steps = max(round(self.params.switch_time_s / dt_s), 0)
        self._squeeze_steps = max(round(self.params.squeeze_time_s / dt_s), 0)
        self._pause_left = -1
        self._switching = False
        self._held_steps = 0
        self._lowering = False
        self._opening = False
        self._withdraw_to = None
        self._open_steps = max(round(self.params.place_open_s / dt_s), 0)
        self._drink_stage = "lift"
        self._drink_returning = False

    @property
    def is_switching(self) -> bool:
        return self._switching

    def errors(self, view: UserView) -> tuple[np.ndarray, np.ndarray]:
        """Position error (3,), m, and rotation vector (3,), rad, to the user's goal."""
        goal = np.asarray(view.candidate_goals[self._goal_index], dtype=float)
        return goal[:3] - view.ee_pos, rotation_error(goal[3:7], view.ee_quat)

    def desired_mode(self, view: UserView) -> Mode | None:
        """The mode the user wants to be in; ``None`` when it has nothing left to do."""
        return self._choose_mode(view, *self.errors(view))

    def drive(self, view: UserView, mode: Mode) -> np.ndarray:
        """Stick deflection (3,) that moves towards the goal in ``mode``."""
        return self._deflection(view, mode, *self.errors(view))

    def act(self, view: UserView) -> JoystickInput:
        if view.homing:
            self._pause_left, self._switching = -1, False
            return JoystickInput()
        self._held_steps = self._held_steps + 1 if view.held_lift_m is not None else 0
        e_pos, e_rot = self.errors(view)
        target = self._choose_mode(view, e_pos, e_rot)
        if target is None or target == view.mode:
            self._pause_left, self._switching = -1, False
            if target is None:
                return JoystickInput()
            return JoystickInput(axes=self._deflection(view, target, e_pos, e_rot))
        self._switching = True
        if self._pause_left < 0:
            self._pause_left = self._switch_steps
        if self._pause_left > 0:
            self._pause_left -= 1
            return JoystickInput()
        self._pause_left = -1
        return JoystickInput.press(button_for_mode(view.mode, target))

    def _place_mode(self, view: UserView) -> Mode | bool | None:
        """The mode of the place task's carry, set-down, release and withdraw; False
        while the user still has to reach and grasp its goal."""
        p = self.params
        if self._withdraw_to is not None:  # let go: draw the hand back, then stop
            far = vector_norm(self._withdraw_to - view.ee_pos) > p.position_done_m
            return Mode.POSITION if far else None
        if view.held_index not in (None, self._goal_index):
            return Mode.FINGERS  # holding what it does not want: open the hand
        if view.held_lift_m is None:
            if self._opening and self._open_steps > 0:  # open the hand wide first
                self._open_steps -= 1
                return Mode.FINGERS
            if self._opening:  # the hand opened on the spot: back off along the approach
                back = np.array([*view.ee_rot[:2, 2], 0.0])
                back *= p.place_withdraw_m / max(vector_norm(back), 1e-9)
                self._withdraw_to = view.ee_pos - back + np.array([0, 0, p.place_withdraw_up_m])
                return Mode.POSITION
            return False
        if self._opening:
            return Mode.FINGERS
        if self._held_steps <= self._squeeze_steps and view.mode == Mode.FINGERS:
            return Mode.FINGERS  # squeeze a little longer
        over = vector_norm(view.place_target[:2] - view.ee_pos[:2]) < p.place_over_m
        lifted = view.held_lift_m >= p.place_carry_lift_m - p.lift_margin_m
        self._lowering = self._lowering or (over and lifted)
        if self._lowering and view.held_lift_m < p.place_set_down_m:
            self._opening = True
            return Mode.FINGERS
        return Mode.POSITION

    def _place_axes(self, view: UserView) -> np.ndarray:
        """The mode-1 deflection of the place task's carry, set-down and withdraw."""
        p = self.params
        if self._withdraw_to is not None:
            e = self._withdraw_to - view.ee_pos
        else:
            xy = view.place_target[:2] - view.ee_pos[:2]
            rise = p.place_carry_lift_m - view.held_lift_m
            if self._lowering:
                e = np.array([xy[0], xy[1], -view.held_lift_m])
            elif rise > p.lift_margin_m:  # up first, over the other objects
                e = np.array([0.0, 0.0, rise])
            else:
                e = np.array([xy[0], xy[1], rise])
        return linear_to_axes(p.position_gain_per_m * e)

    def _drink_mode(self, view: UserView) -> Mode | bool | None:
        """The mode of the drink task's lift, turn, carry and offer (the stage in
        ``_drink_stage``); False while the user still has to reach and grasp its goal."""
        p = self.params
        if view.held_index not in (None, self._goal_index):
            return Mode.FINGERS  # holding what it does not want: open the hand
        if view.held_lift_m is None or view.held_rim is None:
            return False
        if self._held_steps <= self._squeeze_steps and view.mode == Mode.FINGERS:
            return Mode.FINGERS  # squeeze a little longer
        turn = vector_norm(rotation_error(view.drink_pose[3:7], view.ee_quat))
        stage = self._drink_stage
        if stage in ("lift", "approach"):  # the hand tilted on the way: level it first
            limit = p.orientation_done_rad if self._drink_returning else p.drink_level_rad
            self._drink_returning = vector_norm(_level_error(view.ee_rot)) > limit
            if self._drink_returning:
                return Mode.ORIENTATION
        if stage == "lift" and view.held_lift_m >= p.place_carry_lift_m - p.lift_margin_m:
            stage = "approach"
        near = vector_norm(self._drink_error(view, stage)) < p.drink_turn_near_m
        if stage == "approach" and near:
            stage = "turn"
        if stage == "turn" and turn < p.orientation_done_rad:
            stage = "carry"
        if stage in ("carry", "offer"):  # the hand drifted: turn it back, then go on
            limit = p.orientation_done_rad if self._drink_returning else p.orientation_redo_rad
            self._drink_returning = turn > limit
            if self._drink_returning:
                return Mode.ORIENTATION
        if stage == "carry" and vector_norm(self._drink_error(view, stage)) < p.position_done_m:
            stage = "offer"
        if stage == "offer" and vector_norm(self._drink_error(view, stage)) < p.drink_done_m:
            stage = "hold"
        self._drink_stage = stage
        if stage == "hold":
            return None
        return Mode.ORIENTATION if stage == "turn" else Mode.POSITION

    def _drink_error(self, view: UserView, stage: str) -> np.ndarray:
        """Where the rim of the held object should go, from where it is (3,), m: up in
        the lift, out in front of the face (``drink_turn_m``) to turn the hand, to the
        stand-off point in the carry, in front of the mouth in the offer."""
        p = self.params
        if stage == "lift":
            return np.array([0.0, 0.0, p.place_carry_lift_m - view.held_lift_m])
        out = {"approach": p.drink_turn_m, "turn": p.drink_turn_m, "carry": p.drink_stand_off_m}
        point = view.mouth + (p.drink_gap_m + out.get(stage, 0.0)) * view.face_direction
        return point - view.held_rim

    def _drink_axes(self, view: UserView, mode: Mode) -> np.ndarray:
        """The deflection of the drink task's stages (slow near the mouth)."""
        p = self.params
        if mode == Mode.ORIENTATION:
            e_rot = rotation_error(view.drink_pose[3:7], view.ee_quat)
            if self._drink_stage in ("lift", "approach"):
                e_rot = _level_error(view.ee_rot)
            frame = ee2_frame(view.ee_rot)
            return angular_ee2_to_axes(frame.T @ (p.orientation_gain_per_rad * e_rot))
        axes = linear_to_axes(p.position_gain_per_m * self._drink_error(view, self._drink_stage))
        if vector_norm(view.held_rim - view.mouth) < p.drink_slow_m:
            axes = clip_norm(axes, p.drink_slow_deflection)
        return axes

    def _choose_mode(self, view: UserView, e_pos: np.ndarray, e_rot: np.ndarray) -> Mode | None:
        p = self.params
        if view.task == "drink" and view.mouth is not None:
            mode = self._drink_mode(view)
            if mode is not False:
                return mode
        if view.task == "place" and view.place_target is not None:
            mode = self._place_mode(view)
            if mode is not False:
                return mode
        if view.task == "pickup" and view.held_index not in (None, self._goal_index):
            return Mode.FINGERS  # holding what it no longer wants: open the hand
        if view.task == "pickup" and view.held_lift_m is not None:
            if self._held_steps <= self._squeeze_steps and view.mode == Mode.FINGERS:
                return Mode.FINGERS  # squeeze a little longer
            if view.held_lift_m < view.lift_height_m + p.lift_margin_m - p.position_done_m:
                return Mode.POSITION
            return None  # lifted: hold still
        pos, rot = vector_norm(e_pos), vector_norm(e_rot)
        mode = view.mode
        # A user on its way to another mode goes on with the switch unless the error of
        # the current mode grows past its redo threshold: re-engaging whenever the arm
        # drifts back over the done threshold during the pause made the pick-up's user
        # dither at 0.05 rad for the rest of the episode (seed 81009).
        committed = self._switching and self._pause_left >= 0
        rot_done = p.orientation_redo_rad if committed else p.orientation_done_rad
        pos_done = p.position_redo_m if committed else p.position_done_m
        if mode == Mode.ORIENTATION and rot > rot_done:
            return Mode.ORIENTATION
        if mode == Mode.POSITION and pos > pos_done and rot <= p.rotate_first_rad:
            return Mode.POSITION
        if rot > p.rotate_first_rad:
            return Mode.ORIENTATION
        if pos > p.position_redo_m:
            return Mode.POSITION
        if rot > p.orientation_redo_rad:
            return Mode.ORIENTATION
        return Mode.FINGERS if view.grasp else None

    def _deflection(
        self, view: UserView, mode: Mode, e_pos: np.ndarray, e_rot: np.ndarray
    ) -> np.ndarray:
        p = self.params
        placing = view.task == "place" and (
            view.held_lift_m is not None or self._withdraw_to is not None
        )
        drinking = view.task == "drink" and view.held_rim is not None
        if mode in (Mode.POSITION, Mode.ORIENTATION) and drinking and view.held_index is not None:
            axes = self._drink_axes(view, mode)
        elif mode == Mode.POSITION and placing:
            axes = self._place_axes(view)
        elif mode == Mode.POSITION and view.task == "pickup" and view.held_lift_m is not None:
            rise = view.lift_height_m + p.lift_margin_m - view.held_lift_m
            axes = linear_to_axes(p.position_gain_per_m * np.array([0.0, 0.0, rise]))
        elif mode == Mode.POSITION:
            axes = linear_to_axes(p.position_gain_per_m * e_pos)
        elif mode == Mode.ORIENTATION:
            frame = ee2_frame(view.ee_rot)
            axes = angular_ee2_to_axes(frame.T @ (p.orientation_gain_per_rad * e_rot))
        else:
            axes = np.zeros(3)
            held_other = view.held_index not in (None, self._goal_index)
            release = (view.task in ("pickup", "place", "drink") and held_other) or self._opening
            axes[AXIS_LEFT] = -1.0 if release else 1.0
        if view.task in ("pickup", "place", "drink"):
            n = vector_norm(axes)
            if 0.0 < n < p.pickup_min_deflection:
                axes = axes * (p.pickup_min_deflection / n)
        return clip_norm(axes, p.max_deflection)


def _level_error(ee_rot: np.ndarray) -> np.ndarray:
    """The rotation vector (3,), rad, that turns the hand's y axis (up in a side grasp)
    back to the vertical: what a user levels to keep a held cup upright."""
    y = ee_rot[:, 1]
    axis = np.cross(y, (0.0, 0.0, 1.0))
    n = vector_norm(axis)
    if n < 1e-9:
        return np.zeros(3)
    return axis * (np.arctan2(n, float(y[2])) / n)


__all__ = ["GoalDirectedParams", "GoalDirectedUser"]
