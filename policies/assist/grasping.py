"""The NMPC expert for the whole pick-up task (``JacoPickUp-v0``): approach, close the
hand, lift, hold, with every NMPC constraint (ground, speed, joints, line of sight) on
throughout.

One :class:`PickUpExpert` drives one episode at a time through four phases, each a
reference for the one NMPC (:class:`policies.nmpc.NMPCExpert`):

- ``approach``: the grasp pose through the pre-grasp funnel
  (:func:`policies.core.references.approach_target`), the hand open;
- ``close``: the grasp pose held in the weight mode of joystick mode 3 (``fingers``:
  the arm keeps still while the hand works), the fingers closing; it ends when the thumb
  and one of the two other fingers touch the object (``finger_contacts``) for
  ``grasp_confirm_s``, or, after ``close_timeout_s`` without that, back to ``approach``
  with the hand reopening;
- ``lift``: the grasp pose raised by ``lift_height_m``, the fingers still closing (the
  KG-3's worm-geared fingers hold only while driven);
- ``hold``: the raised pose, the fingers closing, once the object is up.

A grasp lost on the way up (the thumb or both other fingers off the object with the
object low) reopens the hand and starts over from ``approach``. :attr:`last_record`
names the phase of the latest call beside the NMPC's own record, and
:attr:`phase_log` lists the phase of every call since the reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import quat_angle
from jaco_env.robot import STATE_LAYOUT
from jaco_env.tasks.pickup_scene import is_grasp
from policies.core.observation import finite_entry, obstacle_rows, require_keys
from policies.core.policy import Policy
from policies.core.references import approach_target
from policies.nmpc import NMPCConfig, NMPCExpert, NMPCRecord
from policies.nmpc.obstacles import GRASP_FINGERS_OPEN_RAD

__all__ = ["PHASES", "PickUpConfig", "PickUpExpert", "PickUpRecord", "expert_nmpc"]

#: The phases, in task order.
PHASES = ("approach", "close", "lift", "hold")


def at_grasp(ee_pos, ee_quat, goal, position_m: float, orientation_deg: float) -> bool:
    """The EE pose is within ``position_m`` and ``orientation_deg`` of the grasp pose
    ``goal`` (7,): where the hand may close."""
    pos = float(np.linalg.norm(np.asarray(ee_pos, dtype=float) - goal[:3]))
    return pos < position_m and float(quat_angle(ee_quat, goal[3:7])) < math.radians(
        orientation_deg
    )


def _hand_closed(obs) -> bool:
    """A finger of ``obs`` (a ``ParsedObservation`` with ``finger_qpos``) is closed
    beyond the NMPC's ``GRASP_FINGERS_OPEN_RAD``."""
    return obs.finger_qpos is not None and float(np.max(obs.finger_qpos)) > GRASP_FINGERS_OPEN_RAD


def ready_hand(obs, goal, within_m: float = 0.25, speed_radps: float = 1.0) -> float:
    """The finger command (rad/s) that readies an empty hand for the grasp of ``goal``
    (7,): opening (``-speed_radps``) while a finger is closed beyond the NMPC's
    ``GRASP_FINGERS_OPEN_RAD`` (a hand that could not take the object, and that the
    NMPC keeps out of it) and the EE is within ``within_m`` of the grasp position; 0
    otherwise. ``obs`` is a :class:`policies.core.observation.ParsedObservation`; the caller
    checks that the user gives no finger command and the hand holds nothing."""
    if not _hand_closed(obs):
        return 0.0
    near = float(np.linalg.norm(obs.ee_pos - np.asarray(goal, dtype=float)[:3])) < within_m
    return -float(speed_radps) if near else 0.0


@dataclass(frozen=True)
class PickUpConfig:
    """When each phase ends, and what it commands."""

    grasp_position_m: float = 0.01
    """Close the hand once the EE is this near the grasp position (m) ..."""
    grasp_orientation_deg: float = 5.0
    """... and this near the grasp orientation (deg)."""
    grasp_confirm_s: float = 0.3
    """Thumb and one other finger on the object this long before lifting (s)."""
    close_timeout_s: float = 2.5
    """Closing longer than this without a grasp reopens the hand (s)."""
    reopen_s: float = 1.0
    """How long the hand opens before the next approach (s)."""
    lift_height_m: float = 0.15
    """Lift above the grasp pose (m): above the envs' 0.10 m success height."""
    lifted_m: float = 0.12
    """Object lift (m) from which the ``lift`` phase becomes ``hold``."""
    drop_height_m: float = 0.03
    """A grasp lost with the object below this lift (m) is a failed grasp: start over."""
    finger_velocity_radps: float = 1.0
    """Finger command while closing and holding (+) and opening (-), rad/s."""
    approach_mode: str | None = None
    """NMPC weight mode of the approach, the lift and the hold (None: the config's
    ``default_mode``)."""
    close_mode: str = "fingers"
    """NMPC weight mode while the hand closes (the thesis's joystick mode 3)."""

    def __post_init__(self):
        for name in (
            "grasp_position_m",
            "grasp_orientation_deg",
            "grasp_confirm_s",
            "close_timeout_s",
            "lift_height_m",
            "finger_velocity_radps",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not 0 < self.lifted_m <= self.lift_height_m:
            raise ValueError("lifted_m must be in (0, lift_height_m]")


@dataclass(frozen=True)
class PickUpRecord:
    """What one :meth:`PickUpExpert.predict` call did."""

    phase: str
    """The phase that produced the action."""
    phase_time_s: float
    """Time spent in that phase so far (s)."""
    attempt: int
    """Grasp attempt (1 for the first approach)."""
    nmpc: NMPCRecord | None
    """The NMPC's record of the same call."""


def expert_nmpc(
    control_dt: float, nmpc_config: NMPCConfig | None = None, expert: NMPCExpert | None = None
) -> NMPCExpert:
    """The NMPC an expert phase machine drives: ``expert`` if given, else a new one of
    ``nmpc_config`` (default ``NMPCConfig()`` at ``control_dt``).

    Raises:
        ValueError: the NMPC's ``control_dt_s`` is not ``control_dt``.
    """
    if expert is None:
        expert = NMPCExpert(nmpc_config or NMPCConfig(control_dt_s=control_dt))
    if abs(expert.config.control_dt_s - control_dt) > 1e-9:
        raise ValueError(
            f"the NMPC runs at control_dt_s={expert.config.control_dt_s}, the env at {control_dt}"
        )
    return expert


class PickUpExpert(Policy):
    """Autonomous pick-up with the NMPC (SB3 ``predict``), one episode at a time.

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
        config: PickUpConfig | None = None,
        nmpc_config: NMPCConfig | None = None,
        expert: NMPCExpert | None = None,
    ):
        self.config = config if config is not None else PickUpConfig()
        self.expert = expert = expert_nmpc(control_dt, nmpc_config, expert)
        self.dt = float(control_dt)
        self._approach_mode = self.config.approach_mode or expert.config.default_mode
        self.reset()

    # -- episode ---------------------------------------------------------------------
    def reset(self) -> None:
        """Start an episode: cold NMPC, first approach."""
        self.expert.reset()
        self.phase = "approach"
        self._phase_steps = 0
        self._confirm_steps = 0
        self._reopen_steps = 0
        self.attempt = 1
        self.last_record: PickUpRecord | None = None
        self.phase_log: list[str] = []

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_steps, self._confirm_steps = phase, 0, 0

    # -- SB3 protocol ----------------------------------------------------------------
    def _predict(self, observation, deterministic):
        """The action (7,) for one ``JacoPickUp-v0`` observation, or one
        of ``JacoTeleop-v0`` / ``JacoSharedAutonomy-v0`` with ``task="pickup"`` and the
        goal revealed (``reveal_goal=True``: the oracle; the user's stick is ignored).

        Raises:
            TypeError, KeyError: not a dict, or ``observation``, ``desired_goal``,
                ``finger_contacts`` or ``object_lift_m`` (or the candidates' contacts
                and lifts) missing.
            ValueError: a batch of more than one (one expert per env), or malformed
                entries.
        """
        joystick = "candidate_contacts" in observation and "finger_contacts" not in observation
        if joystick:
            task_keys = ("candidate_goals", "candidate_contacts", "candidate_lift_m")
        else:
            task_keys = ("finger_contacts", "object_lift_m")
        require_keys(
            observation, ("observation", "desired_goal", *task_keys), "PickUpExpert.predict"
        )
        for key in ("observation", "desired_goal", *task_keys):
            finite_entry(observation, key)  # a NaN lift would stall the phase machine
        robot = np.asarray(observation["observation"], dtype=float)
        goal = np.asarray(observation["desired_goal"], dtype=float).reshape(7)
        if joystick:  # the revealed goal's row among the candidates
            goals = np.asarray(observation["candidate_goals"], dtype=float).reshape(-1, 7)
            k = int(np.argmin(np.linalg.norm(goals - goal, axis=1)))
            contacts = np.asarray(observation["candidate_contacts"], float).reshape(-1, 3)[k]
            lift = float(np.asarray(observation["candidate_lift_m"], dtype=float).reshape(-1)[k])
            contacts = contacts > 0.5
        else:
            contacts = np.asarray(observation["finger_contacts"], dtype=float).reshape(3) > 0.5
            lift = float(np.asarray(observation["object_lift_m"], dtype=float).reshape(-1)[0])
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pos, ee_quat = robot[STATE_LAYOUT["ee_pos"]], robot[STATE_LAYOUT["ee_quat"]]
        grasped = is_grasp(contacts)

        self._advance(ee_pos, ee_quat, goal, grasped, lift)
        cfg, obj = self.config, self.expert.occlusion_target(goal)
        if self.phase == "approach":
            finger = -cfg.finger_velocity_radps
            if self._reopen_steps > 0:  # open in place before the next approach
                self._reopen_steps -= 1
                target, mode = goal, cfg.close_mode
            else:
                target = approach_target(ee_pos, ee_quat, goal, self.expert.config.approach)
                mode = self._approach_mode
        elif self.phase == "close":
            target, mode, finger = goal, cfg.close_mode, cfg.finger_velocity_radps
        else:  # lift, hold
            target = goal.copy()
            target[2] += cfg.lift_height_m
            mode, finger = self._approach_mode, cfg.finger_velocity_radps
        u = self.expert.solve(
            qpos,
            target,
            mode=mode,
            occlusion_target_m=obj,
            obstacles=obstacle_rows(observation),
            fingers=robot[STATE_LAYOUT["finger_qpos"]],
            qvel=robot[STATE_LAYOUT["qvel"]],
        )
        self._phase_steps += 1
        self.phase_log.append(self.phase)
        self.last_record = PickUpRecord(
            phase=self.phase,
            phase_time_s=self._phase_steps * self.dt,
            attempt=self.attempt,
            nmpc=self.expert.last_record,
        )
        return np.append(u, finger)

    def _advance(self, ee_pos, ee_quat, goal, grasped: bool, lift: float) -> None:
        """The phase transitions of one step (before its command)."""
        cfg, steps = self.config, lambda s: max(1, round(s / self.dt))
        if self.phase == "approach" and self._reopen_steps == 0:
            if at_grasp(ee_pos, ee_quat, goal, cfg.grasp_position_m, cfg.grasp_orientation_deg):
                self._enter("close")
        elif self.phase == "close":
            self._confirm_steps = self._confirm_steps + 1 if grasped else 0
            if self._confirm_steps >= steps(cfg.grasp_confirm_s):
                self._enter("lift")
            elif self._phase_steps >= steps(cfg.close_timeout_s):
                self._start_over()
        elif self.phase in ("lift", "hold"):
            if not grasped and lift < cfg.drop_height_m:
                self._start_over()
            elif self.phase == "lift" and lift >= cfg.lifted_m:
                self._enter("hold")

    def _start_over(self) -> None:
        self._enter("approach")
        self._reopen_steps = max(1, round(self.config.reopen_s / self.dt))
        self.attempt += 1


# -- shared autonomy over the whole pick-up ------------------------------------------
@dataclass(frozen=True)
class PickUpAssistConfig:
    """When the assistance closes the hand and lifts (``task="pickup"`` joystick envs)."""

    grasp_belief: float = 0.8
    """Close the hand only when the predicted goal's belief is at least this."""
    grasp_position_m: float = 0.015
    """... and the EE is this near its grasp position (m) ..."""
    grasp_orientation_deg: float = 8.0
    """... and this near its grasp orientation (deg)."""
    finger_velocity_radps: float = 1.0
    """Closing command of the assistance (rad/s)."""
    lift_height_m: float = 0.15
    """Once the predicted goal is in the hand, the robot's side aims this far above its
    grasp pose (m) instead of at it."""
    release_confirm_s: float = 0.3
    """An opening command of the user while the object in the hand is off the table
    (``release_height_m``) passes once it has lasted this long (s): a deliberate
    release, not a slip of the stick (a noisy user's random press would drop it)."""
    release_height_m: float = 0.02
    """Lift (m) above which an opening command needs ``release_confirm_s``."""
    open_within_m: float = 0.25
    """With nothing in the hand and no finger command of the user, the assistance opens
    a hand that is not open (a finger above the NMPC's ``GRASP_FINGERS_OPEN_RAD``: it
    could not take the object, and the NMPC keeps a fist out of it) while the EE is
    within this of the predicted goal's grasp position (m) but not yet at it."""
    closing_hold_m: float = 0.03
    """While the fingers close (a finger past ``GRASP_FINGERS_OPEN_RAD``) with the EE
    within this of a candidate's grasp position (m) and ``closing_hold_deg`` of its
    orientation, the robot's side stays with that candidate, whatever the belief does:
    a goal switch mid-grasp pulled the closing hand through the object and knocked it
    over (``benchmarks.pickup``, seeds 96000-96049). The user ends it by opening."""
    closing_hold_deg: float = 15.0
    """See ``closing_hold_m`` (deg)."""
    grasp_hold_s: float = 2.5
    """While the assistance closes the hand (confident belief, EE at the grasp pose, no
    finger command of the user) the robot's side alone holds the arm still, for at most
    this long (s) without the object in the hand: the user's share, still pushing at the
    grasp pose (a laggy user's overshoot, a noisy one's jitter), pushed the object out
    of the closing hand (``cost_blend``: 2.25 % of its pick-ups knocked the goal over,
    seeds 101000-101049). The user's opening command ends it at once."""


@dataclass(frozen=True)
class PickUpAssistStep:
    """The assistance's part of one step."""

    goals: np.ndarray
    """Candidate targets (n, 7) of the robot's side: the grasp poses, the predicted one
    raised by ``lift_height_m`` while it is in the hand."""
    goal_index: int
    """The goal the robot's side works for: the candidate in the hand if any (the user
    has chosen it), else the predicted one."""
    lifting: bool
    """That goal is in the hand (its target is the raised pose, no funnel)."""
    finger_velocity: float
    """Finger command (rad/s): the user's whenever the user gives one (an opening one
    with the object off the table once it lasted ``release_confirm_s``); else closing
    when the assistance grasps, opening when it readies a closed empty hand near the
    goal (``open_within_m``), else 0 (the hand keeps its state)."""
    grasping: bool = False
    """The assistance closes the hand on that goal this step (``grasp_hold_s``): the arm
    holds still at the grasp pose, the user's twist left out."""
    obstacles: np.ndarray | None = None
    """The obstacle rows (k, 5) the robot's side keeps clear of this step, if not the
    observation's (the place assistance leaves out the object in the hand)."""
    robot_alone: bool = False
    """The robot's side alone reaches ``goals[goal_index]`` this step, the user's twist
    left out (the place assistance's last centimetres of a set-down the user asked
    for)."""


class PickUpAssist:
    """What shared autonomy adds for the pick-up: it closes the hand when the belief is
    confident and the hand is around the predicted object, and lifts a grasped object
    with the robot's share. The user stays in charge: a finger command of the user
    always wins, and the belief (so the robot's target) follows a user who steers
    away until an object is in the hand; then the robot's side stays with that object.

    Args:
        config: the thresholds.
        dt_s: the control period (s).
    """

    def __init__(self, config: PickUpAssistConfig | None = None, dt_s: float = 0.05):
        self.config = config or PickUpAssistConfig()
        self._confirm_steps = max(1, round(self.config.release_confirm_s / float(dt_s)))
        self._hold_steps = max(0, round(self.config.grasp_hold_s / float(dt_s)))
        self._opening = 0
        self._grasp_steps = 0

    def reset(self) -> None:
        """Start an episode."""
        self._opening = 0
        self._grasp_steps = 0

    def _closing_on(self, obs) -> int | None:
        """The candidate whose grasp pose the EE is at within ``closing_hold_m`` and
        ``closing_hold_deg`` (the nearest), or None."""
        cfg = self.config
        d = np.linalg.norm(obs.goals[:, :3] - np.asarray(obs.ee_pos, dtype=float), axis=1)
        i = int(np.argmin(d))
        near = at_grasp(
            obs.ee_pos, obs.ee_quat, obs.goals[i], cfg.closing_hold_m, cfg.closing_hold_deg
        )
        return i if near else None

    def step(self, observation, obs, belief: np.ndarray, goal_index: int) -> PickUpAssistStep:
        """The assistance for one step of a pick-up observation.

        Args:
            observation: the raw dict observation (for ``candidate_contacts``).
            obs: its :class:`policies.core.observation.ParsedObservation`.
            belief: the belief over the candidates after this step's update.
            goal_index: the predicted goal.
        """
        cfg = self.config
        contacts = np.asarray(observation["candidate_contacts"], dtype=float)
        contacts = contacts.reshape(-1)[: 3 * len(obs.goals)].reshape(-1, 3) > 0.5
        held = np.flatnonzero(is_grasp(np.reshape(contacts, (-1, 3))))
        in_hand = held.size > 0
        if in_hand:  # stay with the object in the hand, whatever the belief does now
            goal_index = int(held[0])
        elif _hand_closed(obs):
            closing_on = self._closing_on(obs)  # ... and with the one the hand closes on
            goal_index = goal_index if closing_on is None else closing_on
        goals = obs.goals
        if in_hand:
            goals = goals.copy()
            goals[goal_index, 2] += cfg.lift_height_m
        finger = float(obs.finger_vel)
        lifts = np.asarray(observation["candidate_lift_m"], dtype=float).reshape(-1)
        if in_hand and finger < 0.0 and lifts[goal_index] >= cfg.release_height_m:
            self._opening += 1
            if self._opening < self._confirm_steps:
                finger = 0.0  # not yet a deliberate release: the hand keeps its grip
        else:
            self._opening = 0
        goal = obs.goals[goal_index]
        at = at_grasp(
            obs.ee_pos, obs.ee_quat, goal, cfg.grasp_position_m, cfg.grasp_orientation_deg
        )
        grasping = False
        if finger == 0.0 and not in_hand and belief[goal_index] >= cfg.grasp_belief and at:
            finger = cfg.finger_velocity_radps
            self._grasp_steps += 1
            grasping = self._grasp_steps <= self._hold_steps
        else:
            self._grasp_steps = 0
            if finger == 0.0 and not in_hand and not at:
                finger = ready_hand(obs, goal, cfg.open_within_m, cfg.finger_velocity_radps)
        return PickUpAssistStep(goals, goal_index, in_hand, finger, grasping)


__all__ += ["PickUpAssist", "PickUpAssistConfig", "PickUpAssistStep", "ready_hand"]
