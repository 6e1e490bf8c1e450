"""``JacoPlace-v0`` and ``task="place"``: the spot, the success rule (placed, released,
the hand clear) with scripted successes and failures of each kind (off the spot,
tipped, dropped, still held, the hand too close), the reward, and the NMPC place expert
(every phase in order, the object on the spot, no constraint broken)."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.envs.scene import OBJECT_NAMES
from policies.assist.placing import PLACE_PHASES, PlaceExpert, place_pose
from tests.conftest import compute_reward_matches_steps

VIOLATIONS = ("violation_ground", "violation_joint_limits", "violation_speed")


def _teleport(env, name: str, xy, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Stand object ``name`` at ``xy`` on the table with orientation ``quat``."""
    u = env.unwrapped
    scene = u.scene
    m = u.model
    adr = int(m.jnt_qposadr[m.body(name).jntadr[0]])
    vadr = int(m.jnt_dofadr[m.body(name).jntadr[0]])
    z = u.task.tracker.rest_pose[name][2]
    u.data.qpos[adr : adr + 7] = (xy[0], xy[1], z, *quat)
    u.data.qvel[vadr : vadr + 6] = 0.0
    mujoco.mj_forward(m, u.data)
    assert scene.object_position(name)[:2] == pytest.approx(np.asarray(xy), abs=1e-9)


def _settle(env, steps: int = 30):
    info = None
    for _ in range(steps):
        info = env.step(np.zeros(7))[-1]
    return info


@pytest.fixture(scope="module")
def placed_episode():
    """One expert episode (seed 2): its infos, phases and final env."""
    env = gym.make("JacoPlace-v0")
    expert = PlaceExpert(env.unwrapped.control_dt)
    obs, info = env.reset(seed=2)
    infos, phases = [info], []
    done = False
    while not done:
        action, _ = expert.predict(obs, deterministic=True)
        phases.append(expert.phase)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        done = terminated or truncated
    return env, infos, phases


def test_the_scene_is_the_pickups_for_the_same_seed_plus_a_spot():
    place, pickup = gym.make("JacoPlace-v0"), gym.make("JacoPickUp-v0")
    for seed in range(5):
        a, _ = place.reset(seed=seed)
        b, _ = pickup.reset(seed=seed)
        assert place.unwrapped.objects == pickup.unwrapped.objects
        for key in b:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        assert set(a) - set(b) == {"place_target"}


def test_the_spot_keeps_its_distances_is_reachable_and_marked():
    env = gym.make("JacoPlace-v0")
    u = env.unwrapped
    task = u.task
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        spot = obs["place_target"]
        np.testing.assert_array_equal(spot, info["place_target"])
        assert spot[2] == 0.0
        centres = [u.scene.object_position(n)[:2] for n in u.objects]
        assert np.linalg.norm(spot[:2] - centres[0]) >= task.spot_min_travel_m
        for c in centres[1:]:
            assert np.linalg.norm(spot[:2] - c) >= task.spot_clearance_m
        ws = u.scene.workspace
        assert ws.radius_range_m[0] <= np.hypot(*spot[:2]) <= ws.radius_range_m[1]
        np.testing.assert_allclose(task.place_pose, place_pose(obs["desired_goal"], spot))
        assert u.solve_ik(task.place_pose) is not None
        mark = u.data.site_xpos[u.model.site("place_target").id]
        np.testing.assert_allclose(mark[:2], spot[:2])


def test_an_object_stood_on_the_spot_with_the_hand_away_succeeds():
    env = gym.make("JacoPlace-v0")
    obs, _ = env.reset(seed=0)
    name = env.unwrapped.target_object
    _teleport(env, name, obs["place_target"][:2] + np.array([0.01, 0.0]))
    info = _settle(env)
    assert info["is_placed"] and info["is_released"] and info["is_success"]
    assert info["placement_error_m"] == pytest.approx(0.01, abs=3e-3)
    assert info["hand_clearance_m"] >= 0.05
    assert info["reward_success"] == 1.0


@pytest.mark.parametrize(
    ("offset_m", "tilt_deg", "why"),
    [(0.04, 0.0, "off the spot"), (0.0, 90.0, "lying on its side")],
)
def test_an_object_off_the_spot_or_tipped_over_fails(offset_m, tilt_deg, why):
    env = gym.make("JacoPlace-v0")
    obs, _ = env.reset(seed=0)
    name = env.unwrapped.target_object
    half = math.radians(tilt_deg) / 2
    _teleport(
        env,
        name,
        obs["place_target"][:2] + np.array([offset_m, 0.0]),
        (math.cos(half), math.sin(half), 0, 0),
    )
    info = _settle(env, 40)
    assert not info["is_placed"] and not info["is_success"], why
    if tilt_deg:
        assert info["object_tilt_rad"] > math.radians(10.0)
    else:
        assert info["placement_error_m"] > 0.03


def test_the_expert_places_the_object_in_phase_order(placed_episode):
    _, infos, phases = placed_episode
    last = infos[-1]
    assert last["is_success"] and last["is_placed"] and last["is_released"]
    assert last["placement_error_m"] < 0.03 and last["hand_clearance_m"] >= 0.05
    assert not last["object_dropped"] and last["objects_knocked_over"] == ()
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == ["approach", "close", "lift", "carry", "lower", "release", "withdraw"]
    assert set(phases) <= set(PLACE_PHASES)
    assert not any(info[k] for info in infos[1:] for k in VIOLATIONS)
    # The rule needed the hand clear: success came only in the withdraw.
    first = next(i for i, info in enumerate(infos) if info["is_success"])
    assert phases[first - 1] == "withdraw"
    assert not any(info["is_success"] for info in infos[:first])


def _expert_until(seed: int, phase: str):
    env = gym.make("JacoPlace-v0")
    expert = PlaceExpert(env.unwrapped.control_dt)
    obs, _ = env.reset(seed=seed)
    for _ in range(800):
        action, _ = expert.predict(obs, deterministic=True)
        if expert.phase == phase:
            return env, obs
        obs = env.step(action)[0]
    raise AssertionError(f"the expert never reached {phase}")


def test_an_object_let_go_in_the_carry_is_dropped_and_fails():
    env, _ = _expert_until(2, "carry")
    info = None
    for _ in range(60):
        info = env.step(np.r_[np.zeros(6), -1.0])[-1]
    assert info["object_dropped"] and not info["is_grasped"] and not info["is_success"]


def test_an_object_still_held_on_the_spot_fails():
    env, _ = _expert_until(2, "release")
    info = None
    for _ in range(40):  # keep closing the hand, the arm still
        info = env.step(np.r_[np.zeros(6), 1.0])[-1]
    assert info["is_placed"] or info["placement_error_m"] < 0.03
    assert not info["is_released"] and not info["is_success"]


def test_a_hand_left_around_the_released_object_fails():
    env, _ = _expert_until(2, "withdraw")
    info = _settle(env, 10)  # the hand open around the object, not drawn back
    assert info["is_released"] and info["is_placed"]
    assert info["hand_clearance_m"] < 0.05 and not info["is_success"]


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_compute_reward_equals_the_step_reward(reward_type):
    env = gym.make("JacoPlace-v0", reward_type=reward_type)
    _, rewards = compute_reward_matches_steps(env, PlaceExpert(env.unwrapped.control_dt), 2, 260)
    if reward_type == "dense":
        assert max(rewards) >= 1.0  # the success term came in


def test_the_joystick_envs_take_the_place_task():
    for env_id in ("JacoTeleop-v0", "JacoSharedAutonomy-v0"):
        env = gym.make(env_id, task="place", user="goal_directed")
        obs, info = env.reset(seed=0)
        assert env.unwrapped.task.name == "place"
        assert obs["place_target"].shape == (3,)
        info = env.step(np.zeros(7))[-1]
        for key in ("is_placed", "is_released", "placement_error_m", "object_tilt_rad"):
            assert key in info
        assert not info["is_success"]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"place_tolerance_m": -0.01}, "place_tolerance_m"),
        ({"clearance_m": 0.0}, "clearance_m"),
        ({"tilt_tolerance_deg": float("nan")}, "tilt_tolerance_deg"),
    ],
)
def test_bad_keywords_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("JacoPlace-v0", **kwargs)


def test_the_expert_rejects_observations_of_other_tasks():
    expert = PlaceExpert()
    obs, _ = gym.make("JacoPickUp-v0").reset(seed=0)
    with pytest.raises(KeyError, match="place_target"):
        expert.predict(obs)


def test_every_object_kind_can_be_the_goal():
    env = gym.make("JacoPlace-v0")
    for name in OBJECT_NAMES:
        obs, info = env.reset(seed=3, options={"goal_object": name})
        assert info["target_object"] == name
        assert np.isfinite(obs["place_target"]).all()


def test_the_tasks_benchmark_judges_each_target(tmp_path):
    from benchmarks import tasks

    argv = ["--task", "place", "--episodes", "2", "--seed", "2", "--workers", "1"]
    argv += ["--resamples", "50"]
    argv += ["--users", "goal_directed", "--policies", "teleop", "hindsight"]
    summary = tasks.main([*argv, "--out", str(tmp_path)])
    place = summary["tasks"]["place"]
    assert place["episodes"] == 2 and place["seeds"] == [2, 3]
    assert not [t for t in place["targets"] if t.get("not_measured")]
    assert [t["met"] for t in place["targets"][:4]] == [
        place["success_rate"] >= 0.95,
        place["knocked_over_episodes"] == 0,
        place["violation_steps"] == 0,
        place["teleop"]["success_rate"] >= 0.70,
    ]
    assert place["teleop"]["episodes"] == 2 and place["teleop"]["user"] == "goal_directed"
    assist = place["assist"]
    assert assist["best"] == {"goal_directed": {"best": "hindsight", "baseline": "teleop"}}
    cells = assist["cells"]
    success = cells["hindsight"]["goal_directed"]["success"]["mean"]
    effort = [cells[p]["goal_directed"]["user_effort_s"]["mean"] for p in ("teleop", "hindsight")]
    by_name = {t["target"]: t for t in place["targets"]}
    check = by_name["goal_directed hindsight: success >= 90 %"]
    assert check["value"] == success and check["met"] == (success >= 0.9)
    check = by_name["goal_directed hindsight: user effort >= 50 % lower than teleop"]
    assert check["value"] == pytest.approx(1 - effort[1] / effort[0])
    assert check["ci"][0] <= check["value"] <= check["ci"][1]
    violations = by_name["assisted episodes: 0 constraint violation steps"]
    assert violations["met"] == (violations["value"] == 0)
    rows = (tmp_path / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 + 2 + 2 * 2 and rows[0].startswith("task,mode,user,policy,seed")
    assert "| goal_directed | teleop | hindsight |" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "success_by_kind.png").stat().st_size > 0


def test_the_tasks_benchmark_lists_an_assistance_it_did_not_run(tmp_path):
    from benchmarks import tasks

    argv = ["--episodes", "1", "--no-assist", "--resamples", "20", "--out", str(tmp_path)]
    place = tasks.main(argv)["tasks"]["place"]
    unmeasured = [t for t in place["targets"] if t.get("not_measured")]
    assert len(unmeasured) == 1 and unmeasured[0]["met"] is None
    assert "not measured" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--users", "sleepy"], "unknown user model 'sleepy'"), (["--policies", "magic"], "magic")],
)
def test_the_tasks_benchmark_rejects_unknown_users_and_policies(argv, message, tmp_path):
    from benchmarks import tasks

    with pytest.raises(SystemExit, match=message):
        tasks.main([*argv, "--episodes", "1", "--out", str(tmp_path)])


def test_the_goal_directed_user_places_its_object_by_joystick():
    from policies.registry import POLICIES

    env = gym.make("JacoTeleop-v0", task="place", user="goal_directed", max_episode_steps=800)
    policy = POLICIES["teleop"].make(env.unwrapped.control_dt, task="place")
    obs, info = env.reset(seed=1)
    modes, start, done = [], True, False
    while not done:
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        modes.append(info["user_mode"])
        done = terminated or truncated
    assert info["is_success"] and not info["is_wrong_goal"]
    assert info["placement_error_m"] < 0.03 and info["hand_clearance_m"] >= 0.05
    # reach (1/2), close (3), carry and set down (1), open (3), withdraw (1)
    switches = [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] != m]
    assert switches[-4:] == [3, 1, 3, 1]
    assert not any(info[k] for k in VIOLATIONS)
