"""The scene and the two experiments of the thesis's chapter 5, recorded as traces.

The scene (section 5.1, figure 5-1): the arm at the Kinova home pose without noise, one
bottle on the table in front of it and in the camera's view, its side grasp the goal.
:func:`autonomous_reach` is experiment 5.1 (``NMPCExpert.predict`` on the goal);
:func:`teleoperated_reach` is experiment 5.2 (:class:`ThesisUser`, a scripted joystick
user in mode 1, drives :class:`policies.assist.sides.ThesisTeleopPolicy`). :func:`reach_figures`
turns a trace into the numbers the thesis reports about it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gymnasium as gym
import mujoco
import numpy as np

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.kinematics import quat_angle, quat_z_axis, rotation_error
from jaco_env.robot import STATE_LAYOUT
from jaco_env.users.core import clip_norm
from jaco_env.users.joystick import COMMAND_DIM, COMMAND_LAYOUT
from policies.assist.sides import ThesisTeleopPolicy
from policies.nmpc import NMPCConfig, NMPCExpert
from policies.trace import VIOLATIONS, EpisodeTrace

#: Where the bottle stands (x, y), m: its place in ``scene.xml``, in front of the arm
#: and in the camera's view (the thesis gives no coordinates).
BOTTLE_XY_M = (0.30, -0.45)
#: Joint speed below which a joint counts as settled (rad/s).
SETTLED_RADPS = 0.01
_STATE_KEYS = ("ee_pos", "ee_quat", "ee_twist", "qvel")


@dataclass(frozen=True)
class Scene:
    """What changes the thesis scene (each a one-respect variant of it)."""

    bottle_xy_m: tuple[float, float] = BOTTLE_XY_M
    """Bottle position on the table (m)."""
    bottle_collides: bool = True
    """The bottle is a rigid obstacle (False: it is hidden once the goal is computed)."""
    joint_friction: bool = True
    """Keep the arm joints' Coulomb friction of the MJCF (False: none)."""


def make_scene(control_dt_s: float, duration_s: float, scene: Scene = Scene()):
    """``JacoReach-v0`` at home with one bottle placed as ``scene`` says.

    Returns:
        ``(env, observation, goal)``: the env (its ``goal`` set to the bottle's grasp),
        the first observation (``desired_goal`` = the grasp) and the grasp pose (7,).
    """
    steps = math.ceil(duration_s / control_dt_s)
    env = gym.make(
        "JacoReach-v0",
        n_objects=1,
        home_noise_rad=0.0,
        control_dt=control_dt_s,
        max_episode_steps=steps + 1,
    )
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    model, data = base.model, base.data
    rows = [int(model.body_mocapid[b]) for b in range(model.nbody) if model.body_mocapid[b] >= 0]
    bottle = int(model.body("bottle").mocapid[0])
    hidden = next(data.mocap_pos[r].copy() for r in rows if data.mocap_pos[r][2] < 0.0)
    for r in rows:
        data.mocap_pos[r] = hidden
    height = float(model.geom("bottle").size[1])
    data.mocap_pos[bottle] = (*scene.bottle_xy_m, height)
    data.mocap_quat[bottle] = (1.0, 0.0, 0.0, 0.0)
    mujoco.mj_forward(model, data)
    goal = base.grasp_pose("bottle")
    base.goal = goal
    if not scene.bottle_collides:
        data.mocap_pos[bottle] = hidden
        mujoco.mj_forward(model, data)
    if not scene.joint_friction:
        model.dof_frictionloss[base.robot.dof_adr] = 0.0
    return env, {"observation": obs["observation"], "desired_goal": goal.copy()}, goal


@dataclass
class ThesisUser:
    """Scripted joystick user of the teleoperated reach (section 5.2).

    In mode 1 it first pushes at full speed down toward the table under the pre-grasp
    point (the thesis's intentional push at the ground constraint, the "notch" of
    figure 5-5); if the hand is then turned more than ``reorient_deg`` away from the
    grasp, it switches to mode 2 and turns it back with a saturated P-law (the thesis
    meant this to be unneeded: section 5.2); then, in mode 1, it steers with a
    saturated P-law to the pre-grasp point ``pregrasp_m`` back along the grasp's
    approach axis, and in to the grasp.
    """

    speed_mps: float = 0.2
    """Full-scale linear speed of the joystick in mode 1 (m/s, section 4.4.1)."""
    angular_speed_radps: float = 0.4
    """Full-scale angular speed in mode 2 (rad/s, section 4.4.1)."""
    push_s: float = 4.5
    """Duration of the full-speed push toward the table (s)."""
    gain_per_s: float = 1.5
    """P-gain of the steering, linear and angular (1/s)."""
    reorient_deg: float = 20.0
    """Orientation error after the push above which the user turns the hand in mode 2."""
    reoriented_deg: float = 3.0
    """Orientation error at which the user switches back to mode 1."""
    turn_max_s: float = 8.0
    """Longest time the user spends turning in mode 2 (s)."""
    pregrasp_m: float = 0.12
    """Distance of the pre-grasp point behind the grasp (m)."""
    pregrasp_tolerance_m: float = 0.015
    """Distance to the pre-grasp point at which the user goes in to the grasp (m)."""
    _phase: str = field(default="push", repr=False)
    _turn_end_s: float = field(default=math.inf, repr=False)

    def reset(self) -> None:
        """Start again with the push."""
        self._phase = "push"
        self._turn_end_s = math.inf

    def command(
        self, t_s: float, ee_pos: np.ndarray, ee_quat: np.ndarray, goal: np.ndarray
    ) -> tuple[np.ndarray, int]:
        """The commanded twist (6,) [m/s; rad/s] and joystick mode at time ``t_s`` (s)."""
        pre = goal[:3] - self.pregrasp_m * quat_z_axis(goal[3:7])
        zero = np.zeros(3)
        if t_s < self.push_s:
            aim = np.array([pre[0], pre[1], 0.0])
            return np.concatenate([clip_norm(1e3 * (aim - ee_pos), self.speed_mps), zero]), 1
        angle = math.degrees(float(quat_angle(goal[3:7], ee_quat)))
        if self._phase == "push":
            self._phase = "turn" if angle > self.reorient_deg else "pre"
            self._turn_end_s = t_s + self.turn_max_s
        if self._phase == "turn":
            if angle > self.reoriented_deg and t_s < self._turn_end_s:
                w = self.gain_per_s * rotation_error(goal[3:7], ee_quat)
                return np.concatenate([zero, clip_norm(w, self.angular_speed_radps)]), 2
            self._phase = "pre"
        if self._phase == "pre" and np.linalg.norm(pre - ee_pos) < self.pregrasp_tolerance_m:
            self._phase = "in"
        aim = pre if self._phase == "pre" else goal[:3]
        return np.concatenate(
            [clip_norm(self.gain_per_s * (aim - ee_pos), self.speed_mps), zero]
        ), 1


def user_command(twist: np.ndarray, mode: int = 1) -> np.ndarray:
    """A ``user_command`` vector (``COMMAND_LAYOUT``) with ``twist`` in joystick ``mode``."""
    cmd = np.zeros(COMMAND_DIM)
    cmd[COMMAND_LAYOUT["twist"]] = twist
    cmd[COMMAND_LAYOUT["mode_one_hot"].start + mode - 1] = 1.0
    return cmd


@dataclass
class Run:
    """One experiment: its trace and the NMPC's records."""

    trace: EpisodeTrace
    """The recorded episode (for ``benchmarks.plots``)."""
    goal: np.ndarray
    """Grasp pose (7,)."""
    config: NMPCConfig
    """The NMPC's configuration."""
    joint_vel_high: np.ndarray
    """The NMPC's joint-velocity bounds (6,), rad/s."""
    occlusion_slack: np.ndarray
    """Slack of the occlusion rows per step (T,)."""
    statuses: list[str]
    """``NMPCRecord.status`` per step."""


def _run(policy, expert: NMPCExpert, config: NMPCConfig, duration_s, scene, user) -> Run:
    env, obs, goal = make_scene(config.control_dt_s, duration_s, scene)
    dt = env.unwrapped.control_dt
    rows: dict[str, list] = {k: [] for k in (*_STATE_KEYS, "qpos", "action", "twist", "viol")}
    rows["mode"] = []
    rows.update({k: [] for k in ("t_solve", "t_fb", "slack", "status")})
    expert.reset()
    state = obs["observation"]
    for k in range(math.ceil(duration_s / dt - 1e-9)):
        twist, mode = np.zeros(6), 1
        if user is not None:
            ee = (state[STATE_LAYOUT["ee_pos"]], state[STATE_LAYOUT["ee_quat"]])
            twist, mode = user.command(k * dt, *ee, goal)
            obs = {**obs, "user_command": user_command(twist, mode), "candidate_goals": goal.copy()}
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        rec = expert.last_record
        for key in (*_STATE_KEYS, "qpos"):
            rows[key].append(state[STATE_LAYOUT[key]].copy())
        rows["action"].append(np.asarray(action, dtype=float))
        rows["twist"].append(twist)
        rows["mode"].append(mode)
        rows["t_solve"].append(rec.preparation_s + rec.feedback_s)
        rows["t_fb"].append(rec.feedback_s)
        rows["slack"].append(rec.slack["occlusion"])
        rows["status"].append(rec.status)
        out, _, _, _, info = env.step(action)
        rows["viol"].append(tuple(bool(info[v]) for v in VIOLATIONS))
        state = out["observation"]
        obs = {"observation": state, "desired_goal": goal.copy()}
    for key in _STATE_KEYS:
        rows[key].append(state[STATE_LAYOUT[key]].copy())
    env.close()
    trace = EpisodeTrace(
        dt_s=dt,
        **{k: np.array(rows[k]) for k in (*_STATE_KEYS, "qpos")},
        action=np.array(rows["action"]),
        user_twist=np.array(rows["twist"]),
        user_axes=np.zeros((len(rows["action"]), 3)),
        user_mode=np.array(rows["mode"], dtype=int),
        user_switching=np.zeros(len(rows["action"]), dtype=bool),
        goals=goal[None].copy(),
        true_goal=np.zeros(len(rows["action"]), dtype=int),
        violations=np.array(rows["viol"], dtype=bool).reshape(-1, len(VIOLATIONS)),
        camera_pos=expert.camera_pos_m,
        success=bool(info["is_success"]),
        wrong_goal=False,
        final_true_goal=0,
        reference_twist=np.array(rows["twist"]),
        solve_time_s=np.array(rows["t_solve"]),
        feedback_time_s=np.array(rows["t_fb"]),
    )
    return Run(
        trace, goal, config, expert.joint_vel_high.copy(), np.array(rows["slack"]), rows["status"]
    )


def autonomous_reach(config: NMPCConfig, duration_s: float = 30.0, scene: Scene = Scene()) -> Run:
    """Experiment 5.1: ``NMPCExpert.predict`` reaches the bottle's grasp from home, no
    user input."""
    expert = NMPCExpert(config)
    return _run(expert, expert, config, duration_s, scene, None)


def teleoperated_reach(
    config: NMPCConfig,
    duration_s: float = 30.0,
    scene: Scene = Scene(),
    user: ThesisUser | None = None,
) -> Run:
    """Experiment 5.2: :class:`ThesisUser` drives :class:`ThesisTeleopPolicy` in mode 1
    (the NMPC in the config's mode-1 weights, turned toward the grasp orientation)."""
    expert = NMPCExpert(config)
    user = user if user is not None else ThesisUser()
    user.reset()
    return _run(ThesisTeleopPolicy(expert), expert, config, duration_s, scene, user)


def _first_after(times: np.ndarray, hits: np.ndarray) -> float:
    """The time after the last index in ``hits`` (0 if none; NaN if it is the last)."""
    if not hits.size:
        return 0.0
    return math.nan if hits[-1] + 1 >= len(times) else float(times[hits[-1] + 1])


def reach_figures(run: Run, tolerance_m: float = 0.01) -> dict[str, float]:
    """The numbers the thesis reports about a reach (section 5.1), from its trace.

    ``time_to_tol_s``: first time the EE is within ``tolerance_m`` of the grasp
    position (NaN if never); ``stays_from_s``: time from which it stays within (NaN
    if it ends outside); ``overshoot_m``: the largest excursion past the grasp along
    any axis, against the axis's initial error; ``joints_settled_s``: time from which
    every joint moves slower than ``SETTLED_RADPS``; the largest joint speed over its
    bound; the largest EE speed and angular speed; the lowest EE height; violation
    steps; the largest occlusion slack; feedback times (ms, the cold first call
    excluded).
    """
    tr, goal = run.trace, run.goal
    dt = tr.dt_s
    times = np.arange(len(tr.ee_pos)) * dt
    err = np.linalg.norm(tr.ee_pos - goal[:3], axis=1)
    inside = err < tolerance_m
    outside = np.flatnonzero(~inside)
    e0 = goal[:3] - tr.ee_pos[0]
    past = -np.sign(e0)[None] * (goal[:3][None] - tr.ee_pos)  # > 0: beyond the goal
    moving = np.flatnonzero(np.max(np.abs(tr.qvel), axis=1) >= SETTLED_RADPS)
    speed = np.linalg.norm(tr.ee_twist[:, :3], axis=1)
    ang = np.linalg.norm(tr.ee_twist[:, 3:], axis=1)
    fb = tr.feedback_time_s[1:] * 1e3  # the first call is a cold start (3 RTIs)
    return {
        "time_to_tol_s": float(times[np.argmax(inside)]) if inside.any() else math.nan,
        "stays_from_s": _first_after(times, outside),
        "final_error_m": float(err[-1]),
        "final_orientation_deg": math.degrees(float(quat_angle(goal[3:7], tr.ee_quat[-1]))),
        "overshoot_m": float(max(0.0, np.max(past))),
        "joints_settled_s": _first_after(times, moving),
        "joint_speed_over_bound": float(np.max(np.abs(tr.qvel) / run.joint_vel_high[None])),
        "ee_speed_max_mps": float(speed.max()),
        "ee_angular_speed_max_radps": float(ang.max()),
        "ee_height_min_m": float(tr.ee_pos[:, 2].min()),
        "violation_steps": float(np.count_nonzero(np.any(tr.violations, axis=1))),
        "occlusion_slack_max": float(np.max(run.occlusion_slack)),
        "solver_failures": float(sum(s == "solver_failed" for s in run.statuses)),
        "feedback_mean_ms": float(fb.mean()),
        "feedback_median_ms": float(np.median(fb)),
        "feedback_p99_ms": float(np.percentile(fb, 99)),
    }
