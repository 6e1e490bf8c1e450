"""One episode of the reaching benchmark: a policy in an env, recorded as a trace.

A :class:`Job` names everything an episode needs (the policy's entry, ``gym.make``'s id
and keyword arguments, the seed), so any worker can run it; each worker process builds
a policy and an env once and reuses them (the seed resets both).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.robot import STATE_LAYOUT
from jaco_env.users.joystick import COMMAND_LAYOUT
from policies.blending import SharedAutonomyPolicy
from policies.registry import PolicySpec, nmpc_experts
from policies.safety import SafetyFilter
from policies.trace import STATE_ROWS, VIOLATIONS, EpisodeTrace, episode_metrics


@dataclass(frozen=True)
class Job:
    """One episode to run."""

    policy: str
    """Table name of the policy."""
    spec: PolicySpec
    """How to build the policy."""
    seed: int
    """Seed of ``env.reset`` (scene, goal and user)."""
    env_id: str
    """Environment id for ``gym.make``."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gym.make`` (user, reveal_goal, max_episode_steps, ...)."""
    keep_trace: bool = False
    """Return the trace (for the figures), not only the metrics."""

    @property
    def user(self) -> str:
        """Name of the user model (``env_kwargs["user"]``)."""
        return self.env_kwargs["user"]


@dataclass(frozen=True)
class Result:
    """What a job gives back."""

    job: Job
    """The job that ran."""
    metrics: dict[str, float]
    """``episode_metrics`` of the trace."""
    trace: EpisodeTrace | None
    """The trace when the job asked for it."""


#: This process's envs and policies, built on first use.
_ENVS: dict[str, gym.Env] = {}
_POLICIES: dict[tuple[str, float], Any] = {}


def cached_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)``, built once per process."""
    key = repr((env_id, sorted(env_kwargs.items())))
    if key not in _ENVS:
        _ENVS[key] = gym.make(env_id, **env_kwargs)
    return _ENVS[key]


def cached_policy(name: str, spec: PolicySpec, control_dt_s: float):
    """``spec.make(control_dt_s)`` (the reach task), built once per process and control
    period."""
    key = (name, control_dt_s)
    if key not in _POLICIES:
        _POLICIES[key] = spec.make(control_dt_s)
    return _POLICIES[key]


def run_job(job: Job) -> Result:
    """Run one episode in this process's env and policy."""
    env = cached_env(job.env_id, job.env_kwargs)
    policy = cached_policy(job.policy, job.spec, env.unwrapped.control_dt)
    for expert in nmpc_experts(policy):  # calibrated when the goals are perceived
        expert.set_camera_position(env.unwrapped.camera_position_m)
    trace = run_episode(policy, env, job.seed)
    return Result(job, episode_metrics(trace), trace if job.keep_trace else None)


def _step_times(policy) -> tuple[float | None, float | None]:
    """NMPC time and its feedback part of the last ``predict`` (None without an NMPC)."""
    if isinstance(policy, SharedAutonomyPolicy):
        return policy.history[-1].solve_time_s, policy.history[-1].feedback_time_s
    return getattr(policy, "last_solve_time_s", None), getattr(policy, "last_feedback_time_s", None)


def _times(values: list) -> np.ndarray | None:
    """Per-step times as an array, or None for a policy without an NMPC."""
    return None if not values or values[0] is None else np.array(values, dtype=float)


def run_episode(policy, env: gym.Env, seed: int) -> EpisodeTrace:
    """Reset ``env`` with ``seed`` and let ``policy`` act until the episode ends."""
    base = env.unwrapped
    n_action = env.action_space.shape[0]
    obs, info = env.reset(seed=seed)
    robot: dict[str, list] = {k: [] for k in (*STATE_ROWS, "qpos")}
    rows: dict[str, list] = {k: [] for k in ("twist", "axes", "mode", "switch", "action")}
    rows.update({k: [] for k in ("goal", "t_solve", "t_fb", "t_policy", "viol", "touch")})
    filtered = isinstance(policy, SafetyFilter)
    rows["filtered"] = []
    start, switch_prev = True, info["user_switch_time_s"]
    while True:
        state, cmd = obs["observation"], obs["user_command"]
        t0 = time.perf_counter()
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        rows["t_policy"].append(time.perf_counter() - t0)
        start = False
        t_solve, t_fb = _step_times(policy)
        for k in (*STATE_ROWS, "qpos"):
            robot[k].append(state[STATE_LAYOUT[k]].copy())
        rows["twist"].append(cmd[COMMAND_LAYOUT["twist"]].copy())
        rows["axes"].append(cmd[COMMAND_LAYOUT["axes"]].copy())
        rows["mode"].append(int(np.argmax(cmd[COMMAND_LAYOUT["mode_one_hot"]])) + 1)
        rows["action"].append(np.asarray(action, dtype=float).reshape(-1)[:n_action])
        rows["goal"].append(info["true_goal_index"])
        rows["t_solve"].append(t_solve)
        rows["t_fb"].append(t_fb)
        obs, _, terminated, truncated, info = env.step(action)
        rows["switch"].append(info["user_switch_time_s"] > switch_prev + 1e-12)
        switch_prev = info["user_switch_time_s"]
        rows["viol"].append(tuple(info[k] for k in VIOLATIONS))
        goal = base.objects[info["true_goal_index"]]
        rows["touch"].append(any(name != goal for name in info["objects_touched"]))
        if filtered:
            rows["filtered"].append(any(r.intervened for r in policy.records))
        if terminated or truncated:
            break
    for k in STATE_ROWS:
        robot[k].append(obs["observation"][STATE_LAYOUT[k]].copy())
    history = policy.history if isinstance(policy, SharedAutonomyPolicy) else None
    return EpisodeTrace(
        dt_s=base.control_dt,
        **{k: np.array(v) for k, v in robot.items()},
        action=np.array(rows["action"]),
        user_twist=np.array(rows["twist"]),
        user_axes=np.array(rows["axes"]),
        user_mode=np.array(rows["mode"]),
        user_switching=np.array(rows["switch"], dtype=bool),
        goals=np.array(base.candidate_goals, dtype=float),  # the true grasps
        true_goal=np.array(rows["goal"]),
        violations=np.array(rows["viol"], dtype=bool).reshape(-1, len(VIOLATIONS)),
        camera_pos=base.robot.camera_pose()[0],
        success=bool(info["is_success"]),
        wrong_goal=bool(info["is_wrong_goal"]),
        final_true_goal=int(info["true_goal_index"]),
        predicted_goal=None if history is None else np.array([h.predicted_goal for h in history]),
        belief=None if history is None else np.array([h.belief for h in history]),
        alpha=None if history is None else np.array([h.alpha for h in history]),
        reference_twist=(
            np.array(rows["twist"])
            if history is None
            else np.array([h.reference_twist for h in history])
        ),
        solve_time_s=_times(rows["t_solve"]),
        feedback_time_s=_times(rows["t_fb"]),
        policy_time_s=np.array(rows["t_policy"], dtype=float),
        other_object_touched=np.array(rows["touch"], dtype=bool),
        filter_intervened=np.array(rows["filtered"], dtype=bool) if filtered else None,
    )
