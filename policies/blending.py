"""Intent inference and arbitration between the user and the NMPC (shared autonomy).

One control step of :class:`SharedAutonomyPolicy` is one pass through the layout of
STYLE.md: the user's twist (from the observation) updates the goal belief of a
:class:`GoalPredictor`; an arbitration rule turns the belief into the user's share
``alpha``; the NMPC computes the joint velocities.

Convention (thesis eq. 2.1): ``X = (1 - alpha) X_robot + alpha X_human``, so
**alpha is the user's share**: ``alpha = 1`` is pure teleoperation, ``alpha = 0`` is
autonomous reaching toward the predicted goal. (Dragan & Srinivasa and Gopinath &
Argall write alpha for the robot's share; here their robot share is ``1 - alpha``.)

Arbitration variants, each a small class:

- :class:`FixedAlpha`: constant alpha, policy blending of the two NMPC solutions.
- :class:`ConfidenceRamp`: Gopinath & Argall's ramp of the robot share on the
  confidence (the largest belief).
- :class:`PredictThenAct`: autonomous for the top goal once ``p1 - p2 > margin``.
- :class:`HindsightAssist`: hindsight-optimisation-style additive assistance, the
  belief-weighted twist toward every goal added to the user's twist.
- :class:`CostBlending`: alpha interpolates the NMPC's *weights* (and references)
  between autonomous reaching and tracking the user's twist, so the blended command
  is one NMPC solution and respects every constraint of the NMPC.

Policy blending (the first three) blends two constraint-satisfying joint-velocity
commands; the box and speed constraints are convex, so the blend satisfies them, but
the ground and occlusion constraints are not guaranteed for the blend. While
``alpha < 1`` the user's half ``X_human`` is the user's twist tracked by the
teleoperation NMPC with its hold pose re-latched at the current pose every step: a
pose held since the last mode switch would pull against the robot's half and stall
the blend short of the goal (the same for the pose reference of cost blending). A
half with zero share is not solved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import jacobian, quat_angle, rotation_error
from jaco_env.robot import STATE_LAYOUT, JacoRobot, home_error, load_model
from jaco_env.users.joystick import COMMAND_LAYOUT, JoystickConfig, Mode
from jaco_env.users.models import clip_norm
from policies.nmpc_expert import ModeWeights, NMPCExpert
from policies.teleop import scale_to_limits

__all__ = [
    "ApproachConfig",
    "Arbitration",
    "AutonomousPolicy",
    "ConfidenceRamp",
    "CostBlending",
    "FixedAlpha",
    "GoalPredictor",
    "HindsightAssist",
    "HoldPose",
    "NMPCTeleopPolicy",
    "PredictThenAct",
    "PredictorConfig",
    "SharedAutonomyPolicy",
    "StepRecord",
    "approach_target",
    "interpolate_weights",
    "parse_observation",
]

_JOY = JoystickConfig()
#: Full-scale user twist per axis ([m/s] x 3, [rad/s] x 3): normalises twists.
TWIST_SCALE = np.repeat([_JOY.max_linear_speed_mps, _JOY.max_angular_speed_rps], 3)


# -- observations --------------------------------------------------------------------


@dataclass(frozen=True)
class ParsedObservation:
    """The parts of a ``JacoSharedAutonomy-v0`` / ``JacoTeleop-v0`` observation used here."""

    qpos: np.ndarray
    """Joint angles (6,), rad."""
    ee_pos: np.ndarray
    """EE position (3,), m."""
    ee_quat: np.ndarray
    """EE orientation (4,), w first."""
    goals: np.ndarray
    """Candidate grasp poses (n, 7)."""
    twist: np.ndarray
    """User twist (6,), [m/s; rad/s], base frame."""
    finger_vel: float
    """User finger velocity (rad/s)."""
    mode: Mode
    """User joystick mode."""
    home: bool
    """The user requested the home pose."""
    desired_goal: np.ndarray | None
    """The user's goal (7,) if the environment reveals it (oracle), else None."""


def parse_observation(observation: dict) -> ParsedObservation:
    """Split one (unbatched) dict observation into named parts.

    Raises:
        ValueError: for a batched observation (the policies here are stateful per
            episode; run one policy per environment).
    """
    robot = np.asarray(observation["observation"], dtype=float)
    if robot.ndim != 1:
        if robot.shape[0] != 1:
            raise ValueError(
                "shared-autonomy policies keep a belief per episode; pass one observation "
                f"at a time, got a batch of {robot.shape[0]}"
            )
        observation = {k: np.asarray(v)[0] for k, v in observation.items()}
        robot = robot[0]
    cmd = np.asarray(observation["user_command"], dtype=float)
    mode_hot = cmd[COMMAND_LAYOUT["mode_one_hot"]]
    desired = observation.get("desired_goal")
    return ParsedObservation(
        qpos=robot[STATE_LAYOUT["qpos"]],
        ee_pos=robot[STATE_LAYOUT["ee_pos"]],
        ee_quat=robot[STATE_LAYOUT["ee_quat"]],
        goals=np.asarray(observation["candidate_goals"], dtype=float).reshape(-1, 7),
        twist=cmd[COMMAND_LAYOUT["twist"]].copy(),
        finger_vel=float(cmd[COMMAND_LAYOUT["finger_vel"]][0]),
        mode=Mode(int(np.argmax(mode_hot)) + 1),
        home=bool(cmd[COMMAND_LAYOUT["home_request"]][0] > 0.5),
        desired_goal=None if desired is None else np.asarray(desired, dtype=float),
    )


def _is_start(episode_start) -> bool:
    """Whether an SB3 ``episode_start`` flag (None, bool or array) marks a new episode."""
    return episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0])


def _hand_z(quat: np.ndarray) -> np.ndarray:
    """Third column (approach axis) of the rotation of unit quaternion(s) (..., 4),
    (w, x, y, z); returns (..., 3)."""
    quat = np.asarray(quat, dtype=float)
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], -1)


def rotation_errors(q_goals: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation vectors (n, 3), rad, base frame, that turn ``q`` into each of
    ``q_goals`` (n, 4): vectorised :func:`jaco_env.kinematics.rotation_error` (same
    shortest-way-round convention), one numpy pass instead of a loop over goals."""
    qg = np.asarray(q_goals, dtype=float).reshape(-1, 4)
    w1, x1, y1, z1 = np.asarray(q, dtype=float)
    x1, y1, z1 = -x1, -y1, -z1  # conjugate of q
    w0, x0, y0, z0 = qg.T
    w = w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1
    v = np.empty((len(qg), 3))
    v[:, 0] = w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1
    v[:, 1] = w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1
    v[:, 2] = w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1
    neg = w < 0.0
    w = np.abs(w)
    v[neg] *= -1.0
    s = np.sqrt(np.einsum("ij,ij->i", v, v))
    angle = 2.0 * np.arctan2(s, w)
    scale = np.full_like(s, 2.0)
    big = s > 1e-12
    scale[big] = angle[big] / s[big]
    return v * scale[:, None]


# -- intent inference ------------------------------------------------------------------


@dataclass(frozen=True)
class PredictorConfig:
    """Settings of the maximum-entropy goal predictor."""

    linear_speed_mps: float = _JOY.max_linear_speed_mps
    """Speed that turns distance into time in the cost-to-go (m/s; joystick full scale)."""
    angular_speed_radps: float = _JOY.max_angular_speed_rps
    """Angular speed that turns angle into time in the cost-to-go (rad/s)."""
    rationality_per_s: float = 30.0
    """Inverse temperature beta of the Boltzmann user model (1/s): the log-belief of
    goal g falls by ``beta (Q_g - V_g)``, with costs in seconds."""
    max_belief: float = 0.99
    """Largest belief any goal may hold (Javdani et al. 2018), so the belief recovers
    when the user changes its mind."""
    max_step_evidence: float = 3.0
    """Largest change of log-odds between two goals from one step (robustness to
    accidental inputs)."""


class GoalPredictor:
    """Bayesian, maximum-entropy goal prediction (Dragan & Srinivasa 2013; Javdani et
    al. 2018).

    Each step with user twist ``u``: ``log b(g) <- log b(g) - beta (Q_g(x, u) -
    V_g(x))``, normalise, clip the largest belief at ``max_belief``. The cost of a
    step is its duration, so ``V_g(x)`` is the time to go to goal ``g`` at joystick
    speed (translation plus rotation, done one mode at a time by the user) and
    ``Q_g(x, u) = dt + V_g(x + u dt)``. An idle stick gives ``Q - V = dt`` for every
    goal: no evidence, the belief stays where it is.

    Args:
        config: predictor settings.
        seed: seed of the tie-breaking order among equally likely goals.
    """

    def __init__(self, config: PredictorConfig | None = None, seed: int | None = 0):
        self.config = config or PredictorConfig()
        self._rng = np.random.default_rng(seed)
        self._log_b = np.zeros(1)
        self._tie_rank = np.zeros(1)

    def reset(self, n_goals: int, seed: int | None = None, prior: np.ndarray | None = None) -> None:
        """Start an episode with ``n_goals`` candidates and a uniform (or given) prior.

        Args:
            n_goals: number of candidate goals.
            seed: reseed the tie-breaking generator (None: continue its stream).
            prior: prior belief (n_goals,), positive; uniform if None.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if prior is None:
            prior = np.full(n_goals, 1.0 / n_goals)
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (n_goals,) or np.any(prior <= 0):
            raise ValueError(f"prior must be {n_goals} positive numbers, got {prior}")
        self._log_b = np.log(prior / prior.sum())
        self._tie_rank = self._rng.permutation(n_goals).astype(float)

    @property
    def n_goals(self) -> int:
        """Number of candidate goals of the episode."""
        return self._log_b.size

    @property
    def belief(self) -> np.ndarray:
        """Current belief over the goals (n,), sums to 1."""
        return np.exp(self._log_b)

    @property
    def predicted_goal(self) -> int:
        """Index of the most likely goal; ties broken by a seeded order."""
        b = self.belief
        top = np.flatnonzero(b >= b.max() - 1e-12)
        return int(top[np.argmin(self._tie_rank[top])])

    def cost_to_go(self, ee_pos: np.ndarray, ee_quat: np.ndarray, goals: np.ndarray):
        """``V_g`` (n,), s: translation time plus rotation time to each goal."""
        cfg = self.config
        goals = np.asarray(goals, dtype=float).reshape(-1, 7)
        dist = np.linalg.norm(goals[:, :3] - ee_pos, axis=1)
        ang = quat_angle(goals[:, 3:7], np.broadcast_to(ee_quat, (len(goals), 4)))
        return dist / cfg.linear_speed_mps + ang / cfg.angular_speed_radps

    def advantages(self, ee_pos, ee_quat, twist, goals, dt_s: float) -> np.ndarray:
        """``Q_g(x, u) - V_g(x)`` (n,), s, of the user twist ``u`` for every goal."""
        cfg = self.config
        goals = np.asarray(goals, dtype=float).reshape(-1, 7)
        twist = np.asarray(twist, dtype=float)
        e_pos = goals[:, :3] - ee_pos
        d_now = np.linalg.norm(e_pos, axis=1)
        d_next = np.linalg.norm(e_pos - twist[:3] * dt_s, axis=1)
        e_rot = np.array([rotation_error(g[3:7], ee_quat) for g in goals])  # n is small
        a_now = np.linalg.norm(e_rot, axis=1)
        a_next = np.linalg.norm(e_rot - twist[3:6] * dt_s, axis=1)
        dv = (d_next - d_now) / cfg.linear_speed_mps + (a_next - a_now) / cfg.angular_speed_radps
        return dt_s + dv

    def update(self, ee_pos, ee_quat, twist, goals, dt_s: float) -> np.ndarray:
        """Bayesian update with one user twist; returns the new belief (n,)."""
        cfg = self.config
        goals = np.asarray(goals, dtype=float).reshape(-1, 7)
        if len(goals) != self.n_goals:
            raise ValueError(f"predictor was reset for {self.n_goals} goals, got {len(goals)}")
        if not np.any(twist):
            return self.belief
        evidence = -cfg.rationality_per_s * self.advantages(ee_pos, ee_quat, twist, goals, dt_s)
        evidence -= evidence.max()
        evidence = np.maximum(evidence, -cfg.max_step_evidence)
        log_b = self._log_b + evidence
        log_b -= np.logaddexp.reduce(log_b)
        self._log_b = self._clip(log_b)
        return self.belief

    def _clip(self, log_b: np.ndarray) -> np.ndarray:
        """Cap the largest belief at ``max_belief``, rescaling the others."""
        cap = self.config.max_belief
        b = np.exp(log_b)
        k = int(np.argmax(b))
        if b[k] <= cap or b.size == 1:
            return log_b
        rest = np.delete(b, k)
        rest = rest / rest.sum() if rest.sum() > 0 else np.full(rest.size, 1.0 / rest.size)
        out = np.insert(rest * (1.0 - cap), k, cap)
        return np.log(np.maximum(out, 1e-300))


# -- the robot's reach and the user's teleoperation ------------------------------------


@dataclass(frozen=True)
class ApproachConfig:
    """Pre-grasp funnel of the autonomous reach: the hand aims at a point behind the
    grasp along its approach axis until it is aligned, so it does not hit the object
    with its side."""

    distance_m: float = 0.1
    """Pre-grasp offset along the grasp's approach axis when far from aligned (m)."""
    lateral_tolerance_m: float = 0.05
    """Lateral distance from the approach axis at which the full offset applies (m)."""
    angle_tolerance_rad: float = 0.3
    """Orientation error at which the full offset applies (rad)."""


def approach_target(
    ee_pos: np.ndarray, ee_quat: np.ndarray, goal: np.ndarray, config: ApproachConfig
) -> np.ndarray:
    """Target pose (7,) of the autonomous reach toward the grasp pose ``goal``.

    The position is ``p_goal - d z_goal`` with ``d = distance_m * min(1, max(lateral /
    lateral_tolerance, angle / angle_tolerance))``: it slides onto the grasp as the
    hand lines up with the approach axis and the grasp orientation.
    """
    return approach_targets(ee_pos, ee_quat, np.asarray(goal, dtype=float)[None], config)[0]


def approach_targets(
    ee_pos: np.ndarray, ee_quat: np.ndarray, goals: np.ndarray, config: ApproachConfig
) -> np.ndarray:
    """:func:`approach_target` for every grasp pose of ``goals`` (n, 7) at once (n, 7)."""
    goals = np.asarray(goals, dtype=float).reshape(-1, 7)
    z_goal = _hand_z(goals[:, 3:7])
    e = np.asarray(ee_pos, dtype=float) - goals[:, :3]
    along = np.sum(e * z_goal, axis=1, keepdims=True)
    lateral = np.linalg.norm(e - along * z_goal, axis=1)
    angle = quat_angle(goals[:, 3:7], np.broadcast_to(np.asarray(ee_quat, float), (len(goals), 4)))
    scale = np.minimum(
        1.0, np.maximum(lateral / config.lateral_tolerance_m, angle / config.angle_tolerance_rad)
    )
    targets = goals.copy()
    targets[:, :3] = goals[:, :3] - config.distance_m * scale[:, None] * z_goal
    return targets


def _clip_rows(v: np.ndarray, max_norm: float) -> np.ndarray:
    """:func:`clip_norm` applied to every row of ``v`` (n, d)."""
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v * np.minimum(1.0, max_norm / np.maximum(n, 1e-300))


def _solve_time_s(expert: NMPCExpert) -> float:
    """Time of the expert's last call: RTI preparation + feedback (s)."""
    rec = expert.last_record
    return 0.0 if rec is None else rec.preparation_s + rec.feedback_s


def _feedback_time_s(expert: NMPCExpert) -> float:
    """Feedback (QP) part of the expert's last call (s): the latency after the state
    is measured, the number the thesis reports as the RTI step time."""
    rec = expert.last_record
    return 0.0 if rec is None else rec.feedback_s


class _Homing:
    """Joint-space homing on the user's request, as in ``policies.teleop``."""

    def __init__(self, gain_per_s: float = 1.5):
        model = load_model()
        import mujoco

        robot = JacoRobot(model, mujoco.MjData(model))
        self.gain_per_s = float(gain_per_s)
        self.joint_limited = robot.joint_limited
        self.limit = robot.joint_vel_high

    def command(self, qpos: np.ndarray) -> np.ndarray:
        return scale_to_limits(self.gain_per_s * home_error(qpos, self.joint_limited), self.limit)


class HoldPose:
    """Goal-free pose reference of teleoperation: the current EE position (latched
    while the user rotates) and the orientation latched while the user translates."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        """Forget the latched pose."""
        self._pose: np.ndarray | None = None
        self._mode: Mode | None = None

    def __call__(self, obs: ParsedObservation) -> np.ndarray:
        """The hold pose (7,) for the user's current mode."""
        if self._pose is None or obs.mode != self._mode:
            self._pose = np.concatenate([obs.ee_pos, obs.ee_quat])
            self._mode = obs.mode
        pose = self._pose.copy()
        if obs.mode == Mode.POSITION:
            pose[:3] = obs.ee_pos
        elif obs.mode == Mode.ORIENTATION:
            pose[3:7] = obs.ee_quat
        return pose


def _timed_solve(policy, obs: ParsedObservation, target: np.ndarray, mode: str) -> np.ndarray:
    """One NMPC solve of ``policy.expert`` toward ``target`` with the user's twist as the
    velocity reference; records the solve and feedback times on ``policy``."""
    u = policy.expert.solve(obs.qpos, target, obs.twist, mode=mode)
    policy.last_solve_time_s = _solve_time_s(policy.expert)
    policy.last_feedback_time_s = _feedback_time_s(policy.expert)
    return u


class NMPCTeleopPolicy:
    """Pure teleoperation: the NMPC tracks the user's twist in the user's mode.

    Joystick modes 1, 2, 3 use the weight modes ``expert.config.joystick_modes``
    (thesis ``position``, ``orientation``, ``fingers`` by default); the pose reference
    is the goal-free :class:`HoldPose`. On a home request the arm goes home in joint space, as in
    :class:`policies.teleop.TeleopPolicy`.

    Args:
        expert: the NMPC this policy owns (its warm start follows this policy's calls).
    """

    def __init__(self, expert: NMPCExpert):
        self.expert = expert
        #: Joystick mode -> NMPC weight mode, from ``expert.config.joystick_modes``.
        self.modes = dict(zip(Mode, expert.config.joystick_modes, strict=True))
        self.hold_pose = HoldPose()
        self._homing = _Homing()
        self.reset()

    def reset(self) -> None:
        """Start an episode: cold NMPC, no latched pose."""
        self.expert.reset()
        self.hold_pose.reset()
        self.last_solve_time_s = self.last_feedback_time_s = 0.0

    def joint_velocities(self, obs: ParsedObservation) -> np.ndarray:
        """Joint velocities (6,), rad/s, for one parsed observation."""
        self.last_solve_time_s = self.last_feedback_time_s = 0.0
        if obs.home:
            self.expert.reset()
            return self._homing.command(obs.qpos)
        return _timed_solve(self, obs, self.hold_pose(obs), self.modes[obs.mode])

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol: ``(action (7,) float32, state)``."""
        if _is_start(episode_start):
            self.reset()
        obs = parse_observation(observation)
        u = self.joint_velocities(obs)
        return np.append(u, obs.finger_vel).astype(np.float32), state


class AutonomousPolicy:
    """Autonomous reaching with the NMPC toward a known goal (the oracle baseline).

    Uses the pre-grasp funnel (:func:`approach_target`) and the weight mode
    ``robot_mode``; the user's twist stays a weak reference, as in the thesis's
    autonomous mode. The goal is ``desired_goal`` of the observation (the environment
    must reveal it: ``reveal_goal=True``).

    Args:
        expert: the NMPC this policy owns.
        approach: pre-grasp funnel settings.
        robot_mode: NMPC weight mode of the reach.
    """

    def __init__(
        self,
        expert: NMPCExpert,
        approach: ApproachConfig | None = None,
        robot_mode: str = "autonomous_fast",
    ):
        self.expert = expert
        self.approach = approach or ApproachConfig()
        self.robot_mode = robot_mode
        self._homing = _Homing()
        self.last_solve_time_s = self.last_feedback_time_s = 0.0

    def reset(self) -> None:
        """Start an episode (cold NMPC)."""
        self.expert.reset()

    def target(self, obs: ParsedObservation, goal: np.ndarray) -> np.ndarray:
        """Pose reference (7,) of the reach toward ``goal``."""
        return approach_target(obs.ee_pos, obs.ee_quat, goal, self.approach)

    def joint_velocities(self, obs: ParsedObservation, goal: np.ndarray) -> np.ndarray:
        """Joint velocities (6,), rad/s, of the reach toward ``goal`` (7,)."""
        return _timed_solve(self, obs, self.target(obs, goal), self.robot_mode)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol: ``(action (7,) float32, state)``; needs ``desired_goal``."""
        if _is_start(episode_start):
            self.reset()
        obs = parse_observation(observation)
        if obs.desired_goal is None:
            raise ValueError(
                "AutonomousPolicy needs 'desired_goal' (make the env with reveal_goal=True)"
            )
        if obs.home:
            self.expert.reset()
            self.last_solve_time_s = self.last_feedback_time_s = 0.0
            return np.append(self._homing.command(obs.qpos), 0.0).astype(np.float32), state
        u = self.joint_velocities(obs, obs.desired_goal)
        return np.append(u, 0.0).astype(np.float32), state


# -- arbitration -----------------------------------------------------------------------


#: NMPC weights that track a reference twist, linear and angular, tightly (the
#: thesis's position-mode velocity weight on both blocks, weak pose terms).
TRACK_WEIGHTS = ModeWeights.from_blocks(5e-4, 5e-4, 5e4, 5e4, 1e-8, 1e-6, 1e-6)


def interpolate_weights(robot: ModeWeights, user: ModeWeights, alpha: float) -> ModeWeights:
    """Geometric interpolation ``w = w_robot^(1 - alpha) w_user^alpha`` per weight.

    The thesis weights span twelve orders of magnitude, so a linear blend would be
    the user's weights for any alpha above ~1e-4; the geometric one moves evenly in
    log-space. alpha is the user's share: 0 gives ``robot`` and 1 gives ``user``
    exactly.
    """
    a = float(alpha)
    if a <= 0.0:
        return robot
    if a >= 1.0:
        return user

    def mix(wr, wu):
        return tuple(float(r ** (1.0 - a) * u**a) for r, u in zip(wr, wu, strict=True))

    return ModeWeights(
        stage=mix(robot.stage, user.stage), terminal=mix(robot.terminal, user.terminal)
    )


class Arbitration:
    """Base of the arbitration rules: maps the belief to alpha, the **user's** share
    (thesis eq. 2.1), and says how the command is formed.

    Attributes:
        name: short name used in benchmark tables.
        blend: ``"policy"`` (joint-velocity blend of the robot's and the user's NMPC
            solutions), ``"cost"`` (one NMPC with interpolated weights) or
            ``"additive"`` (user twist plus assistance).
    """

    name = "arbitration"
    blend = "policy"

    def alpha(self, belief: np.ndarray) -> float:
        """User's share alpha in [0, 1] for the belief (n,)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Start an episode (stateless rules do nothing)."""


@dataclass(frozen=True)
class FixedAlpha(Arbitration):
    """Constant user share: ``X = (1 - alpha) X_robot + alpha X_human``."""

    alpha_user: float = 0.5
    """alpha, the user's share (1 = teleoperation, 0 = autonomous)."""
    name: str = "fixed"

    def __post_init__(self):
        if not 0.0 <= self.alpha_user <= 1.0:
            raise ValueError(f"alpha_user must be in [0, 1], got {self.alpha_user}")

    def alpha(self, belief):
        return self.alpha_user


@dataclass(frozen=True)
class ConfidenceRamp(Arbitration):
    """Gopinath & Argall's confidence ramp: the robot share ``1 - alpha`` is 0 below
    ``c0 = c0_times_uniform / n``, rises linearly to ``robot_share_max`` at ``c1 =
    c1_times_uniform / n``; confidence is the largest belief."""

    c0_times_uniform: float = 1.05
    """Confidence where assistance starts, in multiples of the uniform belief 1/n."""
    c1_times_uniform: float = 1.1
    """Confidence where assistance is full, in multiples of 1/n."""
    robot_share_max: float = 0.7
    """Largest robot share ``1 - alpha`` (Gopinath & Argall: 0.7)."""
    name: str = "ramp"

    def __post_init__(self):
        if not 0.0 < self.c0_times_uniform < self.c1_times_uniform:
            raise ValueError("need 0 < c0_times_uniform < c1_times_uniform")
        if not 0.0 <= self.robot_share_max <= 1.0:
            raise ValueError("robot_share_max must be in [0, 1]")

    def alpha(self, belief):
        n = len(belief)
        c0, c1 = self.c0_times_uniform / n, self.c1_times_uniform / n
        ramp = min(max((float(np.max(belief)) - c0) / (c1 - c0), 0.0), 1.0)
        return 1.0 - self.robot_share_max * ramp


@dataclass(frozen=True)
class PredictThenAct(Arbitration):
    """Teleoperation until the top goal leads the second by ``margin``; then the robot
    acts for the top goal with user share ``alpha_acting``."""

    margin: float = 0.4
    """Belief lead ``p1 - p2`` that triggers autonomous action."""
    alpha_acting: float = 0.0
    """User share while acting (0: fully autonomous)."""
    name: str = "predict_then_act"

    def alpha(self, belief):
        if len(belief) < 2:
            return self.alpha_acting
        p = np.sort(belief)
        return self.alpha_acting if p[-1] - p[-2] > self.margin else 1.0


@dataclass(frozen=True)
class CostBlending(Arbitration):
    """alpha interpolates the NMPC's cost between autonomous reaching toward the
    predicted goal (alpha = 0) and tracking the user's twist in the user's mode with
    the goal-free hold pose (alpha = 1): weights geometrically
    (:func:`interpolate_weights`), pose reference linearly (orientation by normalised
    lerp). The command is one NMPC solution, so it respects every constraint."""

    rule: Arbitration = ConfidenceRamp()
    """Rule that gives alpha from the belief."""
    name: str = "cost_blend"
    blend: str = "cost"

    def alpha(self, belief):
        return self.rule.alpha(belief)


@dataclass(frozen=True)
class HindsightAssist(Arbitration):
    """Hindsight-optimisation-style additive assistance (Javdani et al. 2015/2018, first
    order): the NMPC tracks ``u_h + gain * sum_g b(g) a_g`` where ``a_g`` is the
    saturated twist toward goal ``g``'s approach target, so the robot helps toward what
    the goals have in common before it knows which one. alpha (recorded) is the user's
    share of the normalised reference, ``|u_h| / (|u_h| + |assist|)``."""

    gain: float = 1.0
    """Scale of the assistance twist (1 = full joystick speed toward the expectation)."""
    position_gain_per_s: float = 2.0
    """P-gain of each goal's linear assistance (1/s)."""
    orientation_gain_per_s: float = 2.0
    """P-gain of each goal's angular assistance (1/s)."""
    track_weights: ModeWeights = TRACK_WEIGHTS
    """NMPC weights: track the reference twist (linear and angular) tightly."""
    name: str = "hindsight"
    blend: str = "additive"

    def alpha(self, belief):
        return float("nan")  # set from the twists by the policy

    def assistance(self, obs: ParsedObservation, belief, approach: ApproachConfig):
        """Belief-weighted assistance twist (6,), [m/s; rad/s]."""
        tgt = approach_targets(obs.ee_pos, obs.ee_quat, obs.goals, approach)
        v = _clip_rows(self.position_gain_per_s * (tgt[:, :3] - obs.ee_pos), TWIST_SCALE[0])
        w = _clip_rows(
            self.orientation_gain_per_s * rotation_errors(tgt[:, 3:7], obs.ee_quat),
            TWIST_SCALE[3],
        )
        b = np.asarray(belief, dtype=float)
        return self.gain * np.concatenate([b @ v, b @ w])


# -- the shared-autonomy policy -------------------------------------------------------


@dataclass(frozen=True)
class StepRecord:
    """What :class:`SharedAutonomyPolicy` decided at one step."""

    belief: np.ndarray
    """Belief over the candidate goals (n,) after this step's update."""
    alpha: float
    """User's share alpha in [0, 1] (thesis eq. 2.1)."""
    predicted_goal: int
    """Index of the most likely goal."""
    reference_twist: np.ndarray
    """Reference twist (6,) the command follows: the user's for teleoperation, the
    blended / assisted one otherwise ([m/s; rad/s])."""
    solve_time_s: float
    """NMPC time spent in this step, all solves, preparation + feedback (s)."""
    solver_status: str
    """Status of the main NMPC solve (``NMPCRecord.status``; ``homing`` when homing)."""
    feedback_time_s: float = 0.0
    """Feedback (QP) part of ``solve_time_s`` (s), all solves of the step."""


class SharedAutonomyPolicy:
    """Goal prediction + arbitration + NMPC, with the SB3 ``predict`` protocol.

    Args:
        expert: the NMPC of the robot's side (autonomous reach, cost blending, additive
            assistance). Policy blending builds a second NMPC with the same config for
            the user's side (its own warm start), the teleoperation baseline's.
        arbitration: one of the arbitration classes.
        predictor: goal predictor; a default one if None.
        approach: pre-grasp funnel of the robot's reach.
        robot_mode: NMPC weight mode of the robot's reach.
        dt_s: control period (s) for the belief update (the env's ``control_dt``).
        seed: the predictor is reseeded with it at every episode start, so an episode
            does not depend on the ones before it.

    Attributes:
        history: one :class:`StepRecord` per call since the last reset.
    """

    def __init__(
        self,
        expert: NMPCExpert,
        arbitration: Arbitration,
        predictor: GoalPredictor | None = None,
        approach: ApproachConfig | None = None,
        robot_mode: str = "autonomous_fast",
        dt_s: float = 0.05,
        seed: int = 0,
    ):
        self.expert = expert
        self.arbitration = arbitration
        self.predictor = predictor or GoalPredictor()
        self.robot = AutonomousPolicy(expert, approach, robot_mode)
        needs_user = arbitration.blend == "policy"
        self.teleop = NMPCTeleopPolicy(NMPCExpert(expert.config)) if needs_user else None
        self._hold = HoldPose()
        self._homing = _Homing()
        self.dt_s = float(dt_s)
        self.seed = int(seed)
        self.history: list[StepRecord] = []
        self._started = False

    def reset(self) -> None:
        """Start an episode: cold NMPCs, the belief reset on the next observation."""
        self.expert.reset()
        if self.teleop is not None:
            self.teleop.reset()
        self._hold.reset()
        self.arbitration.reset()
        self.history = []
        self._started = False

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol: ``(action (7,) float32, state)``; appends to ``history``."""
        if _is_start(episode_start):
            self.reset()
        obs = parse_observation(observation)
        if not self._started:
            self.predictor.reset(len(obs.goals), seed=self.seed)
            self._started = True
        belief = self.predictor.update(obs.ee_pos, obs.ee_quat, obs.twist, obs.goals, self.dt_s)
        goal_index = self.predictor.predicted_goal
        goal = obs.goals[goal_index]
        if obs.home:
            u, alpha, ref, t_s, status = self._home(obs)
            t_fb = 0.0
        elif self.arbitration.blend == "policy":
            u, alpha, ref, t_s, status = self._policy_blend(obs, belief, goal)
            t_fb = self.teleop.last_feedback_time_s + self.robot.last_feedback_time_s
        elif self.arbitration.blend == "cost":
            u, alpha, ref, t_s, status = self._cost_blend(obs, belief, goal)
            t_fb = _feedback_time_s(self.expert)
        else:
            u, alpha, ref, t_s, status = self._additive(obs, belief)
            t_fb = _feedback_time_s(self.expert)
        self.history.append(
            StepRecord(belief.copy(), float(alpha), goal_index, ref, t_s, status, t_fb)
        )
        return np.append(u, obs.finger_vel).astype(np.float32), state

    # -- the variants ----------------------------------------------------------------
    def _home(self, obs):
        self.expert.reset()
        if self.teleop is not None:
            self.teleop.expert.reset()
        return self._homing.command(obs.qpos), 1.0, obs.twist, 0.0, "homing"

    def _policy_blend(self, obs, belief, goal):
        alpha = float(self.arbitration.alpha(belief))
        if alpha < 1.0:
            # Blending: X_human is the user's twist, not a pose servo. Re-latch the
            # hold pose at the current pose, so the user's NMPC has no restoring term
            # toward a stale pose that would cancel the robot's half of the blend.
            self.teleop.hold_pose.reset()
        # A side with zero share is not solved (its result would be multiplied by 0);
        # its NMPC is reset so it starts cold, not from a stale guess, when its share
        # returns. alpha = 1 is then exactly the teleoperation baseline.
        zero = np.zeros(6)
        if alpha > 0.0:
            u_user = self.teleop.joint_velocities(obs)
            status = self.teleop.expert.last_record.status
        else:
            u_user = zero
            self.teleop.reset()
        if alpha < 1.0:
            u_robot = self.robot.joint_velocities(obs, goal)
            status = self.expert.last_record.status
        else:
            u_robot = zero
            self.robot.reset()
            self.robot.last_solve_time_s = self.robot.last_feedback_time_s = 0.0
        u = (1.0 - alpha) * u_robot + alpha * u_user
        ref = (1.0 - alpha) * (jacobian(obs.qpos) @ u_robot) + alpha * obs.twist
        t_s = self.teleop.last_solve_time_s + self.robot.last_solve_time_s
        return u, alpha, ref, t_s, status

    def _cost_blend(self, obs, belief, goal):
        alpha = float(self.arbitration.alpha(belief))
        user_mode = self.expert.config.joystick_modes[int(obs.mode) - 1]
        weights = interpolate_weights(
            self.expert.modes[self.robot.robot_mode], self.expert.modes[user_mode], alpha
        )
        if alpha < 1.0:
            self._hold.reset()  # no pull toward a stale pose while assisting (see above)
        hold = self._hold(obs)
        robot_target = self.robot.target(obs, goal)
        target = _lerp_pose(robot_target, hold, alpha)
        u = self.expert.solve(obs.qpos, target, obs.twist, weights=weights)
        return u, alpha, obs.twist, _solve_time_s(self.expert), self.expert.last_record.status

    def _additive(self, obs, belief):
        arb: HindsightAssist = self.arbitration  # type: ignore[assignment]
        assist = arb.assistance(obs, belief, self.robot.approach)
        ref = obs.twist + assist
        ref[:3] = clip_norm(ref[:3], TWIST_SCALE[0])
        ref[3:] = clip_norm(ref[3:], TWIST_SCALE[3])
        n_user = float(np.linalg.norm(obs.twist / TWIST_SCALE))
        n_assist = float(np.linalg.norm(assist / TWIST_SCALE))
        alpha = n_user / (n_user + n_assist) if n_user + n_assist > 0 else 1.0
        hold = self._hold(obs)
        u = self.expert.solve(obs.qpos, hold, ref, weights=arb.track_weights)
        return u, alpha, ref, _solve_time_s(self.expert), self.expert.last_record.status


def _lerp_pose(pose0: np.ndarray, pose1: np.ndarray, t: float) -> np.ndarray:
    """Pose between ``pose0`` (t = 0, exact) and ``pose1`` (t = 1, exact): linear in
    position, normalised lerp of the quaternion on the shorter arc."""
    if t <= 0.0:
        return pose0
    if t >= 1.0:
        return pose1
    q0, q1 = pose0[3:7], pose1[3:7]
    if q0 @ q1 < 0:
        q1 = -q1
    q = (1.0 - t) * q0 + t * q1
    return np.concatenate([(1.0 - t) * pose0[:3] + t * pose1[:3], q / np.linalg.norm(q)])
