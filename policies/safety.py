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
grasped, the others are kept out of the whole arm.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import casadi as ca
import gymnasium as gym
import numpy as np

from jaco_env import kinematics as kin
from jaco_env.obstacles import obstacle_array
from jaco_env.robot import STATE_DIM, STATE_LAYOUT
from policies.core.observation import is_episode_start, require_keys
from policies.core.policy import batch_row, episode_starts
from policies.nmpc import ModeWeights, NMPCConfig, NMPCExpert
from policies.nmpc.numerics import finite
from policies.nmpc.ocp import ARM_POINTS, NU, P_LAYOUT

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
#: Constraint names a record may list (``FilterRecord.active``).
CONSTRAINTS = (
    "joint_speed",
    "joint_acceleration",
    "ee_speed",
    "ee_angular_speed",
    "ground",
    "joint_box",
    "occlusion",
    "obstacle",
)


def filter_nmpc_config(**overrides) -> NMPCConfig:
    """The NMPC settings of the filter: the expert's constraints and margins, no
    Levenberg-Marquardt term (the solution is the proposal when nothing binds), and a
    0.25 s horizon (N = 5, 0.05 s intervals). The model stops at once, so the horizon
    needs only to see a constraint coming; since the proposal is held over it, a longer
    one bends safe motions early: over the expert's own reaching episodes (seeds 3-8)
    N = 10 at 0.05 s changed 4.0 % of the commands, N = 5 0.2 %, and behind both the
    shipped RL policies raised no safety flag (``benchmarks.safety_filter``)."""
    values = {"levenberg_marquardt": 0.0, "ts_s": 0.05, "horizon": 5}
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


_CHAIN_FUNCTIONS: dict[int, ca.Function] = {}


def _chain(thetas: np.ndarray, qdot: np.ndarray):
    """Origins of DH frames 0..6 (``kinematics.frame_chain``) for a batch of joint
    vectors (K, 6), the EE twist ``J(theta) qdot`` (``kinematics.jacobian``) and the EE
    rotation at each: (K, 7, 3), (K, 6) and (K, 3, 3), from one call of a CasADi
    function of those mapped over the batch (about 5 times faster than the numpy forms
    on 6 rows)."""
    th = np.asarray(thetas, dtype=float)
    k = th.shape[0]
    fn = _CHAIN_FUNCTIONS.get(k)
    if fn is None:
        theta, u = ca.SX.sym("theta", 6), ca.SX.sym("qdot", 6)
        frames = kin.frame_chain(theta)
        origins = ca.horzcat(*[f[0:3, 3] for f in frames])
        twist = ca.mtimes(kin.jacobian(theta), u)
        rot = ca.vec(frames[-1][0:3, 0:3].T)  # row-major
        out = ca.vertcat(ca.vec(origins), twist, rot)
        fn = _CHAIN_FUNCTIONS[k] = ca.Function("dh_chain", [theta, u], [out]).map(k)
    out = np.asarray(fn(th.T, np.asarray(qdot, dtype=float))).T  # (K, 36)
    return out[:, :21].reshape(k, 7, 3), out[:, 21:27], out[:, 27:].reshape(k, 3, 3)


def _arm_points(frames: np.ndarray, ee: np.ndarray, name: str, rot: np.ndarray) -> np.ndarray:
    """:func:`policies.nmpc.ocp.arm_point` over a batch: ``frames`` (K, 6, 3) are
    frames 1..6, ``ee`` (K, 3), ``rot`` the EE rotations (K, 3, 3)."""
    pt = ARM_POINTS[name]
    pa = ee if pt.a == 6 else frames[:, pt.a - 1]
    pb = ee if pt.b == 6 else frames[:, pt.b - 1]
    p = pa if pt.t == 0.0 else (1.0 - pt.t) * pa + pt.t * pb
    return p if pt.offset is None else p + rot @ np.asarray(pt.offset, dtype=float)


def _goal_point(observation: Mapping[str, Any]) -> np.ndarray | None:
    goal = observation.get("desired_goal")
    if goal is None:
        return None
    g = np.asarray(goal, dtype=float).reshape(-1)
    return finite("desired_goal", g[:3], (3,)) if g.size in (3, 7) else None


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
        diff = (u - proposed).tolist()  # scalar arithmetic: six entries, every step
        change = max(map(abs, diff))
        if change <= self.config.pass_tolerance_radps:
            u = proposed.copy()
            expert.set_last_command(u)
            intervened, change, norm, active = False, 0.0, 0.0, ()
        else:
            intervened, norm = True, math.sqrt(math.fsum(d * d for d in diff))
            active = self._active(expert, a[:NU], proposed, last, qpos)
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
            return tuple(out) + self._active_along_prediction(expert, proposed, qpos)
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

    def _active_along_prediction(self, expert, proposed, qpos) -> tuple[str, ...]:
        """The constraints the proposal breaks or touches at its EE speeds now and
        along its prediction held over the horizon: one batched forward-kinematics pass
        (:func:`_chain`)."""
        cfg, tol = expert.config, self.config.margin_tolerance
        spec = expert.spec
        out = []
        steps = np.arange(cfg.horizon + 1, dtype=float)[:, None]
        origins, twists, rots = _chain(qpos + steps * cfg.ts_s * proposed, proposed)
        v, w = twists[0, :3], twists[0, 3:]  # the proposal's EE twist now
        f = cfg.speed_filter_margin
        if cfg.ee_speed_bound and np.linalg.norm(v) > f * cfg.ee_speed_max_mps:
            out.append("ee_speed")
        if cfg.ee_angular_speed_bound and np.linalg.norm(w) > f * cfg.ee_angular_speed_max_radps:
            out.append("ee_angular_speed")
        frames, ee = origins[1:, 1:], origins[1:, 6]  # frames 1..6 over k = 1..H
        q = qpos + steps[1:] * cfg.ts_s * proposed
        hit = set()
        if spec.ee_height_min_m is not None and np.any(ee[:, 2] < spec.ee_height_min_m + tol):
            hit.add("ground")
        if spec.joint_low is not None and (
            np.any(q < np.array(spec.joint_low) + tol)
            or np.any(q > np.array(spec.joint_high) - tol)
        ):
            hit.add("joint_box")
        params = expert.parameters
        cam, target = params[P_LAYOUT["camera"]], params[P_LAYOUT["p_obj"]]
        if spec.occlusion_radius_m is not None and spec.occlusion_frames:
            alpha = target - cam
            beta = frames[:, [i - 1 for i in spec.occlusion_frames]] - cam  # (H, F, 3)
            d2 = alpha @ alpha - (beta @ alpha) ** 2 / np.einsum("hfk,hfk->hf", beta, beta)
            if np.any(d2 < (spec.occlusion_radius_m + tol) ** 2):
                hit.add("occlusion")
        rows = expert.obstacles[: spec.obstacles]
        rows = rows[rows[:, 4] > 0.0]
        if rows.size and spec.arm_points:
            fingers_open = params[P_LAYOUT["fingers_open"].start] > 0.0
            names = [n for n in spec.arm_points if fingers_open or ARM_POINTS[n].offset is None]
            pts = np.stack([_arm_points(frames, ee, n, rots[1:]) for n in names], axis=1)
            r_pt = np.array([ARM_POINTS[n][3] for n in names])
            is_hand = np.array([ARM_POINTS[n][4] for n in names])
            x, y, z_lo, z_hi, radius, hand = (rows[:, i] for i in range(6))
            z = pts[..., 2:3]
            dz = np.maximum(np.maximum(z_lo - z, z - z_hi), 0.0)  # (H, P, M)
            d2 = (pts[..., 0:1] - x) ** 2 + (pts[..., 1:2] - y) ** 2 + dz**2
            inside = d2 < (radius + r_pt[:, None] + tol) ** 2
            counts = ~(is_hand[:, None] & (hand == 0.0)[None, :])  # hand points: flagged rows
            if np.any(inside & counts):
                hit.add("obstacle")
        out += [c for c in CONSTRAINTS if c in hit]
        return tuple(out)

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
