"""The policies by name: a registry of factories, used by the benchmarks and by a
person's session (``python -m policies.teleop --assist NAME``).

Each entry of :data:`POLICIES` says how to build the policy for an env's control period
and whether the env must reveal the user's true goal to it; :func:`learned_spec` makes
the entry of a learned checkpoint. A new policy is one more entry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

from jaco_env.robot import STATE_LAYOUT
from policies import blending as bl
from policies.assist.handover import StallHandover
from policies.assist.sides import ThesisTeleopPolicy
from policies.core.observation import finite_entry
from policies.nmpc import nmpc_expert
from policies.nmpc_expert import NMPCExpert
from policies.safety import SafetyFilter

#: Table names of the generic file stems training scripts write; such a checkpoint is
#: named after its run directory instead.
GENERIC_STEMS = ("model", "policy", "best_model")
#: EE position and quaternion in the robot state: ``JacoReach-v0``'s achieved goal.
EE_POSE = slice(STATE_LAYOUT["ee_pos"].start, STATE_LAYOUT["ee_quat"].stop)


@dataclass(frozen=True)
class PolicySpec:
    """How to build one policy."""

    description: str
    """One line for the report and ``summary.json``."""
    build: Callable[[float], Any]
    """Control period (s) -> a fresh policy with the SB3 ``predict`` signature."""
    oracle: bool = False
    """The policy acts on the user's true goal, so the env reveals it."""
    arbitration: bool = False
    """An assisted policy: a candidate for the best arbitration of a user; its builder
    takes the env's task (``build(control_dt_s, task=name)``)."""
    takes_task: bool = False
    """Its builder takes the env's task too (an NMPC baseline, whose NMPC covers the
    whole arm in :data:`policies.nmpc.WHOLE_ARM_TASKS`)."""

    def make(self, control_dt_s: float, task: str = "reach") -> Any:
        """A fresh policy for an env with control period ``control_dt_s`` and task
        ``task`` (``env.unwrapped.task.name``): an assisted policy gets the task's
        assistance (:data:`policies.assist.tasks.TASK_ASSISTS`)."""
        if self.arbitration or self.takes_task:
            return self.build(control_dt_s, task=task)
        return self.build(control_dt_s)


def _filtered_build(build: Callable[..., Any], control_dt_s: float, **task) -> SafetyFilter:
    return SafetyFilter(build(control_dt_s, **task), control_dt_s=control_dt_s)


def filtered_spec(spec: PolicySpec) -> PolicySpec:
    """``spec``'s policy behind the predictive safety filter (``policies.safety``)."""
    return replace(
        spec,
        description=f"{spec.description}, behind the safety filter",
        build=partial(_filtered_build, spec.build),
    )


def _autonomous(control_dt_s: float, task: str = "reach") -> bl.AutonomousPolicy:
    return bl.AutonomousPolicy(nmpc_expert(control_dt_s, task))


def _teleop(control_dt_s: float, task: str = "reach") -> bl.NMPCTeleopPolicy:
    return bl.NMPCTeleopPolicy(nmpc_expert(control_dt_s, task))


def _thesis_teleop(control_dt_s: float, task: str = "reach") -> ThesisTeleopPolicy:
    return ThesisTeleopPolicy(nmpc_expert(control_dt_s, task))


def _assisted(
    arbitration: Callable[..., Any],
    control_dt_s: float,
    rationality_per_s: float | None = None,
    task: str = "reach",
    task_options: dict[str, dict[str, Any]] | None = None,
) -> bl.SharedAutonomyPolicy:
    """Shared autonomy with a fresh ``arbitration(**task_options.get(task, {}))`` and the
    assistance of ``task``; ``rationality_per_s`` overrides the goal predictor's beta
    (1/s)."""
    options = (task_options or {}).get(task, {})
    expert, rule, predictor = nmpc_expert(control_dt_s, task), arbitration(**options), None
    if rationality_per_s is not None:
        predictor = bl.GoalPredictor(bl.PredictorConfig(rationality_per_s=rationality_per_s))
    return bl.SharedAutonomyPolicy(expert, rule, predictor, dt_s=control_dt_s, task=task)


#: Task-specific settings of the hindsight rule. The pick-up keeps the cap on the
#: belief alone (``agreement="off"``, the rule before): the faster approach knocks more
#: objects over (pick-up tuning seeds 81000-81029, 8 users: 7 of 240 episodes with
#: agreement against 3 of 240 without, the target being 2 %), though it cuts the
#: goal-directed user's effort by a further 24 %. (Before the goal-switching user stopped
#: changing its mind about an object in the air, agreement also raised that user's wrong
#: lifts, 3 -> 4-6 of 60 on 81000-81059.) Its effort target holds without it (51-59 %
#: lower, seeds 140000- and 142000-). Nor the idle hold: the user closes the hand in
#: mode 3 with no twist. Nor the stall handover (``policies.assist.handover``): the
#: pick-up's one traced stall (seed 142035, goal-directed user, the hand beside its
#: object) stalls the robot's reach as well, 15 cm from the grasp, so it would only take
#: the stick from the user.
HINDSIGHT_TASKS: dict[str, dict[str, Any]] = {
    "pickup": {"agreement": "off", "idle_hold_m": 0.0, "stall_handover": False}
}


def _hindsight(stall_handover: bool = True, **options) -> bl.Arbitration:
    """The hindsight rule with ``options``, behind :class:`StallHandover` unless
    ``stall_handover`` is False (the pick-up, whose grasp assistance takes the arm near
    the object anyway)."""
    rule = bl.HindsightAssist(**options)
    return StallHandover(rule) if stall_handover else rule


#: The built-in policies by name. Betas other than the predictor's default were tuned
#: on held-out seeds 1000-1024, never on the benchmark's seeds.
POLICIES: dict[str, PolicySpec] = {
    "autonomous": PolicySpec(
        "NMPC reaches the user's true goal (oracle), pre-grasp funnel",
        _autonomous,
        oracle=True,
        takes_task=True,
    ),
    "teleop": PolicySpec(
        "NMPC tracks the user's twist in the user's mode (no assistance)", _teleop, takes_task=True
    ),
    "thesis_teleop": PolicySpec(
        "thesis scheme (sec. 5.2): NMPC tracks the user's twist; in mode 1 it turns the "
        "hand toward the revealed goal's grasp orientation (no assistance)",
        _thesis_teleop,
        oracle=True,
        takes_task=True,
    ),
    "fixed": PolicySpec(
        "policy blending, constant alpha = 0.5 toward the predicted goal",
        partial(_assisted, partial(bl.FixedAlpha, 0.5)),
        arbitration=True,
    ),
    "ramp": PolicySpec(
        "policy blending, Gopinath & Argall confidence ramp (defaults)",
        partial(_assisted, bl.ConfidenceRamp),
        arbitration=True,
    ),
    "predict_then_act": PolicySpec(
        "teleoperation until p1 - p2 > 0.4, then autonomous",
        partial(_assisted, bl.PredictThenAct),
        arbitration=True,
    ),
    "hindsight": PolicySpec(
        "HOP-style additive assistance: user twist + belief-weighted twist; a stalled "
        "reach with a clear intent is handed to the robot",
        partial(_assisted, _hindsight, rationality_per_s=8.0, task_options=HINDSIGHT_TASKS),
        arbitration=True,
    ),
    "cost_blend": PolicySpec(
        "alpha (confidence ramp) interpolates the NMPC weights",
        partial(_assisted, bl.CostBlending),
        arbitration=True,
    ),
}


def nmpc_experts(policy) -> list[NMPCExpert]:
    """The NMPCs a policy drives (the robot's and, for policy blending, the user's side;
    behind the safety filter, the filter's and the wrapped policy's)."""
    if isinstance(policy, SafetyFilter):
        inner = [] if policy.policy is None else nmpc_experts(policy.policy)
        return [policy.expert, *inner]
    user_side = getattr(policy, "user", None)
    found = [getattr(policy, "expert", None), getattr(user_side, "expert", None)]
    return [e for e in found if isinstance(e, NMPCExpert)]


class LearnedAdapter:
    """A learned policy on the benchmark's env: one trained on ``JacoReach-v0`` gets
    the oracle goal (``reveal_goal``) as ``desired_goal`` and the EE pose as
    ``achieved_goal``; others get the observation unchanged."""

    def __init__(self, policy):
        self.policy = policy
        meta = getattr(policy, "meta", {}) or {}
        self.oracle = meta.get("env_id") == "JacoReach-v0"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 ``predict`` of the wrapped policy on the adapted observation."""
        if self.oracle:
            robot = finite_entry(observation, "observation")
            observation = {
                "observation": robot,
                "achieved_goal": robot[EE_POSE],
                "desired_goal": observation["desired_goal"],
            }
        return self.policy.predict(observation, state, episode_start, deterministic)


def _load_learned(
    path: str, control_dt_s: float | None = None, task: str = "reach", trusted: bool = False
) -> LearnedAdapter | bl.SharedAutonomyPolicy:
    """The checkpoint at ``path`` (its control period and task are its own;
    ``control_dt_s`` and ``task`` are the factory's arguments, unused); ``trusted``:
    :func:`policies.learning.learned.load_policy`'s. A learned assistance that loads as
    shared autonomy (:mod:`policies.learning.assist_net`) is returned as it is: it acts
    on the env's observation, and its NMPC, belief and history stay visible."""
    from policies.learning.learned import load_policy

    policy = load_policy(path, trusted=trusted)
    if isinstance(policy, bl.SharedAutonomyPolicy):
        return policy
    return LearnedAdapter(policy)


def learned_name(path: str) -> str:
    """Table name of a learned policy: ``learned:`` + the file stem, or the run
    directory for the stems in :data:`GENERIC_STEMS` (``runs/<run>/model.zip``)."""
    p = Path(path)
    stem = p.stem
    if stem in GENERIC_STEMS and p.parent.name:
        stem = p.parent.name
    return "learned:" + stem


def learned_spec(path: str, trusted: bool = False) -> PolicySpec:
    """The entry of a learned checkpoint (SB3 .zip, DAgger .pt or a shipped name); loads
    it once to read which env it was trained on. A hidden-goal policy competes for the
    best arbitration; one trained on ``JacoReach-v0`` is an oracle."""
    oracle = getattr(_load_learned(path, trusted=trusted), "oracle", False)
    kind = "oracle goal, trained on JacoReach-v0" if oracle else "hidden goal"
    return PolicySpec(
        f"learned policy {path} ({kind})",
        partial(_load_learned, str(path), trusted=trusted),
        oracle=oracle,
        arbitration=not oracle,
    )


def shipped_learned() -> tuple[str, ...]:
    """Names of the checkpoints shipped with the package that are present."""
    from policies.learning.learned import SHIPPED_CHECKPOINTS, shipped_checkpoint

    return tuple(n for n in SHIPPED_CHECKPOINTS if shipped_checkpoint(n).exists())
