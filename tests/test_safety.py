"""The predictive safety filter (policies.safety) and the objects as NMPC obstacles."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the ids)
from jaco_env import kinematics as kin
from jaco_env.obstacles import MAX_OBSTACLES, OBSTACLE_DIM, obstacle_array
from jaco_env.robot import STATE_LAYOUT
from policies.nmpc import NMPCConfig, NMPCExpert
from policies.nmpc.ocp import ARM_POINTS, DEFAULT_ARM_POINTS, arm_point
from policies.safety import (
    SafetyFilter,
    SafetyFilterConfig,
    SafetyFilterWrapper,
    filter_nmpc_config,
)

QPOS, EE_POS = STATE_LAYOUT["qpos"], STATE_LAYOUT["ee_pos"]


@pytest.fixture(scope="module")
def safety():
    return SafetyFilter(control_dt_s=0.05)


def _twist_action(obs, twist) -> np.ndarray:
    """Joint velocities (7,) that give the EE ``twist`` (6,) (damped least squares)."""
    jac = kin.jacobian(obs["observation"][QPOS])
    u = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), np.asarray(twist, float))
    return np.append(u, 0.0)


def _drive(env, propose, safety, steps, seed=0):
    """Run ``steps`` steps of ``propose(obs)`` (through ``safety`` unless None); the
    safety flags raised and the records."""
    obs, _ = env.reset(seed=seed)
    if safety is not None:
        safety.reset()
    flags = {"violation_ground": 0, "violation_joint_limits": 0, "violation_speed": 0}
    records = []
    for _ in range(steps):
        a = propose(obs)
        if safety is not None:
            a = safety.filter(obs, a)
            records.append(safety.last_record)
        obs, _, _, _, info = env.step(a)
        for k in flags:
            flags[k] += bool(info[k])
    return flags, records


def _toward(target):
    """A P-controller of the EE position toward ``target`` at <= 0.25 m/s."""

    def propose(obs):
        v = 2.0 * (np.asarray(target) - obs["observation"][EE_POS])
        v *= min(1.0, 0.25 / np.linalg.norm(v))
        return _twist_action(obs, np.r_[v, 0.0, 0.0, 0.0])

    return propose


def test_an_action_into_the_table_is_corrected():
    # The fingers touch the table top at about 0.05 m, so the test raises the floor to
    # 0.15 m for the env's flag and the filter alike.
    env = gym.make("JacoReach-v0", ground_height_m=0.15).unwrapped
    low = SafetyFilter(config=SafetyFilterConfig(nmpc=filter_nmpc_config(ee_height_min_m=0.15)))
    down = _toward([0.22, -0.27, -0.1])  # straight down from home, clear of the objects
    raw, _ = _drive(env, down, None, 80)
    assert raw["violation_ground"] > 0
    safe, records = _drive(env, down, low, 80)
    assert safe["violation_ground"] == 0
    assert any("ground" in r.active for r in records if r.intervened)
    # qpOASES keeps no row states: the proposal's own prediction names the bound
    dense = SafetyFilter(
        config=SafetyFilterConfig(
            nmpc=filter_nmpc_config(ee_height_min_m=0.15, qp_solver="condensed")
        )
    )
    safe, records = _drive(env, down, dense, 80)
    assert safe["violation_ground"] == 0
    assert any("ground" in r.active for r in records if r.intervened)


def test_an_action_past_a_joint_box_is_corrected(safety):
    env = gym.make("JacoReach-v0").unwrapped
    push = lambda obs: np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0, 0.0])  # noqa: E731
    raw, _ = _drive(env, push, None, 80)
    assert raw["violation_joint_limits"] > 0
    safe, records = _drive(env, push, safety, 80)
    assert safe["violation_joint_limits"] == 0
    assert any(r.intervened for r in records)
    assert any("joint_box" in r.active for r in records if r.intervened)


def test_an_action_faster_than_the_speed_limit_is_slowed(safety):
    env = gym.make("JacoReach-v0").unwrapped
    fast = lambda obs: np.array([-0.62, -0.62, -0.62, 0.8, 0.8, 0.8, 0.0])  # noqa: E731
    raw, _ = _drive(env, fast, None, 25)
    assert raw["violation_speed"] > 0
    safe, records = _drive(env, fast, safety, 25)
    assert safe["violation_speed"] == 0
    assert any("ee_speed" in r.active for r in records)


def test_a_safe_action_passes_unchanged(safety):
    env = gym.make("JacoReach-v0").unwrapped
    obs, _ = env.reset(seed=1)
    safety.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = np.append(rng.uniform(-0.02, 0.02, 6), 0.3).astype(np.float32)
        out = safety.filter(obs, a)
        assert np.array_equal(out, a)
        assert not safety.last_record.intervened and safety.last_record.change_radps == 0.0
        obs, *_ = env.step(out)


def test_the_expert_passes_the_filter_unchanged_most_of_the_time(safety):
    env = gym.make("JacoReach-v0")
    expert = NMPCExpert()
    passed = total = 0
    for seed in (3, 4):
        obs, _ = env.reset(seed=seed)
        expert.reset()
        safety.reset()
        done = False
        while not done:
            a, _ = expert.predict(obs)
            out = safety.filter(obs, a)
            passed += np.array_equal(out, a)
            total += 1
            obs, _, term, trunc, _ = env.step(out)
            done = term or trunc
    assert passed >= 0.95 * total


def test_an_object_between_the_hand_and_the_goal_is_avoided():
    env = gym.make("JacoReach-v0", n_objects=1).unwrapped
    obs, _ = env.reset(seed=2)
    goal = obs["desired_goal"]
    ee0 = obs["observation"][EE_POS]
    mid = 0.5 * (ee0 + goal[:3])
    wall = np.array([mid[0], mid[1], 0.0, mid[2] + 0.2, 0.04])
    rows = np.zeros((MAX_OBSTACLES, OBSTACLE_DIM))
    rows[0] = obstacle_array(obs["obstacles"])[0]
    rows[1] = wall

    def clearance(with_wall: bool) -> tuple[float, float]:
        o, _ = env.reset(seed=2)
        expert = NMPCExpert()
        closest = math.inf
        for _ in range(200):
            o = dict(o, obstacles=(rows if with_wall else rows * [[1], [0], [0], [0], [0]]))
            a, _ = expert.predict(o)
            o, _, term, _, _ = env.step(a)
            q = o["observation"][QPOS]
            frames = kin.joint_positions(q)
            rot = kin.forward_kinematics(q)[1]
            for name in DEFAULT_ARM_POINTS:
                p = arm_point(frames, frames[5], name, rot)
                d = math.hypot(p[0] - wall[0], p[1] - wall[1]) - ARM_POINTS[name][3]
                if p[2] <= wall[3]:
                    closest = min(closest, d)
            if term:
                break
        pos_err = np.linalg.norm(o["observation"][EE_POS] - goal[:3])
        return closest, pos_err

    free, _ = clearance(False)
    kept, err = clearance(True)
    start = float(np.linalg.norm(ee0 - goal[:3]))
    assert free < 0.04  # the straight path goes through the capsule
    assert kept > 0.04 - 0.005  # the arm kept out of it (5 mm of slack)
    # and went on toward the goal around it (a local NMPC: it may stop short behind
    # the obstacle, it does not plan a way around)
    assert err < 0.5 * start


def test_filter_is_deterministic():
    env = gym.make("JacoReach-v0").unwrapped
    rng = np.random.default_rng(5)
    actions = rng.uniform(-0.8, 0.8, (40, 7))
    outs = []
    for _ in range(2):
        f = SafetyFilter(control_dt_s=0.05)
        obs, _ = env.reset(seed=9)
        seq = []
        for a in actions:
            out = f.filter(obs, a)
            seq.append(out)
            obs, *_ = env.step(out)
        outs.append(np.array(seq))
    np.testing.assert_array_equal(outs[0], outs[1])


def test_policy_wrapper_and_batches():
    env = gym.make("JacoReach-v0")
    obs, _ = env.reset(seed=0)

    class Fast:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            batch = np.ndim(observation["observation"]) == 2
            a = np.full(7, 0.6, dtype=np.float32)
            return (np.stack([a, a]) if batch else a), state

    f = SafetyFilter(Fast(), control_dt_s=env.unwrapped.dt)
    one, _ = f.predict(obs)
    assert one.shape == (7,) and f.last_record.intervened
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    two, _ = f.predict(batch, episode_start=np.array([True, True]))
    assert two.shape == (2, 7) and len(f.records) == 2
    np.testing.assert_array_equal(two[0], two[1])


def test_gym_wrapper_reports_and_checks():
    from gymnasium.utils.env_checker import check_env

    env = SafetyFilterWrapper(gym.make("JacoReachPosition-v0").unwrapped)
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.full(7, 0.6, dtype=np.float32))
    rec = info["safety_filter"]
    assert set(rec) >= {"intervened", "change_radps", "active", "status", "soft_fallback"}
    assert rec["intervened"] and rec["change_radps"] > 0


def test_bad_input_is_named(safety):
    env = gym.make("JacoReach-v0")
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        safety.filter(obs, np.full(7, np.nan))
    with pytest.raises(ValueError, match="shape"):
        safety.filter(obs, np.zeros(5))
    with pytest.raises(TypeError, match="dict"):
        safety.filter(np.zeros(28), np.zeros(7))
    with pytest.raises(ValueError, match="observation"):
        safety.filter({"observation": np.full(28, np.nan)}, np.zeros(7))
    with pytest.raises(TypeError, match="predict"):
        SafetyFilter(object())
    with pytest.raises(RuntimeError, match="no policy"):
        SafetyFilter().predict(obs)
    with pytest.raises(ValueError, match="control_dt_s"):
        SafetyFilter(control_dt_s=float("nan"))
    wrapped = SafetyFilterWrapper(gym.make("JacoReach-v0").unwrapped)
    with pytest.raises(RuntimeError, match="reset"):
        wrapped.step(np.zeros(7))
    with pytest.raises(ValueError, match="intervention_penalty"):
        SafetyFilterWrapper(gym.make("JacoReach-v0").unwrapped, intervention_penalty=-1)


def test_set_obstacles_checks_its_input():
    expert = NMPCExpert()
    with pytest.raises(ValueError, match="shape"):
        expert.set_obstacles(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="slots"):
        expert.set_obstacles(np.zeros((MAX_OBSTACLES + 1, 5)))
    with pytest.raises(ValueError, match="finite"):
        expert.set_obstacles(np.full((1, 5), np.nan))
    with pytest.raises(ValueError, match="z_low"):
        expert.set_obstacles(np.array([[0.3, -0.5, 0.2, 0.1, 0.04]]))
    with pytest.raises(ValueError, match="rows of 5"):
        expert.observe_obstacles(np.zeros(7))
    expert.set_obstacles([[0.3, -0.5, 0.0, 0.1, 0.04]], hand=[False])
    row = expert.obstacles[0]
    assert row[4] == pytest.approx(0.04 + expert.config.obstacle_margin_m) and row[5] == 0.0
    with pytest.raises(ValueError, match="obstacle_slots"):
        NMPCConfig(obstacle_slots=2.5)


def test_env_obstacles_follow_the_objects():
    env = gym.make("JacoPickUp-v0", n_objects=3).unwrapped
    obs, _ = env.reset(seed=4)
    rows = obstacle_array(obs["obstacles"])
    assert obs["obstacles"].shape == (MAX_OBSTACLES * OBSTACLE_DIM,)
    for name, row in zip(env.objects, rows, strict=False):
        pos = env.data.body(name).xpos
        assert np.hypot(*(row[:2] - pos[:2])) < 1e-6
        radius, height = env.capsules.upright_shape(name)
        assert row[4] == pytest.approx(radius, abs=1e-3)
        assert row[3] - row[2] == pytest.approx(height, abs=2e-3)
    assert np.all(rows[len(env.objects) :] == 0.0)
    # a free object moved by hand: its row follows it
    name = env.objects[1]
    jnt = env.model.body(name).jntadr[0]
    adr = env.model.jnt_qposadr[jnt]
    env.data.qpos[adr : adr + 2] += 0.05
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    moved = obstacle_array(env.obstacles())[1]
    assert moved[0] == pytest.approx(rows[1][0] + 0.05, abs=1e-6)


def test_filter_pickles_its_config():
    f = SafetyFilter(control_dt_s=0.05)
    cfg = pickle.loads(pickle.dumps(f.config))
    assert cfg == f.config


def test_the_filters_batched_kinematics_is_the_kinematics_module():
    """The filter names the active constraints with one vectorised pass over the
    horizon; its frames and Jacobian are :mod:`jaco_env.kinematics`'s."""
    from jaco_env import kinematics as kin
    from policies.nmpc.ocp import ARM_POINTS, arm_point
    from policies.safety_prediction import _arm_points, _chain

    rng = np.random.default_rng(3)
    thetas = rng.uniform(-3.0, 3.0, size=(4, 6)) + np.array(kin.THESIS_JOINT_LOW_RAD) * 0.5
    qdot = rng.uniform(-0.6, 0.6, size=6)
    origins, twists, rots = _chain(thetas, qdot)
    for k, theta in enumerate(thetas):
        chain = kin.frame_chain(theta)
        np.testing.assert_allclose(origins[k], [t[0:3, 3] for t in chain], atol=1e-12)
        np.testing.assert_allclose(twists[k], kin.jacobian(theta) @ qdot, atol=1e-12)
        np.testing.assert_allclose(rots[k], chain[-1][0:3, 0:3], atol=1e-12)
        frames = kin.joint_positions(theta)
        rot = kin.forward_kinematics(theta)[1]
        for name in ARM_POINTS:
            batch = _arm_points(origins[:, 1:], origins[:, 6], name, rots)[k]
            np.testing.assert_allclose(batch, arm_point(frames, frames[5], name, rot), atol=1e-12)


def _drive_to_goal(fingers_closed: bool, seed: int = 3):
    """The NMPC driving the hand to the goal object's grasp pose in JacoPickUp-v0,
    with the hand closed first (a fist) or left open; what the goal object did and
    whether the NMPC admitted the hand to it."""
    env = gym.make("JacoPickUp-v0", n_objects=3)
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    if fingers_closed:
        for _ in range(30):
            obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0], dtype=np.float32))
    expert = NMPCExpert()
    goal_row = base.objects.index(info["goal_object"])
    admitted, knocked, tilt = [], (), 0.0
    for _ in range(160):
        a, _ = expert.predict(obs)  # the grasp pose as desired_goal; no finger command
        obs, _, _, _, info = env.step(a)
        admitted.append(expert.grasp_admitted == goal_row)
        knocked = knocked or info["objects_knocked_over"]
        tilt = max(tilt, base.scene.tilt_rad(info["goal_object"]))
    reach = np.linalg.norm(obs["observation"][EE_POS] - obs["desired_goal"][:3])
    return admitted, knocked, tilt, reach


def test_a_fist_is_kept_out_of_the_goal_object_and_an_open_hand_is_let_in():
    """The grasp admission: the goal object's hand rows come off only for an open hand
    in its approach funnel; a closed hand going for the grasp pose stops outside."""
    admitted, knocked, tilt, reach = _drive_to_goal(fingers_closed=False)
    assert any(admitted) and reach < 0.03  # the open hand reached the grasp pose
    admitted, knocked, tilt, reach = _drive_to_goal(fingers_closed=True)
    assert not any(admitted) and not knocked and tilt < math.radians(5.0)
    assert reach > 0.04  # kept out of the object's capsule


def test_the_safety_filter_benchmark_judges_its_targets_and_names_users(tmp_path):
    from benchmarks import safety_filter as sfb

    env_id, kwargs, _ = sfb._env_for("dagger_assist@laggy+noisy")
    assert env_id == "JacoSharedAutonomy-v0" and kwargs["user"] == "laggy+noisy"
    with pytest.raises(ValueError, match="unknown user model 'sleepy'"):
        sfb._env_for("dagger_assist@sleepy")
    with pytest.raises(ValueError, match="has no user"):
        sfb._env_for("dagger_reach@noisy")

    def row(name, filtered, success, viol=0, unchanged=1.0, ms=0.1):
        r = {"policy": name, "filtered": filtered, "success": success, "violation_steps": viol}
        if filtered:
            r |= {"passed_unchanged": unchanged, "filter_step_median_ms": ms}
        return r

    tg = sfb.targets(
        [
            row("a", False, 0.90, viol=30),
            row("a", True, 0.88),  # 2 points down: kept
            row("b", False, 1.00),
            row("b", True, 0.96, viol=1, ms=0.7),  # down 4 points, one violation, slow
            row("nmpc_expert", False, 1.0),
            row("nmpc_expert", True, 1.0, unchanged=0.94),
        ]
    )
    met = {t["target"].split(" (")[0]: t["met"] for t in tg}
    assert met["a: 0 violation steps behind the filter"]
    assert met["a: success within 2 points of unfiltered"]
    assert not met["b: 0 violation steps behind the filter"]
    assert not met["b: success within 2 points of unfiltered"]
    assert not met["b: filter step median"]
    assert not met["nmpc_expert: own commands passed unchanged"]

    doc = sfb.main(["--episodes", "1", "--policies", "nmpc_expert", "--out", str(tmp_path)])
    assert len(doc["targets"]) == 4  # violations, success, step time, passed unchanged
    assert doc["targets"][0]["value"] == 0 and doc["targets"][0]["met"]
    assert "## Targets:" in (tmp_path / "report.md").read_text()


def test_the_grasp_admission_knows_an_object_in_the_hand_and_drops_a_sideways_sweep():
    """An NMPC that never saw the grasp (the user's side of a blend taking over
    mid-grasp) lets a closing hand keep the object between its fingers, not a fist;
    an open hand that slides sideways off the object loses the admission, a closing
    one keeps it."""
    from jaco_env import HOME_QPOS

    q = np.asarray(HOME_QPOS, float)
    pos, rot = kin.forward_kinematics(q)
    pos, rot = np.asarray(pos, float), np.asarray(rot, float)
    pose = np.concatenate([pos, kin.mat_to_quat(rot)])
    side = np.cross(rot[:, 2], [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)

    def row(shift=0.0):
        c = pos + shift * side
        return np.array([[c[0], c[1], pos[2] - 0.05, pos[2] + 0.05, 0.035]])

    def admitted(fingers, rows, expert=None):
        expert = expert or NMPCExpert()
        expert.solve(q, pose, obstacles=rows, fingers=np.full(3, fingers))
        return expert, expert.grasp_admitted

    assert admitted(0.8, row())[1] == 0  # closing around it: in the hand
    assert admitted(1.3, row())[1] is None  # a fist at it: kept out
    assert admitted(0.8, row(0.04))[1] is None  # beside the hand: not in it
    expert, first = admitted(0.2, row())
    assert first == 0
    assert admitted(0.2, row(0.04), expert)[1] == 0  # within the open hand's keep
    assert admitted(0.2, row(0.055), expert)[1] is None  # slid off sideways
    expert, _ = admitted(0.2, row())
    assert admitted(0.8, row(0.055), expert)[1] == 0  # the closing hand keeps it

    # The entry is a cone: 5 cm off the line is let in 10 cm ahead, not beside the hand.
    from policies.nmpc.obstacles import funnel_offsets

    ahead = rot[:, 2] * np.array([1.0, 1.0, 0.0])
    ahead /= np.linalg.norm(ahead)
    far = row(0.05)
    far[0, :2] += 0.10 * ahead[:2]
    lateral, behind = funnel_offsets(far[0], pos, kin.mat_to_quat(rot))
    assert 0.045 < lateral < 0.06 and -behind > 0.06
    assert admitted(0.2, far)[1] == 0
    assert admitted(0.2, row(0.05))[1] is None


def test_the_filter_lets_an_object_into_the_open_slot_from_the_side():
    """With ``grasp_side_entry`` (the safety filter's setting) an object beside the open
    hand along its y axis, between the thumb's and the fingers' planes, is admitted (its
    hand rows off), so a policy that drops the open hand over a cup is not held off
    it; the expert (off) keeps it out, and an object off the slot along x, where the
    thumb is, stays out for both, as does any with the fingers closed."""
    from jaco_env import HOME_QPOS
    from policies.nmpc.obstacles import GRASP_ADMIT_LATERAL_M, funnel_offsets, slot_offset

    q = np.asarray(HOME_QPOS, float)
    pos, rot = kin.forward_kinematics(q)
    pos, rot = np.asarray(pos, float), np.asarray(rot, float)
    quat = kin.mat_to_quat(rot)
    pose = np.concatenate([pos, quat])

    def row(d, shift):  # an upright capsule shifted horizontally along d
        c = pos + shift * d / np.linalg.norm(d)
        return np.array([[c[0], c[1], pos[2] - 0.05, pos[2] + 0.05, 0.04]])

    assert rot[2, 1] > 0.95  # at home the hand's y axis points up: a cup under the hand
    beside = np.array([[pos[0], pos[1], 0.0, pos[2] - 0.09, 0.04]])  # its top 9 cm below
    along = rot[:, 0] * np.array([1.0, 1.0, 0.0])  # toward the thumb

    def admitted(rows, fingers=0.2, **cfg):
        expert = NMPCExpert(NMPCConfig(**cfg))
        expert.solve(q, pose, obstacles=rows, fingers=np.full(3, fingers))
        return expert.grasp_admitted

    lateral, behind = funnel_offsets(beside[0], pos, quat)
    assert lateral > 0.08 and abs(behind) < 0.03
    assert slot_offset(beside[0], pos, quat) < GRASP_ADMIT_LATERAL_M
    assert admitted(beside) is None
    assert admitted(beside, grasp_side_entry=True) == 0
    assert filter_nmpc_config().grasp_side_entry
    assert admitted(beside, fingers=1.3, grasp_side_entry=True) is None
    thumb_side = row(along, 0.09)
    assert slot_offset(thumb_side[0], pos, quat) > 0.08
    assert admitted(thumb_side, grasp_side_entry=True) is None


def test_the_wrist_alone_may_not_lower_the_hand_into_the_ground():
    """A hand jammed against an object stalls the shoulder and elbow while the wrist
    turns as commanded: the filter holds the ground's barrier on the wrist's share of
    the command too (least-norm change of joints 4-6), and leaves it alone high up."""
    from jaco_env import HOME_QPOS
    from policies.safety import _wrist_ground_guard

    sf = SafetyFilter(control_dt_s=0.05)
    expert = sf.expert
    q = np.asarray(HOME_QPOS, float)
    pos, rot = kin.forward_kinematics(q)
    pose = np.concatenate([np.asarray(pos, float), kin.mat_to_quat(np.asarray(rot, float))])
    expert.solve(q, pose)
    jz = expert.ee_twist(np.eye(6))[:, 2]
    cfg = expert.config
    z_min = cfg.ee_height_min_m + cfg.ground_margin_m
    u = np.zeros(6)
    u[:3] = 0.3 * jz[:3] / np.linalg.norm(jz[:3])  # the big joints lift the hand ...
    u[3:] = -0.3 * jz[3:] / np.linalg.norm(jz[3:])  # ... while the wrist lowers it
    high = u.copy()
    assert not _wrist_ground_guard(expert, high, 0.5)
    np.testing.assert_array_equal(high, u)
    low = u.copy()
    z = z_min - 0.01
    assert _wrist_ground_guard(expert, low, z)
    np.testing.assert_array_equal(low[:3], u[:3])
    assert low[3:] @ jz[3:] == pytest.approx((z_min - z) / cfg.ground_barrier_s)


def test_a_cold_start_between_objects_moves_the_arm_within_its_bounds():
    """Seed 37 of the shared-autonomy env (three objects near the path, the open
    fingers' points in the NMPC): the cold start's Riccati QP stops at its pass limit
    inside a primal-dual pass. Its iterate used to break the bounds (179 rad/s in the
    guess), the next linearisation failed, and the arm stood still for the episode."""
    from policies.assist.sides import AutonomousPolicy

    env = gym.make("JacoSharedAutonomy-v0", user="goal_directed", reveal_goal=True)
    obs, _ = env.reset(seed=37)
    expert = NMPCExpert(NMPCConfig(joystick_modes=("position_fast", "orientation", "fingers")))
    policy = AutonomousPolicy(expert)
    ee0 = obs["observation"][EE_POS].copy()
    for t in range(10):
        a, _ = policy.predict(obs, episode_start=np.array([t == 0]), deterministic=True)
        rec = expert.last_record
        assert rec.success, (t, rec.status, rec.qp_status)
        assert np.all(np.abs(rec.controls) <= expert.joint_vel_high + 1e-9)
        obs, *_ = env.step(a)
    assert np.linalg.norm(obs["observation"][EE_POS] - ee0) > 0.02


def test_the_finger_points_count_only_while_the_hand_is_open():
    """The three open-finger points keep objects off the open fingers; a closed hand
    (a finger past GRASP_FINGERS_OPEN_RAD) curls in, and its finger rows are zero."""
    from policies.nmpc import ocp
    from policies.nmpc.obstacles import GRASP_FINGERS_OPEN_RAD

    env = gym.make("JacoReach-v0")
    obs, _ = env.reset(seed=1)
    expert = NMPCExpert()
    qpos, goal = obs["observation"][QPOS], obs["desired_goal"]
    expert.observe_obstacles(obs["obstacles"])
    built = ocp.build(expert.spec)
    values = {}
    for fingers in (0.2, GRASP_FINGERS_OPEN_RAD + 0.1):
        expert.solve(qpos, goal, fingers=np.full(3, fingers))
        p = expert.parameters
        values[fingers] = (p[ocp.P_LAYOUT["fingers_open"]][0], p)
    assert values[0.2][0] == 1.0 and values[GRASP_FINGERS_OPEN_RAD + 0.1][0] == 0.0
    x = np.concatenate([qpos, kin.forward_kinematics(qpos)[0], [1.0, 0.0, 0.0, 0.0]])
    rows = [np.array(built.stage_fn(x, np.zeros(6), p)[10]).ravel() for _, p in values.values()]
    offs = [n for n in expert.spec.arm_points if ARM_POINTS[n].offset is not None]
    assert len(offs) == 3
    changed = np.flatnonzero(rows[0] != rows[1])
    assert changed.size > 0 and np.all(rows[1][changed] == 0.0)  # only finger rows, zeroed
