"""A predictive safety filter for any policy (Wabersich & Zeilinger's model predictive
safety filter; safe-control-gym's MPSC is the nearest open implementation).

Given a proposed action (joint velocities from an RL agent, a DAgger net, the DLS
teleoperation, a person's device, a blend), the NMPC of :mod:`policies.nmpc` finds the
closest one whose predicted trajectory keeps every constraint the expert keeps::

    min  sum_k ||u_k - u_proposed||^2
    s.t. x_0 = x_measured, x_{k+1} = RK4(x_k, u_k), joint boxes, |theta_dot| bounds,
         EE linear and angular speed, ground, line of sight, obstacles (soft, L1),
         |u_0 - u_applied_last| <= a_max dt

The cost is the expert's own residual with every weight zero but the joint-velocity
block, whose reference ``u_ref`` (a run-time parameter) is the proposed action held
over the horizon; the Levenberg-Marquardt term is zero, so the QP's solution is the
proposal itself whenever no constraint binds. The command then passes the expert's
filter on the applied command (EE speeds at 90 % of their limits, for the servos'
lag). A result within ``pass_tolerance`` of the proposal is the proposal, bitwise.

When a soft constraint cannot be kept (its slack is active) the filter still returns
the least-violating command and says so (``soft_fallback``); when the QP fails, the
NMPC's own fallback, the last command decelerated, is returned (``solver_failed``).

Two ways in:

- :class:`SafetyFilter` wraps a policy with the SB3 ``predict`` signature (or filters
  actions you give it, :meth:`SafetyFilter.filter`); its ``last_record`` is a
  :class:`FilterRecord`.
- :class:`SafetyFilterWrapper` is a Gymnasium wrapper: every action sent to the env is
  filtered, and ``info["safety_filter"]`` carries the record, so that RL trains behind
  it. Put it right on the env, inside any action rescaling.

The line of sight is kept to the observation's ``desired_goal`` where there is one
(the object or point the task reaches), else to the hand (as in goal-free
teleoperation). The obstacles are the observation's ``obstacles`` entry
(:mod:`jaco_env.obstacles`): the object the proposal's line of sight points at may be
grasped, the others are kept out of the whole arm. Where the observation shows a person
(the drink task's ``mouth`` and its last two obstacle rows), the command is capped at
0.07 m/s near the face and the person is kept 2 cm farther off
(:mod:`policies.core.person`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np

from jaco_env.kinematics import ground_filter
from jaco_env.obstacles import obstacle_array
from jaco_env.robot import STATE_DIM, STATE_LAYOUT
from policies.core.observation import is_episode_start, require_keys
from policies.core.person import guard_person
from policies.core.policy import batch_row, episode_starts
from policies.nmpc import ModeWeights, NMPCConfig, NMPCExpert
from policies.nmpc.numerics import finite
from policies.nmpc.ocp import NU
from policies.safety_prediction import CONSTRAINTS, active_along_prediction

__all__ = [
    "FILTER_WEIGHTS",
    "FilterRecord",
    "SafetyFilter",
    "SafetyFilterConfig",
    "SafetyFilterWrapper",
    "filter_nmpc_config",
]

#: The filter's cost: only the joint-velocity residual ``theta_dot - u_proposed``.
FILTER_WEIGHTS = ModeWeights(stage=(0.0,) * 12 + (1.0,) * 6, terminal=(0.0,) * 6)
#: The filter's names of the NMPC's slack groups (``ocp.SLACK_GROUPS``) where they differ.
_GROUP_NAMES = {"joint_low": "joint_box", "joint_high": "joint_box"}
#: Constraint names a record may list (``FilterRecord.active``): ``CONSTRAINTS``.


def filter_nmpc_config(**overrides) -> NMPCConfig:
    """The NMPC settings of the filter: the expert's constraints, no
    Levenberg-Marquardt term (the solution is the proposal when nothing binds), and a
    0.25 s horizon (N = 5, 0.05 s intervals). The model stops at once, so the horizon
    needs only to see a constraint coming; since the proposal is held over it, a longer
    one bends safe motions early: over the expert's own reaching episodes (seeds 3-8)
    N = 10 at 0.05 s changed 4.0 % of the commands, N = 5 0.2 %, and behind both the
    shipped RL policies raised no safety flag (``benchmarks.safety_filter``).

    Three settings differ from the expert's, since the filter cannot plan a way around
    what it blocks (measured on seeds 81000-82029 and 76012, which the reports do not
    use):

    - ``grasp_side_entry``: an object may slide into the open hand's slot from the side
      or from above (``policies.nmpc.obstacles.GRASP_SIDE_*``). The shared-autonomy
      agents drop the open hand over a cup; held off it, the residual agent stalled
      7-9 cm from its goal.
    - ``obstacle_margin_m`` 0: the hand's spheres already cover each finger's two
      capsules with 1-2 cm to spare; with the expert's extra 1 cm a hand that passes
      just in front of an object's side was held off it for the episode.
    - ``ground_margin_m`` 0.015 (the expert's 0.005): a hand pressed against an object
      near the table sank 7 mm against upward commands (the contact beats the
      joint-velocity servos, which no command filter sees) and broke the 5 cm ground
      limit for 26 steps; every grasp pose is at least 7 cm up.
    """
    values = {
        "levenberg_marquardt": 0.0,
        "ts_s": 0.05,
        "horizon": 5,
        "grasp_side_entry": True,
        "obstacle_margin_m": 0.0,
        "ground_margin_m": 0.015,
    }
    values.update(overrides)
    return NMPCConfig(**values)


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Settings of :class:`SafetyFilter`."""

    nmpc: NMPCConfig = field(default_factory=filter_nmpc_config)
    """The filter's NMPC (its constraints, margins, horizon and QP back end); its
    ``control_dt_s`` must be the env's control period."""
    pass_tolerance_radps: float = 1e-6
    """A filtered command within this of the proposal (max abs, rad/s) is the proposal."""
    margin_tolerance: float = 1e-3
    """With a QP back end that keeps no row states (qpOASES): how close to a bound the
    proposal's own held prediction must come (m, rad) for the bound to be named in
    ``FilterRecord.active`` (the Riccati back end names the rows its QP holds)."""

    def __post_init__(self):
        if not isinstance(self.nmpc, NMPCConfig):
            raise TypeError("nmpc must be a policies.nmpc.NMPCConfig")
        for name in ("pass_tolerance_radps", "margin_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class FilterRecord:
    """What the filter did to one action."""

    intervened: bool
    """The command differs from the proposal (by more than the pass tolerance)."""
    change_radps: float
    """Largest change of a joint velocity (rad/s); 0 when passed unchanged."""
    change_norm_radps: float
    """Euclidean norm of the change of the joint velocities (rad/s)."""
    active: tuple[str, ...]
    """The constraints (``CONSTRAINTS``) behind the change: at the command (joint speed
    and acceleration, the proposal's EE speeds) or held at a bound by the QP over the
    horizon (EE speeds, ground, joint boxes, line of sight, obstacles)."""
    status: str
    """The NMPC's status: ``ok``, ``slack_active`` (soft fallback), ``solver_failed``
    (the last command decelerated), ``target_unreachable``."""
    soft_fallback: bool
    """A soft constraint could not be kept: the command is the least-violating one."""
    proposed: np.ndarray
    """The proposed joint velocities (6,), rad/s (clipped to the actuators' ranges)."""
    command: np.ndarray
    """The joint velocities sent on (6,), rad/s."""
    solve_s: float
    """Wall time of the filter's step (s)."""

    def as_info(self) -> dict[str, Any]:
        """A plain dict for ``info`` (arrays as lists; without the wall time, so that
        ``info`` stays deterministic)."""
        d = asdict(self)
        del d["solve_s"]
        d["proposed"] = self.proposed.tolist()
        d["command"] = self.command.tolist()
        d["active"] = list(self.active)
        return d


def _goal_point(observation: Mapping[str, Any]) -> np.ndarray | None:
    goal = observation.get("desired_goal")
    if goal is None:
        return None
    g = np.asarray(goal, dtype=float).reshape(-1)
    return finite("desired_goal", g[:3], (3,)) if g.size in (3, 7) else None


def _wrist_ground_guard(expert: NMPCExpert, u: np.ndarray, ee_height_m: float) -> bool:
    """Hold the ground's barrier (``jaco_env.kinematics.ground_filter``) on the wrist's
    share of the command ``u`` (6,) too, in place, by the least-norm change of the wrist
    joints (4-6): the EE may near its lowest height only exponentially even if the
    shoulder and elbow stall. A hand jammed against an object stops joints 1-3 while
    the wrist turns as commanded; in one episode (``dagger_assist`` on ``laggy+noisy``,
    seed 86019) the filter commanded 0.3 m/s upward while the wrist alone turned the
    EE down from 5.5 to 4.0 cm. Returns whether it changed ``u``."""
    cfg = expert.config
    if not cfg.ground_bound or cfg.ground_barrier_s is None:
        return False
    wrist = u[3:]  # a view: ground_filter changes it in place
    before = wrist.tolist()
    jac_t = expert.ee_twist(_WRIST)  # rows of J^T for joints 4-6, at the measured joints
    z_min = cfg.ee_height_min_m + cfg.ground_margin_m
    ground_filter(wrist, ee_height_m, jac_t, z_min, cfg.ground_barrier_s)
    if wrist.tolist() == before:
        return False
    np.clip(u, expert.joint_vel_low, expert.joint_vel_high, out=u)
    return True


#: Unit joint velocities of the wrist joints (rows: joints 4-6).
_WRIST = np.eye(NU)[3:]


class SafetyFilter:
    """A policy behind the predictive safety filter, or the filter alone.

    Args:
        policy: anything with ``predict(observation, state, episode_start,
            deterministic) -> (action, state)`` whose actions are the envs' (7,) joint
            + finger velocities in rad/s; None to use :meth:`filter` alone.
        config: the filter's settings.
        control_dt_s: the env's control period (s), the NMPC's ``control_dt_s``
            (default: the config's).

    Attributes:
        last_record: the :class:`FilterRecord` of the latest action (of the last row of
            a batch), None before the first.
        records: one :class:`FilterRecord` per row of the latest ``predict``.
    """

    def __init__(self, policy=None, config: SafetyFilterConfig | None = None, control_dt_s=None):
        cfg = config if config is not None else SafetyFilterConfig()
        if not isinstance(cfg, SafetyFilterConfig):
            raise TypeError("config must be a SafetyFilterConfig")
        if control_dt_s is not None:
            dt = float(control_dt_s)
            if not (math.isfinite(dt) and dt > 0):
                raise ValueError(f"control_dt_s must be a positive number, got {control_dt_s!r}")
            cfg = replace(cfg, nmpc=replace(cfg.nmpc, control_dt_s=dt))
        if policy is not None and not callable(getattr(policy, "predict", None)):
            raise TypeError(f"policy must have a predict method, got {type(policy).__name__}")
        self.policy = policy
        self.config = cfg
        self._experts: list[NMPCExpert] = []
        self.last_record: FilterRecord | None = None
        self.records: list[FilterRecord] = []
        self._expert(0)  # build (or load) the solver now, not at the first step

    def _expert(self, row: int) -> NMPCExpert:
        while len(self._experts) <= row:
            expert = NMPCExpert(self.config.nmpc)
            expert.register_mode("safety_filter", FILTER_WEIGHTS)
            expert.set_mode("safety_filter")
            self._experts.append(expert)
        return self._experts[row]

    @property
    def expert(self) -> NMPCExpert:
        """The NMPC of the first (or only) row."""
        return self._experts[0]

    def set_camera_position(self, pos_m) -> None:
        """The apex of the line of sight (a calibrated camera; default the MJCF's)."""
        for e in self._experts:
            e.set_camera_position(pos_m)

    def reset(self) -> None:
        """A new episode: the filter's NMPCs start cold, the last command is zero."""
        for e in self._experts:
            e.reset()

    # -- filtering -----------------------------------------------------------------
    def filter(self, observation, action, row: int = 0) -> np.ndarray:
        """The safe action (7,) float32 closest to ``action`` (7,) for one observation;
        the finger velocity passes through. ``row`` picks the NMPC (one per env of a
        vector env). The record is ``last_record``.

        Raises:
            TypeError, KeyError: not a dict observation with ``observation``.
            ValueError: a malformed observation or action (NaN, wrong shape).
        """
        require_keys(observation, ("observation",), "SafetyFilter")
        robot = finite("observation", observation["observation"], (STATE_DIM,))
        a = np.asarray(action, dtype=float)
        if a.shape != (7,):
            if a.size == 7:
                a = a.reshape(7)
            else:
                raise ValueError(f"action must have shape (7,), got {np.shape(action)}")
        if not all(map(math.isfinite, a.tolist())):
            raise ValueError(f"action contains NaN or infinite values: {a}")
        expert = self._expert(row)
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pose = robot[STATE_LAYOUT["ee_pos"].start : STATE_LAYOUT["ee_quat"].stop]
        goal = _goal_point(observation)
        obj = goal if goal is not None else ee_pose[:3]
        rows = observation.get("obstacles")
        rows = None if rows is None else obstacle_array(rows)
        if "mouth" in observation:  # a person: slower near the face, farther from it
            rows = guard_person(expert, ee_pose[:3], rows)
        proposed = np.clip(a[:NU], expert.joint_vel_low, expert.joint_vel_high)
        last = expert.last_command
        t0 = time.perf_counter()
        u = expert.solve(
            qpos,
            ee_pose,
            None,
            occlusion_target_m=obj,
            u_ref=proposed,
            obstacles=rows,
            fingers=robot[STATE_LAYOUT["finger_qpos"]],
            qvel=robot[STATE_LAYOUT["qvel"]],
        )
        rec = expert.last_record
        guarded = _wrist_ground_guard(expert, u, float(ee_pose[2]))
        if guarded:
            expert.set_last_command(u)
        diff = (u - proposed).tolist()  # scalar arithmetic: six entries, every step
        change = max(map(abs, diff))
        if change <= self.config.pass_tolerance_radps:
            u = proposed.copy()
            expert.set_last_command(u)
            intervened, change, norm, active = False, 0.0, 0.0, ()
        else:
            intervened, norm = True, math.sqrt(math.fsum(d * d for d in diff))
            active = self._active(expert, a[:NU], proposed, last, qpos)
            if guarded and "ground" not in active:
                active = tuple(c for c in CONSTRAINTS if c in active or c == "ground")
        status = rec.status if rec is not None else "ok"
        self.last_record = FilterRecord(
            intervened=intervened,
            change_radps=change,
            change_norm_radps=norm,
            active=active,
            status=status,
            soft_fallback=status == "slack_active",
            proposed=proposed,
            command=u.copy(),
            solve_s=time.perf_counter() - t0,
        )
        return np.append(u, a[6]).astype(np.float32)

    def _active(self, expert, raw, proposed, last, qpos) -> tuple[str, ...]:
        """The constraints that made the filter change the proposal: at the command
        (joint speed and acceleration, the proposal's EE speeds now) and, over the
        horizon, the groups the QP holds at a bound (the Riccati back end's row states;
        with qpOASES, which keeps none, the proposal's prediction is checked instead)."""
        cfg = expert.config
        out = []
        clipped = any(
            abs(r - p) > 1e-6 for r, p in zip(raw.tolist(), proposed.tolist(), strict=True)
        )
        if clipped or bool(  # (the 1e-6: not float32 rounding)
            (np.abs(expert.last_record.controls) >= expert.joint_vel_high - 1e-9).any()
        ):
            out.append("joint_speed")
        acc = cfg.joint_accel_limit_radps2
        if (
            acc is not None
            and max(abs(p - q) for p, q in zip(proposed.tolist(), last.tolist(), strict=True))
            > acc * cfg.control_dt_s + 1e-9
        ):
            out.append("joint_acceleration")
        groups = expert.binding_groups()
        if groups is None:
            return tuple(out) + active_along_prediction(
                expert, proposed, qpos, self.config.margin_tolerance
            )
        vx, vy, vz, wx, wy, wz = expert.ee_twist(proposed).tolist()
        f = cfg.speed_filter_margin
        hit = {_GROUP_NAMES.get(g, g) for g in groups}
        if cfg.ee_speed_bound and math.sqrt(vx * vx + vy * vy + vz * vz) > (
            f * cfg.ee_speed_max_mps
        ):
            hit.add("ee_speed")
        if cfg.ee_angular_speed_bound and math.sqrt(wx * wx + wy * wy + wz * wz) > (
            f * cfg.ee_angular_speed_max_radps
        ):
            hit.add("ee_angular_speed")
        return tuple(out) + tuple(c for c in CONSTRAINTS[2:] if c in hit)

    # -- SB3 protocol --------------------------------------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The wrapped policy's action, filtered: ``(action, state)`` in the SB3
        protocol, one observation or a batch (one NMPC per row).

        Raises:
            RuntimeError: no policy to wrap (use :meth:`filter`).
        """
        if self.policy is None:
            raise RuntimeError("SafetyFilter has no policy: pass one, or call filter()")
        action, state = self.policy.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        require_keys(observation, ("observation",), "SafetyFilter")
        robot = np.asarray(observation["observation"])
        act = np.asarray(action, dtype=float)
        if robot.ndim == 1:
            if is_episode_start(episode_start):
                self._expert(0).reset()
            out = self.filter(observation, act)
            self.records = [self.last_record]
            return out, state
        batch = robot.shape[0]
        starts = episode_starts(episode_start, batch)
        out = np.zeros((batch, 7), dtype=np.float32)
        self.records = []
        for i in range(batch):
            if starts[i]:
                self._expert(i).reset()
            out[i] = self.filter(batch_row(observation, i), act[i], row=i)
            self.records.append(self.last_record)
        return out, state

    def __repr__(self) -> str:
        return f"SafetyFilter({self.policy!r})"


class SafetyFilterWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Every action sent to the env passes the predictive safety filter.

    ``info["safety_filter"]`` is the step's :class:`FilterRecord` as a dict
    (:meth:`FilterRecord.as_info`). Put the wrapper right on the env (actions in rad/s),
    inside any action rescaling, so that RL trains behind the filter.

    Args:
        env: a ``jaco_env`` env (dict observations with ``observation``).
        config: the filter's settings; its NMPC's ``control_dt_s`` is set to the env's.
        intervention_penalty: reward subtracted per rad/s of change (0: none), so an
            agent can learn to propose safe actions.
    """

    def __init__(
        self, env: gym.Env, config: SafetyFilterConfig | None = None, intervention_penalty=0.0
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, intervention_penalty=intervention_penalty
        )
        gym.Wrapper.__init__(self, env)
        pen = float(intervention_penalty)
        if not (math.isfinite(pen) and pen >= 0):
            raise ValueError(f"intervention_penalty must be >= 0, got {intervention_penalty!r}")
        self.intervention_penalty = pen
        self.safety_filter = SafetyFilter(
            None, config, control_dt_s=getattr(env.unwrapped, "dt", None)
        )
        self._obs = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.safety_filter.reset()
        cam = getattr(self.env.unwrapped, "camera_position_m", None)
        if cam is not None:
            self.safety_filter.set_camera_position(cam)
        self._obs = obs
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        safe = self.safety_filter.filter(self._obs, action)
        obs, reward, terminated, truncated, info = self.env.step(safe)
        rec = self.safety_filter.last_record
        info["safety_filter"] = rec.as_info()
        if self.intervention_penalty:
            reward = float(reward) - self.intervention_penalty * rec.change_norm_radps
        self._obs = obs
        return obs, reward, terminated, truncated, info
