"""The NMPC expert for the drawer task (``JacoDrawer-v0``): approach the handle, close
the hand on it, pull the drawer open along its axis, open the hand and withdraw, with
every NMPC constraint (ground, speed, joints, line of sight, obstacles: the cabinet's
capsules of the observation) on throughout.

:class:`DrawerExpert` drives one episode at a time; its phases, each a reference for
the one NMPC (:class:`policies.nmpc.NMPCExpert`), in the style of
:class:`policies.assist.grasping.PickUpExpert`:

- ``approach``: the handle's grasp pose (``desired_goal``: it follows the drawer)
  through the pre-grasp funnel (:func:`policies.core.references.approach_target`: the
  hand comes in along the drawer's axis), the hand open; it ends within
  ``grasp_position_m`` and ``grasp_orientation_deg`` of the grasp pose. An approach
  that stalls (``stall_s`` without ``stall_progress_m`` of progress) heads for a
  detour waypoint ``detour_out_m`` out along the drawer's axis first (``detour_s``),
  then goes on;
- ``close``: the grasp pose held in the weight mode of joystick mode 3 (``fingers``:
  the arm keeps still while the hand works), the fingers closing, until the thumb and
  another finger touch the handle for ``grasp_confirm_s``; after ``close_timeout_s``
  without that the hand reopens in place for ``reopen_s`` and the approach starts over;
- ``pull``: the handle's grasp pose (across the axis: the hand stays centred on the
  handle) carried along ``drawer_axis`` to ``pull_lead_m`` ahead of the EE (the
  carrot the NMPC tracks: the lead sets the pull's speed, ~9 cm/s, under the NMPC's
  EE speed bound), never past the opening ``pull_to_m``, the fingers closing (the
  worm-geared grip holds only while driven). The lead shrinks in proportion to the
  measured ``pull_force_n``, to 0 (hold) at ``pull_force_hold_n``, under the task's
  bound, so a stiff drawer is eased open, not yanked: with the drawer's dry friction
  raised from 5 to 30 N the pull still kept under the 40 N bound (at most 38.5 N,
  tuning seeds 310000-310019, 20 of 20 opened); a drawer that needs more than the
  bound cannot be opened within it (at 60 N every pull passed it). It ends once the
  drawer is ``pull_done_m`` open; a grasp lost on the way (the thumb or both other
  fingers off the handle for ``regrasp_s``) reopens the hand and starts the approach
  over on the handle where it is now;
- ``release``: the EE pose at the pull's end held in the weight mode of joystick mode
  3, the hand opening, for at least ``release_min_s`` and until no finger has touched
  the handle for ``release_confirm_s``;
- ``withdraw``: that pose drawn back ``withdraw_m`` along the drawer's axis (the hand's
  approach axis, reversed) and raised ``withdraw_up_m``, the hand open; held once
  reached.

The line of sight (eq. 4.4) is kept to the handle (``occlusion_target``) throughout.
:attr:`phase_log` lists the phase of every call since the reset, :attr:`detours` counts
the stalled approaches' detours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from jaco_env.kinematics import quat_z_axis
from jaco_env.robot import STATE_LAYOUT
from jaco_env.tasks.pickup_scene import is_grasp
from policies.assist.grasping import at_grasp, expert_nmpc
from policies.core.observation import finite_entry, obstacle_rows, require_keys
from policies.core.policy import Policy
from policies.core.references import approach_target
from policies.nmpc import NMPCConfig, NMPCExpert

__all__ = ["DRAWER_PHASES", "DrawerConfig", "DrawerExpert"]

#: The phases, in task order.
DRAWER_PHASES = ("approach", "close", "pull", "release", "withdraw")
#: The observation entries the expert reads.
KEYS = (
    "observation",
    "desired_goal",
    "drawer_axis",
    "drawer_opening_m",
    "finger_contacts",
    "pull_force_n",
)


@dataclass(frozen=True)
class DrawerConfig:
    """When each phase ends, and what it commands."""

    grasp_position_m: float = 0.01
    """Close the hand once the EE is this near the handle's grasp position (m) ..."""
    grasp_orientation_deg: float = 5.0
    """... and this near its orientation (deg)."""
    grasp_depth_m: float = 0.0
    """The EE's target sits this far beyond the handle's grasp pose along its approach
    axis (m; negative: short of it)."""
    grasp_confirm_s: float = 0.3
    """The thumb and another finger on the handle this long before the pull (s)."""
    close_timeout_s: float = 2.5
    """Closing longer than this without a grasp reopens the hand (s)."""
    reopen_s: float = 1.0
    """How long the hand opens in place before the next approach (s)."""
    pull_lead_m: float = 0.03
    """The pull's target leads the EE by this along the drawer's axis (m), with no
    pull force."""
    pull_to_m: float = 0.19
    """The pull's target never asks for more opening than this (m; the drawer's stop is
    at 0.22, the task's success at 0.15)."""
    pull_done_m: float = 0.18
    """The pull ends once the drawer is this far open (m)."""
    pull_force_hold_n: float = 25.0
    """The pull's lead falls to 0 (the arm holds) at this measured pull force (N; the
    task's bound is 40 N by default)."""
    regrasp_s: float = 0.3
    """A grasp lost this long in the pull starts the approach over (s)."""
    release_min_s: float = 0.5
    """The hand opens at least this long (s) ..."""
    release_confirm_s: float = 0.3
    """... and until no finger has touched the handle for this long (s)."""
    withdraw_m: float = 0.12
    """How far the hand draws back along the drawer's axis (m) ..."""
    withdraw_up_m: float = 0.04
    """... and up (m)."""
    stall_s: float = 2.0
    """An approach whose distance to its target has not fallen by ``stall_progress_m``
    in this long (s) ..."""
    stall_progress_m: float = 0.01
    """... (m) ..."""
    stall_far_m: float = 0.05
    """... while still farther than this from it (m) is stalled: the NMPC sat in a
    local minimum with the elbow folded to joint 3's lower box (0.38 rad) and joint 2
    at its own (2.50), the EE ~0.35 m short of the pre-grasp, all slacks 0, for good
    (tuning seeds 9, 22, 158 of 0-199: the cabinet at x >= 0.29 m turned toward +x;
    76 and 310013 came to it too, and got out by themselves)."""
    detour_out_m: float = 0.25
    """A stalled approach heads for the handle's grasp pose drawn this far out along
    the drawer's axis (m; about twice the funnel's 0.12) ..."""
    detour_reach_m: float = 0.03
    """... until within this of it (m) ..."""
    detour_s: float = 3.0
    """... or for at most this long (s), then the funnel again (the stall watch anew):
    the swing out unfolded the elbow (seeds 9, 22, 158 opened, 0 violations; 0.20 and
    0.30 m, or a 1.5 or 3 s stall, did as well on them)."""
    finger_velocity_radps: float = 1.0
    """Finger command while closing and holding (+) and opening (-), rad/s."""
    approach_mode: str | None = None
    """NMPC weight mode of the approach, the pull and the withdraw (None: the config's
    ``default_mode``)."""
    close_mode: str = "fingers"
    """NMPC weight mode while the hand closes and opens (the thesis's joystick mode 3)."""

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("approach_mode", "close_mode", "grasp_depth_m"):
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{f.name} must be a positive number, got {value!r}")
        if not self.pull_done_m <= self.pull_to_m:
            raise ValueError("pull_done_m must be at most pull_to_m")


class DrawerExpert(Policy):
    """Autonomous drawer opening with the NMPC (SB3 ``predict``), one episode at a time.

    Args:
        control_dt: the env's control period (s); sets the NMPC's ``control_dt_s``.
        config: the phase settings.
        nmpc_config: the NMPC's configuration (default: ``NMPCConfig()`` at
            ``control_dt``); its ``control_dt_s`` must equal ``control_dt``.
        expert: an existing NMPC to drive instead of building one.
    """

    def __init__(
        self,
        control_dt: float = 0.05,
        config: DrawerConfig | None = None,
        nmpc_config: NMPCConfig | None = None,
        expert: NMPCExpert | None = None,
    ):
        self.config = config if config is not None else DrawerConfig()
        self.expert = expert = expert_nmpc(control_dt, nmpc_config, expert)
        self.dt = float(control_dt)
        self._approach_mode = self.config.approach_mode or expert.config.default_mode
        self.reset()

    def reset(self) -> None:
        """Start an episode: cold NMPC, first approach."""
        self.expert.reset()
        self.phase = "approach"
        self._phase_steps = 0
        self._count = 0
        self._reopen_steps = 0
        self._held: np.ndarray | None = None
        self._watch_stall()
        self.attempt = 1
        self.detours = 0
        self.phase_log: list[str] = []

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_steps, self._count = phase, 0, 0

    def _watch_stall(self) -> None:
        self._best, self._stalled, self._detour_steps = math.inf, 0, 0

    def _steps(self, seconds: float) -> int:
        return max(1, round(seconds / self.dt))

    def _start_over(self) -> None:
        self._enter("approach")
        self._reopen_steps = self._steps(self.config.reopen_s)
        self._watch_stall()
        self.attempt += 1

    def _predict(self, observation, deterministic):
        """The action (7,) for one ``JacoDrawer-v0`` observation.

        Raises:
            TypeError, KeyError: not a dict, or an entry of ``JacoDrawer-v0`` missing.
            ValueError: a batch of more than one, or entries with NaN or inf.
        """
        require_keys(observation, KEYS, "DrawerExpert.predict")
        for key in KEYS:
            finite_entry(observation, key)
        cfg = self.config
        robot = np.asarray(observation["observation"], dtype=float)
        grasp = np.asarray(observation["desired_goal"], dtype=float).reshape(7).copy()
        grasp[:3] += cfg.grasp_depth_m * quat_z_axis(grasp[3:7])
        axis = np.asarray(observation["drawer_axis"], dtype=float).reshape(3)
        opening = float(np.asarray(observation["drawer_opening_m"], dtype=float).reshape(-1)[0])
        force = float(np.asarray(observation["pull_force_n"], dtype=float).reshape(-1)[0])
        contacts = np.asarray(observation["finger_contacts"], dtype=float).reshape(3) > 0.5
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pos, ee_quat = robot[STATE_LAYOUT["ee_pos"]], robot[STATE_LAYOUT["ee_quat"]]
        grasped = is_grasp(contacts)
        self._advance(ee_pos, ee_quat, grasp, grasped, opening, contacts)

        finger = cfg.finger_velocity_radps
        mode = self._approach_mode
        if self.phase == "approach":
            finger = -finger
            if self._reopen_steps > 0:  # open in place before the next approach
                self._reopen_steps -= 1
                target, mode = np.r_[ee_pos, ee_quat], cfg.close_mode
            else:
                target = self._approach(ee_pos, ee_quat, grasp, axis)
        elif self.phase == "close":
            target, mode = grasp, cfg.close_mode
        elif self.phase == "pull":
            target = grasp.copy()  # centred on the handle across the axis
            along = float((ee_pos - grasp[:3]) @ axis) + self._pull_lead(force, opening)
            target[:3] += along * axis
        elif self.phase == "release":
            target, mode, finger = self._held, cfg.close_mode, -finger
        else:  # withdraw
            target = self._held.copy()
            target[:3] += cfg.withdraw_m * axis + np.array([0.0, 0.0, cfg.withdraw_up_m])
            finger = -finger
        u = self.expert.solve(
            qpos,
            target,
            mode=mode,
            occlusion_target_m=self.expert.occlusion_target(grasp),
            obstacles=obstacle_rows(observation),
            fingers=robot[STATE_LAYOUT["finger_qpos"]],
            qvel=robot[STATE_LAYOUT["qvel"]],
        )
        self._phase_steps += 1
        self.phase_log.append(self.phase)
        return np.append(u, finger)

    def _approach(self, ee_pos, ee_quat, grasp, axis) -> np.ndarray:
        """The approach's target (7,): the funnel's (:func:`approach_target`), watched
        for a stall, or the detour's waypoint while one runs (``stall_s``)."""
        cfg = self.config
        if self._detour_steps > 0:
            self._detour_steps -= 1
            target = grasp.copy()
            target[:3] += cfg.detour_out_m * axis
            if np.linalg.norm(ee_pos - target[:3]) < cfg.detour_reach_m:
                self._detour_steps = 0
            if self._detour_steps == 0:
                self._watch_stall()
            return target
        target = approach_target(ee_pos, ee_quat, grasp, self.expert.config.approach)
        distance = float(np.linalg.norm(ee_pos - target[:3]))
        if distance < self._best - cfg.stall_progress_m:
            self._best, self._stalled = distance, 0
        else:
            self._stalled += 1
            if self._stalled >= self._steps(cfg.stall_s) and distance > cfg.stall_far_m:
                self._detour_steps = self._steps(cfg.detour_s)
                self.detours += 1
        return target

    def _pull_lead(self, force: float, opening: float) -> float:
        """How far ahead of the EE along the drawer's axis the pull's target lies (m):
        ``pull_lead_m`` scaled down in proportion to the pull ``force`` (N), to 0 (hold)
        at ``pull_force_hold_n`` and above, and never past the opening ``pull_to_m``.
        Never negative: a target behind the EE pushed the drawer shut (-50 N and more
        when a stiff drawer gave way)."""
        cfg = self.config
        lead = cfg.pull_lead_m * (1.0 - max(force, 0.0) / cfg.pull_force_hold_n)
        return max(min(lead, cfg.pull_lead_m, cfg.pull_to_m - opening), 0.0)

    def _advance(self, ee_pos, ee_quat, grasp, grasped: bool, opening: float, contacts) -> None:
        """The phase transitions of one step (before its command)."""
        cfg = self.config
        if self.phase == "approach" and self._reopen_steps == 0:
            if at_grasp(ee_pos, ee_quat, grasp, cfg.grasp_position_m, cfg.grasp_orientation_deg):
                self._enter("close")
        elif self.phase == "close":
            self._count = self._count + 1 if grasped else 0
            if self._count >= self._steps(cfg.grasp_confirm_s):
                self._enter("pull")
            elif self._phase_steps >= self._steps(cfg.close_timeout_s):
                self._start_over()
        elif self.phase == "pull":
            self._count = 0 if grasped else self._count + 1
            if opening >= cfg.pull_done_m:
                self._held = np.r_[ee_pos, ee_quat]
                self._enter("release")
            elif self._count >= self._steps(cfg.regrasp_s):
                self._start_over()
        elif self.phase == "release":
            self._count = 0 if contacts.any() else self._count + 1
            done = self._phase_steps >= self._steps(cfg.release_min_s)
            if done and self._count >= self._steps(cfg.release_confirm_s):
                self._enter("withdraw")
