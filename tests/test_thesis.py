"""The thesis's configuration and its chapter-5 reproduction: ``NMPCConfig.thesis()``, the
line of sight's object and camera as run-time parameters, ``ThesisTeleopPolicy``, the
latency measurement, and the report's stronger teleoperation baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks import reaching_report as R
from benchmarks.thesis_latency import command_step_latency
from benchmarks.thesis_scenario import user_command
from benchmarks.thesis_table import reach_verdict
from jaco_env import HOME_QPOS
from jaco_env import kinematics as kin
from jaco_env.robot import STATE_DIM, STATE_LAYOUT
from policies.assist.sides import AutonomousPolicy, NMPCTeleopPolicy, ThesisTeleopPolicy
from policies.nmpc import MODE_PRESETS, ModeWeights, NMPCConfig, NMPCExpert
from policies.nmpc.ocp import P_LAYOUT, ee_pose_function

DT = 0.1


@pytest.fixture(scope="module")
def thesis() -> NMPCExpert:
    return NMPCExpert(NMPCConfig.thesis())


@pytest.fixture(scope="module")
def default() -> NMPCExpert:
    return NMPCExpert(NMPCConfig())


_POSE = ee_pose_function()


def _hold_pose(q) -> np.ndarray:
    """EE pose (7,) at joints ``q`` (the NMPC's forward kinematics)."""
    p, quat = (np.asarray(v, dtype=float).ravel() for v in _POSE(q))
    return np.concatenate([p, quat if quat[0] >= 0 else -quat])


def _ee_pose(expert: NMPCExpert, q) -> np.ndarray:
    """The EE pose (7,) the NMPC measures at joints ``q``."""
    expert.solve(q, np.array([0.3, -0.4, 0.3, 1.0, 0.0, 0.0, 0.0]))
    buf = expert.backend.buffers
    return np.concatenate([buf.ee_pos, buf.ee_quat])


def _elbow_blocking_object(expert: NMPCExpert, q, off_m: float = 0.01) -> np.ndarray:
    """An object behind the elbow (DH frame 3), ``off_m`` from the camera-elbow line
    (inside the 0.03 m cone; exactly on the line the constraint's gradient vanishes)."""
    cam = expert.camera_pos_m
    elbow = np.asarray(kin.joint_positions(q)[2], dtype=float).ravel()
    axis = elbow - cam
    perp = np.cross(axis, [0.0, 0.0, 1.0])
    return cam + 1.6 * axis + off_m * perp / np.linalg.norm(perp)


def _line_distance(cam, obj, point) -> float:
    a, b = obj - cam, point - cam
    return math.sqrt(max(float(a @ a - (a @ b) ** 2 / (b @ b)), 0.0))


# -- the configuration --------------------------------------------------------------------
def test_thesis_config_is_the_thesis():
    cfg = NMPCConfig.thesis()
    assert cfg.ts_s == cfg.control_dt_s == 0.1 and cfg.horizon == 10
    assert cfg.default_mode == "autonomous" and cfg.joint_velocity_limit_radps == 0.8
    assert cfg.speed_rows_stages is None and cfg.speed_margin == 1.0
    assert (cfg.ee_speed_max_mps, cfg.ee_angular_speed_max_radps) == (0.4, 0.8)
    assert cfg.ee_height_min_m == 0.05 and cfg.occlusion_radius_m == 0.03
    assert cfg.occlusion_bound and cfg.occlusion_target == "goal"
    assert cfg.joystick_modes == ("position", "orientation", "fingers")
    assert cfg.joint_accel_limit_radps2 is None and cfg.approach.distance_m == 0.0
    assert NMPCConfig.thesis(horizon=20).horizon == 20  # overrides on top
    # eqs. 4.7-4.9
    blocks = {
        "position": (5e-4, 5e-1, 5e4, 1e2, 1e-8, 1e-6, 1e-3),
        "orientation": (3e4, 5e-4, 1e2, 5e4, 1e-8, 1e-3, 1e-6),
        "autonomous": (5e-4, 5e-4, 1e-3, 5e-3, 1e-8, 1e-6, 1e-6),
    }
    for name, b in blocks.items():
        assert MODE_PRESETS[name] == ModeWeights.from_blocks(*b)
    with pytest.raises(ValueError):
        NMPCConfig(occlusion_target="camera")


def test_thesis_joint_bound_is_capped_by_the_actuators(thesis, default):
    assert np.allclose(thesis.joint_vel_high, np.minimum(default.joint_vel_high, 0.8))
    assert np.all(thesis.joint_vel_high <= 0.8) and thesis.joint_vel_high[0] < 0.8


# -- the line of sight: object and camera -------------------------------------------------
def test_occlusion_target_pushes_an_elbow_off_the_line_of_sight(thesis):
    q = HOME_QPOS.copy()
    hold = _ee_pose(thesis, q)
    obj = _elbow_blocking_object(thesis, q)
    cam = thesis.camera_pos_m
    thesis.reset()
    u_free = thesis.solve(q, hold)
    assert thesis.last_record.slack["occlusion"] == 0.0
    thesis.reset()
    u_obj = thesis.solve(q, hold, occlusion_target_m=obj)
    assert thesis.last_record.slack["occlusion"] > 0.0  # the elbow starts on the line
    assert np.abs(u_obj - u_free).max() > 1e-2
    assert np.allclose(thesis.backend.buffers.P[P_LAYOUT["p_obj"]], obj)
    d0 = _line_distance(cam, obj, np.asarray(kin.joint_positions(q)[2]).ravel())
    for _ in range(15):  # kinematic closed loop: the elbow leaves the cone
        q = q + DT * thesis.solve(q, hold, occlusion_target_m=obj)
    d1 = _line_distance(cam, obj, np.asarray(kin.joint_positions(q)[2]).ravel())
    radius = thesis.config.occlusion_radius_m
    assert d0 == pytest.approx(0.01, abs=1e-6) and d1 > 0.9 * radius


def test_no_occlusion_target_keeps_the_commands_bitwise(default):
    target = np.array([0.3, -0.45, 0.15, 0.7071068, 0.7071068, 0.0, 0.0])

    def loop(obj_of):
        default.reset()
        q, out = HOME_QPOS.copy(), []
        for k in range(12):
            twist = np.array([0.05, 0.0, -0.02, 0.0, 0.0, 0.0]) if k > 5 else None
            u = default.solve(q, target, twist, occlusion_target_m=obj_of(target))
            out.append(np.concatenate([u, default.last_record.states.ravel()]))
            q = q + default.config.control_dt_s * u
        return np.array(out)

    np.testing.assert_array_equal(loop(lambda t: None), loop(lambda t: t[:3].copy()))


def test_camera_position_is_set_without_a_rebuild(thesis):
    q = HOME_QPOS.copy()
    hold = _ee_pose(thesis, q)
    obj = _elbow_blocking_object(thesis, q)
    cam0, backend = thesis.camera_pos_m, thesis.backend
    try:
        thesis.reset()
        thesis.solve(q, hold, occlusion_target_m=obj)
        assert thesis.last_record.slack["occlusion"] > 0.0
        moved = cam0 + np.array([0.0, 0.0, 0.5])  # the elbow is off the new line
        thesis.set_camera_position(moved)
        assert np.array_equal(thesis.camera_pos_m, moved) and thesis.backend is backend
        thesis.reset()
        thesis.solve(q, hold, occlusion_target_m=obj)
        assert thesis.last_record.slack["occlusion"] == 0.0
        with pytest.raises(ValueError):
            thesis.set_camera_position([0.0, math.nan, 1.0])
    finally:
        thesis.set_camera_position(cam0)


def _teleop_obs(q, twist, mode=1, goal=None) -> dict:
    state = np.zeros(STATE_DIM)
    state[STATE_LAYOUT["qpos"]] = q
    pose = _hold_pose(q)
    state[STATE_LAYOUT["ee_pos"]], state[STATE_LAYOUT["ee_quat"]] = pose[:3], pose[3:]
    obs = {"observation": state, "user_command": user_command(twist, mode)}
    obs["candidate_goals"] = (goal if goal is not None else pose).copy()
    if goal is not None:
        obs["desired_goal"] = goal.copy()
    return obs


def test_policies_that_know_the_goal_protect_its_line_of_sight(thesis):
    goal = np.array([0.3, -0.45, 0.11, 0.7071068, 0.7071068, 0.0, 0.0])
    p_obj, p_ref = P_LAYOUT["p_obj"], P_LAYOUT["p_ref"]
    P = thesis.backend.buffers.P
    obs = _teleop_obs(HOME_QPOS, np.zeros(6), goal=goal)
    thesis.predict({"observation": obs["observation"], "desired_goal": goal})
    assert np.array_equal(P[p_obj], goal[:3])
    AutonomousPolicy(thesis, robot_mode="autonomous").predict(obs, episode_start=[True])
    assert np.array_equal(P[p_obj], goal[:3])
    ThesisTeleopPolicy(thesis).predict(obs, episode_start=[True])
    assert np.array_equal(P[p_obj], goal[:3])
    NMPCTeleopPolicy(thesis).predict(obs, episode_start=[True])  # goal-free: the hold pose
    assert np.array_equal(P[p_obj], P[p_ref])


# -- the thesis's teleoperation scheme ----------------------------------------------------
def test_thesis_teleop_turns_the_hand_toward_the_goal_in_mode_1():
    # the tuned mode-1 weights (same formulation as the thesis config: no rebuild); the
    # thesis's own mode-1 weights turn the hand too slowly to see in a few steps
    cfg = NMPCConfig.thesis(joystick_modes=("position_fast", "orientation", "fingers"))
    q0 = HOME_QPOS.copy()
    pose0 = _hold_pose(q0)
    turn = kin.quat_mul([math.cos(0.2), 0.0, 0.0, math.sin(0.2)], pose0[3:])  # 23 deg yaw
    goal = np.concatenate([pose0[:3] + np.array([0.0, -0.2, -0.1]), np.asarray(turn, float)])
    twist = np.array([0.0, -0.05, 0.0, 0.0, 0.0, 0.0])
    angles, speeds = {}, {}
    for name, policy in (
        ("thesis", ThesisTeleopPolicy(NMPCExpert(cfg))),
        ("hold", NMPCTeleopPolicy(NMPCExpert(cfg))),
    ):
        q = q0.copy()
        for k in range(30):
            action, _ = policy.predict(_teleop_obs(q, twist, goal=goal), episode_start=[k == 0])
            u = action[:6].astype(float)
            q = q + DT * u
        speeds[name] = kin.jacobian(q) @ u
        angles[name] = float(kin.quat_angle(goal[3:], _hold_pose(q)[3:]))
    start = float(kin.quat_angle(goal[3:], pose0[3:]))
    assert angles["thesis"] < start - math.radians(0.5)
    assert angles["thesis"] < angles["hold"]
    v = speeds["thesis"][:3]
    assert float(v @ twist[:3]) / (np.linalg.norm(v) * 0.05) > 0.95  # follows the user
    assert np.linalg.norm(v) == pytest.approx(0.05, rel=0.15)
    with pytest.raises(ValueError, match="desired_goal"):
        ThesisTeleopPolicy(NMPCExpert(cfg)).predict(_teleop_obs(q0, twist))


# -- latency ------------------------------------------------------------------------------
def test_command_step_latency_on_a_tiny_case():
    r = command_step_latency(
        NMPCConfig.thesis(control_dt_s=0.05),
        directions=((1.0, 0.0, 0.0),),
        phases=(0.0, 0.5),
        settle_s=0.1,
        window_s=0.5,
    )
    assert r["control_hz"] == pytest.approx(20.0) and len(r["cases"]) == 2
    at_instant, mid = (c["latency_s"] for c in r["cases"])
    assert 0.0 < at_instant <= 0.2 and mid > at_instant  # waits for the next instant
    assert r["max_s"] == mid and math.isfinite(r["mean_s"])
    with pytest.raises(ValueError):
        command_step_latency(NMPCConfig.thesis(control_dt_s=0.0123), settle_s=0.1)


# -- the report ---------------------------------------------------------------------------
def _cell(success, time_s, effort_s, wrong=0.0):
    def stat(m):
        return {"mean": m, "lo": m, "hi": m, "median": m}

    return {
        "success": stat(success),
        "time_to_goal_s": stat(time_s),
        "user_effort_s": stat(effort_s),
        "wrong_goal": stat(wrong),
    }


def test_targets_use_the_stronger_teleoperation_baseline():
    summary = {
        "teleop": {"u": _cell(0.5, 10.0, 8.0), "v": _cell(0.9, 8.0, 6.0)},
        "thesis_teleop": {"u": _cell(0.8, 12.0, 7.0), "v": _cell(0.9, 9.0, 5.0)},
        "fixed": {"u": _cell(1.0, 5.0, 3.0), "v": _cell(1.0, 4.0, 2.0)},
    }
    assert R.teleop_baseline(summary, "u") == "thesis_teleop"  # higher success
    assert R.teleop_baseline(summary, "v") == "teleop"  # same success, faster
    checks = {c["target"]: c for c in R.targets_for(summary, "u", "fixed", limit_s=20.0)}
    assert checks["beats thesis_teleop on success"]["value"] == pytest.approx(0.2)
    assert checks["time to goal >= 40 % shorter"]["value"] == pytest.approx(1 - 5.0 / 12.0)
    assert checks["user effort >= 55 % lower"]["value"] == pytest.approx(1 - 3.0 / 7.0)
    assert {c["baseline"] for c in checks.values()} == {"thesis_teleop"}
    all_checks = R.check_targets(summary, ["u", "v"], ["fixed"], limit_s=20.0)
    assert [c["baseline"] for c in all_checks if c["user"] == "v"] == ["teleop"] * 6
    head = "\n".join(R.headline_table(summary, all_checks))
    assert "| u | thesis_teleop | fixed | 80 -> 100 |" in head
    assert "| 50, 10.0 | 80, 12.0 |" in head  # both baselines reported
    only = {k: v for k, v in summary.items() if k != "thesis_teleop"}  # as before
    assert R.teleop_baseline(only, "u") == "teleop"
    assert "| u | fixed | 50 -> 100 |" in "\n".join(
        R.headline_table(only, R.check_targets(only, ["u"], ["fixed"], limit_s=20.0))
    )
    assert R.best_arbitration({"fixed": summary["fixed"]}, "u", ["fixed"]) is None


def test_reach_verdict_names_the_passing_variants():
    def figs(t, stays, final):
        return {"time_to_tol_s": t, "stays_from_s": stays, "final_error_m": final}

    results = {
        "target": {"tolerance_m": 0.01, "time_s": 12.0},
        "reach": {"figures": figs(11.0, math.nan, 0.0101)},
        "variants": {
            "a": {"figures": figs(9.0, 9.0, 0.005)},
            "b": {"figures": figs(7.0, 7.0, 0.0005)},
            "c": {"figures": figs(13.0, 13.0, 0.0)},
        },
    }
    v = reach_verdict(results)
    assert not v["holds"] and v["reached"] and v["passing"] == ["a", "b"]
    assert v["ingredient"] == "b"
    results["reach"]["figures"] = figs(10.0, 10.5, 0.002)
    assert reach_verdict(results)["holds"]
