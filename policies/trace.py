"""The trace of one episode of a policy with a joystick user, and its metrics.

An :class:`EpisodeTrace` holds what one episode produced, step by step (the schema
the benchmarks and a person's recorder share: :data:`STATE_ROWS`, :data:`VIOLATIONS`);
the functions here turn it into numbers (``episode_metrics``). Every metric is a pure
function of the trace so it can be unit-tested on a hand-made trajectory.

Conventions: step ``k`` holds the observation the policy saw, the action it sent and
the user's command in that observation; ``ee_pos`` has one more row than the actions
(the final state). Times in s, lengths in m, angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaco_env.kinematics import jacobian, joint_positions, quat_angle
from jaco_env.users.joystick import JoystickConfig

#: Robot state rows of a trace, one per observation including the final one.
STATE_ROWS = ("ee_pos", "ee_quat", "ee_twist", "qvel")
#: Safety flags of ``info``, in the order of ``EpisodeTrace.violations``.
VIOLATIONS = ("violation_ground", "violation_joint_limits", "violation_speed")
#: Bins of normalised time for the intent-prediction accuracy curve.
INTENT_BINS = 10
#: Full-scale user twist per axis ([m/s] x 3, [rad/s] x 3) of the default joystick:
#: normalises the agreement of the assistant with the user.
TWIST_SCALE = JoystickConfig().twist_scale()
#: Radius of the line-of-sight cone at the target (m), as in the thesis occlusion
#: constraint (eq. 4.4).
OCCLUSION_RADIUS_M = 0.03
#: DH frames that must stay out of the line of sight (3 = elbow, 5 = wrist).
OCCLUSION_FRAMES = (3, 5)


@dataclass
class EpisodeTrace:
    """Arrays of one episode; ``T`` control steps, ``n`` candidate goals."""

    dt_s: float
    """Control period (s)."""
    qpos: np.ndarray
    """Joint angles seen at each step (T, 6), rad."""
    ee_pos: np.ndarray
    """EE positions (T + 1, 3), m: each step's observation plus the final one."""
    ee_quat: np.ndarray
    """EE orientations (T + 1, 4), w first."""
    ee_twist: np.ndarray
    """Measured EE twists (T + 1, 6), [m/s; rad/s]."""
    qvel: np.ndarray
    """Joint velocities (T + 1, 6), rad/s."""
    action: np.ndarray
    """Actions sent (T, 7): joint velocities rad/s + finger velocity."""
    user_twist: np.ndarray
    """User twist in each observation (T, 6), [m/s; rad/s]."""
    user_axes: np.ndarray
    """Raw stick deflection in each observation (T, 3)."""
    user_mode: np.ndarray
    """Joystick mode in each observation (T,), 1-3."""
    user_switching: np.ndarray
    """The user spent the step on a mode switch (T,), bool."""
    goals: np.ndarray
    """Candidate grasp poses (n, 7)."""
    true_goal: np.ndarray
    """Index of the user's goal at each step (T,)."""
    violations: np.ndarray
    """Safety flags after each step (T, 3): ground, joint limits, EE speed."""
    camera_pos: np.ndarray
    """Camera position (3,), m: apex of the line of sight to the target."""
    success: bool
    """The user's goal was reached."""
    wrong_goal: bool
    """Another candidate was reached."""
    final_true_goal: int
    """Index of the user's goal at the end."""
    predicted_goal: np.ndarray | None = None
    """Predicted goal index at each step (T,), or None without intent inference."""
    belief: np.ndarray | None = None
    """Belief at each step (T, n), or None."""
    alpha: np.ndarray | None = None
    """User's share at each step (T,), or None."""
    reference_twist: np.ndarray | None = None
    """Reference twist the controller followed (T, 6), or None (then the user's)."""
    solve_time_s: np.ndarray | None = None
    """NMPC time per step (T,), s: RTI preparation + feedback of every solve of the
    step, or None (no NMPC)."""
    feedback_time_s: np.ndarray | None = None
    """NMPC feedback (QP) time per step (T,), s, every solve of the step, or None."""
    policy_time_s: np.ndarray | None = None
    """Wall time of the policy's ``predict`` per step (T,), s (parsing, intent, the
    arbitration and every solve), or None."""
    other_object_touched: np.ndarray | None = None
    """Whether the arm touched a placed object other than the user's goal after each
    step (T,) (``info["objects_touched"]``; in the mocap scenes, where a real object
    would have been pushed), or None (not recorded)."""
    filter_intervened: np.ndarray | None = None
    """Whether the predictive safety filter changed the step's action (T,), or None
    (no filter)."""

    @property
    def steps(self) -> int:
        """Number of control steps T."""
        return len(self.action)


def path_length_m(ee_pos: np.ndarray) -> float:
    """Length of the EE polyline (m)."""
    return float(np.sum(np.linalg.norm(np.diff(ee_pos, axis=0), axis=1)))


def path_efficiency(ee_pos: np.ndarray, goal_pos: np.ndarray) -> float:
    """Straight-line distance from the start to ``goal_pos`` over the path length
    (1 = straight; NaN for a path of zero length)."""
    length = path_length_m(ee_pos)
    if length <= 0.0:
        return float("nan")
    return float(min(np.linalg.norm(goal_pos - ee_pos[0]) / length, 1.0))


def rms_jerk_mps3(ee_pos: np.ndarray, dt_s: float) -> float:
    """Root-mean-square EE jerk (m/s^3) from third finite differences of the position
    (NaN for fewer than four samples)."""
    if len(ee_pos) < 4:
        return float("nan")
    jerk = np.diff(ee_pos, n=3, axis=0) / dt_s**3
    return float(np.sqrt(np.mean(np.sum(jerk**2, axis=1))))


def line_of_sight_blocked(
    camera_pos: np.ndarray, target_pos: np.ndarray, points: np.ndarray, radius_m: float
) -> bool:
    """Whether any point lies inside the cone of the thesis occlusion constraint
    (eq. 4.4) in front of the target: with ``a = target - camera`` and ``b = point -
    camera``, blocked if ``a^T (I - b b^T / b^T b) a < r^2`` and ``0 < a.b < |a|^2``."""
    a = np.asarray(target_pos, dtype=float) - camera_pos
    aa = float(a @ a)
    for p in np.atleast_2d(points):
        b = np.asarray(p, dtype=float) - camera_pos
        ab, bb = float(a @ b), float(b @ b)
        if bb <= 0.0:
            continue
        if 0.0 < ab < aa and aa - ab * ab / bb < radius_m**2:
            return True
    return False


def occlusion_share(
    qpos: np.ndarray,
    camera_pos: np.ndarray,
    target_pos: np.ndarray,
    radius_m: float = OCCLUSION_RADIUS_M,
    frames: tuple[int, ...] = OCCLUSION_FRAMES,
) -> float:
    """Share of steps (0-1) in which the DH frames ``frames`` block the camera's line
    of sight to the target (NaN for no step)."""
    if len(qpos) == 0:
        return float("nan")
    blocked = 0
    for q in qpos:
        joints = joint_positions(q)
        pts = np.array([joints[i - 1] for i in frames])
        blocked += line_of_sight_blocked(camera_pos, target_pos, pts, radius_m)
    return blocked / len(qpos)


def mode_switches(user_mode: np.ndarray) -> int:
    """Number of changes of joystick mode."""
    m = np.asarray(user_mode)
    return int(np.count_nonzero(m[1:] != m[:-1])) if len(m) > 1 else 0


def agreement(qpos: np.ndarray, action: np.ndarray, user_twist: np.ndarray) -> tuple[float, float]:
    """Agreement of the assistant with the user on the steps the user commands motion.

    The action's EE twist ``a = J(q) theta_dot`` and the user's ``a_h`` are normalised
    per axis by the joystick's full scale.

    Returns:
        ``(mean |a - a_h|, mean cosine(a, a_h))``; NaN when the user never moves.
    """
    dists, cosines = [], []
    for q, u, uh in zip(qpos, action, user_twist, strict=True):
        if not np.any(uh):
            continue
        a = (jacobian(q) @ np.asarray(u[:6], dtype=float)) / TWIST_SCALE
        ah = uh / TWIST_SCALE
        dists.append(float(np.linalg.norm(a - ah)))
        na = float(np.linalg.norm(a))
        cosines.append(float(a @ ah / (na * np.linalg.norm(ah))) if na > 1e-12 else 0.0)
    if not dists:
        return float("nan"), float("nan")
    return float(np.mean(dists)), float(np.mean(cosines))


def intent_accuracy_curve(
    predicted: np.ndarray, true_goal: np.ndarray, bins: int = INTENT_BINS
) -> np.ndarray:
    """Share of steps with the right predicted goal in each of ``bins`` equal bins of
    normalised time t / T (NaN for an empty bin)."""
    predicted, true_goal = np.asarray(predicted), np.asarray(true_goal)
    n = len(predicted)
    out = np.full(bins, np.nan)
    if n == 0:
        return out
    idx = np.minimum((np.arange(n) * bins) // n, bins - 1)
    hit = predicted == true_goal
    for b in range(bins):
        sel = idx == b
        if sel.any():
            out[b] = float(hit[sel].mean())
    return out


def episode_metrics(
    trace: EpisodeTrace, occlusion_radius_m: float = OCCLUSION_RADIUS_M
) -> dict[str, float]:
    """Every per-episode metric of a trace (flat dict of floats; NaN = not defined)."""
    dt = trace.dt_s
    T = trace.steps
    goal = trace.goals[trace.final_true_goal]
    final_pos = trace.ee_pos[-1]
    timeout = not (trace.success or trace.wrong_goal)
    nan = float("nan")
    axes_norm = np.linalg.norm(trace.user_axes, axis=1) if T else np.zeros(0)
    dist, cosine = agreement(trace.qpos, trace.action, trace.user_twist)
    m: dict[str, float] = {
        "success": float(trace.success),
        "wrong_goal": float(trace.wrong_goal),
        "timeout": float(timeout),
        "episode_time_s": T * dt,
        "time_to_goal_s": T * dt if trace.success else nan,
        "final_pos_error_m": float(np.linalg.norm(final_pos - goal[:3])),
        "final_ori_error_rad": float(quat_angle(trace.ee_quat[-1], goal[3:7])),
        "path_length_m": path_length_m(trace.ee_pos),
        "path_efficiency": path_efficiency(trace.ee_pos, goal[:3]),
        "jerk_rms_mps3": rms_jerk_mps3(trace.ee_pos, dt),
        "violation_steps": float(np.count_nonzero(np.any(trace.violations, axis=1))),
        "violation_ground_steps": float(np.count_nonzero(trace.violations[:, 0])) if T else 0.0,
        "violation_joint_steps": float(np.count_nonzero(trace.violations[:, 1])) if T else 0.0,
        "violation_speed_steps": float(np.count_nonzero(trace.violations[:, 2])) if T else 0.0,
        "occlusion_share": occlusion_share(
            trace.qpos, trace.camera_pos, goal[:3], occlusion_radius_m
        ),
        "user_effort_s": float(axes_norm.sum() * dt),
        "user_idle_time_s": float(np.count_nonzero(axes_norm == 0.0) * dt),
        "mode_switches": float(mode_switches(trace.user_mode)),
        "switch_time_s": float(np.count_nonzero(trace.user_switching) * dt),
        "agreement_distance": dist,
        "agreement_cosine": cosine,
    }
    if trace.predicted_goal is not None and T:
        curve = intent_accuracy_curve(trace.predicted_goal, trace.true_goal)
        m["intent_accuracy"] = float(np.mean(trace.predicted_goal == trace.true_goal))
        for b, v in enumerate(curve):
            m[f"intent_acc_{b}"] = float(v)
    else:
        m["intent_accuracy"] = nan
        for b in range(INTENT_BINS):
            m[f"intent_acc_{b}"] = nan
    touched, filtered = trace.other_object_touched, trace.filter_intervened
    m["touched_other_object"] = float(np.any(touched)) if touched is not None else nan
    m["filter_intervention_share"] = float(np.mean(filtered)) if filtered is not None and T else nan
    m["alpha_mean"] = float(np.nanmean(trace.alpha)) if trace.alpha is not None and T else nan
    if trace.solve_time_s is not None and T:
        m["solver_time_mean_ms"] = float(np.mean(trace.solve_time_s) * 1e3)
        m["solver_time_max_ms"] = float(np.max(trace.solve_time_s) * 1e3)
    else:
        m["solver_time_mean_ms"] = m["solver_time_max_ms"] = nan
    timed = (("feedback_time", trace.feedback_time_s), ("policy_time", trace.policy_time_s))
    for key, arr in timed:
        ok = arr is not None and T
        m[f"{key}_mean_ms"] = float(np.mean(arr) * 1e3) if ok else nan
        m[f"{key}_max_ms"] = float(np.max(arr) * 1e3) if ok else nan
    return m
