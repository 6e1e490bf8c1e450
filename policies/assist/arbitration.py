"""Arbitration rules: strategy objects that turn one step's context (parsed observation,
belief, predicted goal, the two NMPC-driven sides) into the step's joint velocities and
record, :meth:`Arbitration.step` -> :class:`ArbitrationStep`.

Convention (thesis eq. 2.1): ``X = (1 - alpha) X_robot + alpha X_human``, so
**alpha is the user's share**: ``alpha = 1`` is pure teleoperation, ``alpha = 0`` is
autonomous reaching toward the predicted goal. (Dragan & Srinivasa and Gopinath &
Argall write alpha for the robot's share; here their robot share is ``1 - alpha``.)

- Policy blending (:class:`BlendRule`: :class:`FixedAlpha`, :class:`ConfidenceRamp`,
  :class:`PredictThenAct`) blends the joint velocities of the two sides' NMPCs. The box
  and speed constraints are convex, so the blend satisfies them; the ground and
  occlusion constraints are not guaranteed for the blend. A side with zero share is
  not solved.
- :class:`CostBlending`: alpha interpolates the NMPC's *weights* and references, so the
  command is one NMPC solution and respects every constraint of the NMPC.
- :class:`HindsightAssist`: the belief-weighted twist toward every goal is added to the
  user's twist, and one NMPC tracks the sum.

The line of sight the NMPC keeps (alpha of thesis eq. 4.4, not the share) is to the
predicted goal (``NMPCExpert.occlusion_target``) wherever the robot has a share; the
user's side of a policy blend and cost blending at alpha = 1, which know no goal, keep
it to the hold pose, as teleoperation does.

In policy and cost blending, while ``alpha < 1`` the user's part is the user's twist
with the hold pose re-latched at the current pose every step: a pose held since the
last mode switch would pull against the robot's part and stall the arm short of the
goal.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jaco_env.kinematics import jacobian, rotation_errors
from jaco_env.users.joystick import JoystickConfig
from jaco_env.users.models import clip_norm
from policies.assist.intent import belief_margin
from policies.assist.sides import AutonomousPolicy, NMPCTeleopPolicy, solve_times
from policies.core.observation import ParsedObservation
from policies.core.references import ApproachConfig, HoldReference, approach_targets
from policies.nmpc_expert import ModeWeights, NMPCExpert

__all__ = [
    "TRACK_WEIGHTS",
    "TWIST_SCALE",
    "Arbitration",
    "ArbitrationContext",
    "ArbitrationStep",
    "BlendRule",
    "ConfidenceRamp",
    "CostBlending",
    "FixedAlpha",
    "HindsightAssist",
    "PredictThenAct",
    "interpolate_weights",
    "track_twist",
]

#: Full-scale user twist per axis ([m/s] x 3, [rad/s] x 3): normalises twists.
TWIST_SCALE = JoystickConfig().twist_scale()

#: NMPC weights that track a reference twist, linear and angular, tightly (the
#: thesis's position-mode velocity weight on both blocks, weak pose terms).
TRACK_WEIGHTS = ModeWeights.from_blocks(5e-4, 5e-4, 5e4, 5e4, 1e-8, 1e-6, 1e-6)


@dataclass(frozen=True)
class ArbitrationContext:
    """What a rule sees at one step (not a home request: homing bypasses the rules)."""

    obs: ParsedObservation
    """This step's parsed observation."""
    belief: np.ndarray
    """Belief over the candidate goals (n,) after this step's update."""
    goal_index: int
    """Index of the predicted (most likely) goal."""
    robot: AutonomousPolicy
    """The robot's side; its NMPC also solves cost blending and additive assistance."""
    user: NMPCTeleopPolicy | None
    """The user's side with its own NMPC, for rules with ``needs_user_nmpc``; else None."""
    hold: HoldReference
    """Goal-free hold pose of the robot's NMPC when it follows the user's twist."""

    @property
    def goal(self) -> np.ndarray:
        """Predicted goal pose (7,)."""
        return self.obs.goals[self.goal_index]


@dataclass(frozen=True)
class ArbitrationStep:
    """One step's command and record, as decided by a rule."""

    joint_velocities: np.ndarray
    """Command (6,), rad/s."""
    alpha: float
    """User's share in [0, 1]."""
    reference_twist: np.ndarray
    """Twist (6,) the command follows, [m/s; rad/s]: the user's for teleoperation, the
    blended or assisted one otherwise."""
    solve_time_s: float
    """NMPC time of the step, all solves, preparation + feedback (s)."""
    feedback_time_s: float
    """Feedback (QP) part of ``solve_time_s`` (s)."""
    solver_status: str
    """Status of the main NMPC solve (``NMPCRecord.status``)."""


def _nmpc_step(expert: NMPCExpert, u: np.ndarray, alpha: float, ref: np.ndarray):
    """The :class:`ArbitrationStep` of one solve of ``expert`` that gave ``u``."""
    solve_s, feedback_s = solve_times(expert)
    return ArbitrationStep(u, alpha, ref, solve_s, feedback_s, expert.last_record.status)


class Arbitration(ABC):
    """Base of the arbitration rules.

    Attributes:
        name: short name used in benchmark tables.
        needs_user_nmpc: the rule solves the user's side with its own NMPC
            (``ArbitrationContext.user``), as policy blending does.
    """

    name = "arbitration"
    needs_user_nmpc: ClassVar[bool] = False

    @abstractmethod
    def step(self, context: ArbitrationContext) -> ArbitrationStep:
        """This step's command and record."""

    def reset(self) -> None:  # noqa: B027  (an optional hook, not abstract)
        """Start an episode (stateless rules do nothing)."""


class BlendRule(Arbitration):
    """Policy blending ``u = (1 - alpha) u_robot + alpha u_user`` of the two sides'
    solutions, with alpha from the belief (:meth:`alpha`)."""

    needs_user_nmpc: ClassVar[bool] = True

    @abstractmethod
    def alpha(self, belief: np.ndarray) -> float:
        """User's share alpha in [0, 1] for the belief (n,)."""

    def step(self, context: ArbitrationContext) -> ArbitrationStep:
        obs, robot, user = context.obs, context.robot, context.user
        if user is None:
            raise ValueError(f"{self.name!r} blends with the user's NMPC; context.user is None")
        alpha = float(self.alpha(context.belief))
        # A side with zero share is not solved; its NMPC is reset so that it starts cold
        # when its share returns. alpha = 1 is then exactly the teleoperation baseline.
        zero = np.zeros(6)
        if alpha > 0.0:
            u_user = user.joint_velocities(obs, relatch=alpha < 1.0)
            status = user.last_status
        else:
            u_user = zero
            user.reset()
        if alpha < 1.0:
            u_robot = robot.joint_velocities(obs, context.goal)
            status = robot.last_status
        else:
            u_robot = zero
            robot.reset()
        u = (1.0 - alpha) * u_robot + alpha * u_user
        ref = (1.0 - alpha) * (jacobian(obs.qpos) @ u_robot) + alpha * obs.twist
        solve_s = user.last_solve_time_s + robot.last_solve_time_s
        feedback_s = user.last_feedback_time_s + robot.last_feedback_time_s
        return ArbitrationStep(u, alpha, ref, solve_s, feedback_s, status)


@dataclass(frozen=True)
class FixedAlpha(BlendRule):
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
class ConfidenceRamp(BlendRule):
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
class PredictThenAct(BlendRule):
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


@dataclass(frozen=True)
class CostBlending(Arbitration):
    """alpha interpolates the NMPC's cost between autonomous reaching toward the
    predicted goal (alpha = 0) and tracking the user's twist in the user's mode with
    the goal-free hold pose (alpha = 1): weights geometrically
    (:func:`interpolate_weights`), pose reference linearly (orientation by normalised
    lerp). The command is one NMPC solution, so it respects every constraint."""

    rule: BlendRule = ConfidenceRamp()
    """Rule that gives alpha from the belief."""
    name: str = "cost_blend"

    def alpha(self, belief: np.ndarray) -> float:
        """User's share alpha in [0, 1] for the belief (n,): the rule's."""
        return self.rule.alpha(belief)

    def step(self, context: ArbitrationContext) -> ArbitrationStep:
        obs, robot = context.obs, context.robot
        expert = robot.expert
        alpha = float(self.alpha(context.belief))
        user_mode = expert.config.joystick_modes[int(obs.mode) - 1]
        weights = interpolate_weights(
            expert.modes[robot.robot_mode], expert.modes[user_mode], alpha
        )
        if alpha < 1.0:
            context.hold.reset()  # no pull toward a stale pose while assisting
        hold = context.hold(obs.ee_pos, obs.ee_quat, obs.mode)
        target = _lerp_pose(robot.target(obs, context.goal), hold, alpha)
        # the robot's share keeps the predicted goal in view; alpha = 1 is teleoperation
        obj = expert.occlusion_target(context.goal) if alpha < 1.0 else None
        u = expert.solve(
            obs.qpos,
            target,
            obs.twist,
            weights=weights,
            occlusion_target_m=obj,
            obstacles=obs.obstacles,
            fingers=obs.finger_qpos,
            qvel=obs.qvel,
        )
        return _nmpc_step(expert, u, alpha, obs.twist)


#: :attr:`HindsightAssist.agreement` -> whether it applies to the (linear, angular) block.
AGREEMENT_BLOCKS = {"off": (False, False), "angular": (False, True), "both": (True, True)}
#: The linear and angular blocks of a twist.
_BLOCKS = (slice(0, 3), slice(3, 6))


def _clip_rows(v: np.ndarray, max_norm: float) -> np.ndarray:
    """:func:`jaco_env.users.models.clip_norm` applied to every row of ``v`` (n, d)."""
    return np.array([clip_norm(row, max_norm) for row in v]).reshape(v.shape)


@dataclass(frozen=True)
class HindsightAssist(Arbitration):
    """Hindsight-optimisation-style additive assistance (Javdani et al. 2015/2018, first
    order): the NMPC tracks ``u_h + gain * sum_g b(g) a_g`` where ``a_g`` is the
    saturated twist toward goal ``g``'s approach target, so the robot helps toward what
    the goals have in common before it knows which one. The recorded alpha is the
    user's share of the reference (:meth:`user_share`)."""

    gain: float = 1.0
    """Scale of the assistance twist (1 = full joystick speed toward the expectation)."""
    position_gain_per_s: float = 2.0
    """P-gain of each goal's linear assistance (1/s)."""
    orientation_gain_per_s: float = 2.0
    """P-gain of each goal's angular assistance (1/s)."""
    track_weights: ModeWeights = TRACK_WEIGHTS
    """NMPC weights: track the reference twist (linear and angular) tightly."""
    speed_scale: float = 2.0
    """With a sure belief the reference's speeds are clipped at this multiple of the
    stick's full-scale twist (:data:`TWIST_SCALE`; with none, at 1:
    :meth:`reference_scale`). 2 is the NMPC's EE limits (0.4 m/s, 0.8 rad/s): a user at
    full deflection and an assistance that agrees add up (capped at 1, the goal-directed
    user's effort fell by 47-50 % instead of 54-60 %, reaching seeds 1000-1049). Scaled
    by the belief margin: an unsure assistance hurries a noisy user less (0.98, not 0.96)."""
    agreement: str = "both"
    """Blocks (``"both"``, ``"angular"`` or ``"off"``) whose cap an agreement lifts as a
    sure belief would: the goals' :meth:`consensus` on the block's direction, or the
    cosine between the user's twist and the assistance (:meth:`block_scales`); each
    goal's twist of such a block is clipped at that cap, not at the stick's. Before the
    belief is sure, what the goals have in common (the turn of the hand toward the
    table, the move toward the objects) then goes at the arm's speed instead of the
    stick's, during the user's mode-switch pauses too: the goal-directed user, who
    turns the hand first, spent 2.7 s at the stick's 0.4 rad/s while its belief sat
    near uniform (reaching seed 1001). Reaching tuning seeds 1000-1049, goal-directed
    effort 2.59 s off -> 2.33 s both (teleop 5.88 s). The pick-up turns it off
    (:data:`policies.registry.HINDSIGHT_TASKS` says why)."""
    idle_hold_m: float = 0.05
    """While the stick is idle and the top goal is nearer than this (m), the
    assistance's linear part is zero: the last centimetres need the user's stick (a
    goal-switching user who changed its mind 3.5 cm from its old goal paused to switch
    modes while the assistance crept into the old goal, reaching seed 49; tuning seeds
    1000-1049: goal_switching and laggy+noisy wrong goal 1 of 50 -> 0, goal_directed
    unchanged, the laggy users' effort 2-9 % higher). 0: off (the pick-up)."""
    name: str = "hindsight"

    def __post_init__(self):
        for field_name in (
            "gain",
            "position_gain_per_s",
            "orientation_gain_per_s",
            "speed_scale",
            "idle_hold_m",
        ):
            v = getattr(self, field_name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{field_name} must be a finite number >= 0, got {v!r}")
        if self.agreement not in AGREEMENT_BLOCKS:
            raise ValueError(
                f"agreement must be one of {sorted(AGREEMENT_BLOCKS)}, got {self.agreement!r}"
            )

    def goal_twists(self, obs: ParsedObservation, approach: ApproachConfig) -> np.ndarray:
        """Each goal's P-twist (n, 6) toward its approach target, not clipped."""
        tgt = approach_targets(obs.ee_pos, obs.ee_quat, obs.goals, approach)
        v = self.position_gain_per_s * (tgt[:, :3] - obs.ee_pos)
        w = self.orientation_gain_per_s * rotation_errors(tgt[:, 3:7], obs.ee_quat)
        return np.concatenate([v, w], axis=1)

    def consensus(self, twists: np.ndarray, belief) -> tuple[float, float]:
        """How much the goals agree on each block's direction: ``|sum_g b_g t_g| /
        sum_g b_g |t_g|`` of the linear and the angular parts of ``twists`` (1: all
        parallel; 0 in a block outside ``agreement``)."""
        b = np.asarray(belief, dtype=float)
        out = []
        for block, agree in zip(_BLOCKS, AGREEMENT_BLOCKS[self.agreement], strict=True):
            rows = twists[:, block]
            total = float(b @ np.sqrt(np.einsum("ij,ij->i", rows, rows)))
            out.append(float(np.linalg.norm(b @ rows)) / total if agree and total > 0 else 0.0)
        return out[0], out[1]

    def assistance(self, obs: ParsedObservation, belief, approach: ApproachConfig):
        """Belief-weighted assistance twist (6,), [m/s; rad/s]: each goal's twist is
        clipped at the stick's full scale, in an ``agreement`` block at
        :meth:`reference_scale` of the goals' :meth:`consensus` times it; no linear part
        with an idle stick within ``idle_hold_m`` of the top goal."""
        return self._assist(obs, belief, approach)[0]

    def _assist(self, obs, belief, approach) -> tuple[np.ndarray, tuple[float, float]]:
        twists = self.goal_twists(obs, approach)
        consensus = self.consensus(twists, belief)
        b = np.asarray(belief, dtype=float)
        parts = []
        for block, agree, c, scale in zip(
            _BLOCKS, AGREEMENT_BLOCKS[self.agreement], consensus, TWIST_SCALE[[0, 3]], strict=True
        ):
            cap = self.reference_scale(belief, c) if agree else 1.0
            parts.append(b @ _clip_rows(twists[:, block], cap * scale))
        if self.idle_hold_m > 0 and not np.any(obs.twist):
            top = obs.goals[int(np.argmax(b))]
            if math.dist(top[:3], obs.ee_pos) < self.idle_hold_m:
                parts[0] = np.zeros(3)
        return self.gain * np.concatenate(parts), consensus

    def reference_scale(self, belief, agreement: float = 0.0) -> float:
        """The reference's speed cap, in multiples of :data:`TWIST_SCALE`: from 1 (the
        stick's full scale) with no lead of the top goal to ``speed_scale`` with a sure
        one, linear in the belief margin ``p1 - p2`` or in ``agreement`` (a cosine or a
        consensus) where that is larger."""
        margin = belief_margin(belief)
        return 1.0 + (self.speed_scale - 1.0) * min(max(margin, agreement, 0.0), 1.0)

    def block_scales(
        self, user_twist: np.ndarray, assist: np.ndarray, belief, consensus=(0.0, 0.0)
    ) -> tuple[float, float]:
        """The caps of the reference's linear and angular blocks (multiples of
        :data:`TWIST_SCALE`): :meth:`reference_scale` with, in an ``agreement`` block,
        the larger of the goals' ``consensus`` and the cosine between the block's user
        twist and assistance (0 where either is zero)."""
        caps = []
        for block, agree, c in zip(
            _BLOCKS, AGREEMENT_BLOCKS[self.agreement], consensus, strict=True
        ):
            cos = 0.0
            if agree:
                u, a = user_twist[block], assist[block]
                nu, na = math.hypot(*u), math.hypot(*a)
                if nu > 1e-12 and na > 1e-12:
                    cos = float(u @ a) / (nu * na)
            caps.append(self.reference_scale(belief, max(cos, c) if agree else 0.0))
        return caps[0], caps[1]

    @staticmethod
    def user_share(user_twist: np.ndarray, assist: np.ndarray) -> float:
        """alpha = ``|u_h| / (|u_h| + |assist|)`` of the twists normalised by
        :data:`TWIST_SCALE`; 1 when both are zero."""
        n_user = float(np.linalg.norm(user_twist / TWIST_SCALE))
        n_assist = float(np.linalg.norm(assist / TWIST_SCALE))
        return n_user / (n_user + n_assist) if n_user + n_assist > 0 else 1.0

    def reference(self, context: ArbitrationContext) -> tuple[np.ndarray, np.ndarray]:
        """The NMPC's reference (6,): user twist + :meth:`assistance`, block-clipped; and
        the assistance (6,)."""
        obs = context.obs
        assist, consensus = self._assist(obs, context.belief, context.robot.approach)
        ref = obs.twist + assist
        linear, angular = self.block_scales(obs.twist, assist, context.belief, consensus)
        ref[:3] = clip_norm(ref[:3], linear * TWIST_SCALE[0])
        ref[3:] = clip_norm(ref[3:], angular * TWIST_SCALE[3])
        return ref, assist

    def step(self, context: ArbitrationContext) -> ArbitrationStep:
        ref, assist = self.reference(context)
        alpha = self.user_share(context.obs.twist, assist)
        return track_twist(context, ref, self.track_weights, alpha)


def track_twist(
    context: ArbitrationContext, ref: np.ndarray, weights: ModeWeights, alpha: float
) -> ArbitrationStep:
    """One solve of the robot's NMPC tracking the twist ``ref`` (6,) from the hold pose,
    with the line of sight to the predicted goal; ``alpha``: the user's share recorded."""
    obs, expert = context.obs, context.robot.expert
    u = expert.solve(
        obs.qpos,
        context.hold(obs.ee_pos, obs.ee_quat, obs.mode),
        ref,
        weights=weights,
        occlusion_target_m=expert.occlusion_target(context.goal),
        obstacles=obs.obstacles,
        fingers=obs.finger_qpos,
        qvel=obs.qvel,
    )
    return _nmpc_step(expert, u, alpha, ref)
