"""Bad-input probes (issue 24): every case gives a clear error that names the argument
or the entry, and leaves the simulation as it was. Silent today -> error; unclear
today -> an error naming the problem."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import jaco_env  # noqa: F401
from jaco_env import HOME_QPOS
from jaco_env.perception.calibration import CameraCalibration
from policies.learning.learned import load_policy
from policies.nmpc_expert import NMPCConfig
from policies.registry import POLICIES

NAN = float("nan")

ENV_KWARGS = [
    ("JacoReach-v0", {"home_noise_rad": 1e6}, "home_noise_rad"),
    ("JacoReach-v0", {"home_noise_rad": NAN}, "home_noise_rad"),
    ("JacoPickUp-v0", {"n_objects": 2.5}, "n_objects"),
    ("JacoSharedAutonomy-v0", {"n_goals": 2.5}, "n_goals"),
    ("JacoSharedAutonomy-v0", {"n_goals": True}, "n_goals"),
    ("JacoReach-v0", {"calibration_seed": 1.5}, "calibration_seed"),
    ("JacoReach-v0", {"success_position_m": -1}, "success_position_m"),
    ("JacoReach-v0", {"success_position_m": NAN}, "success_position_m"),
    ("JacoReach-v0", {"success_orientation_deg": NAN}, "success_orientation_deg"),
    ("JacoReach-v0", {"ground_height_m": NAN}, "ground_height_m"),
    ("JacoReach-v0", {"max_ee_speed_mps": 0.0}, "max_ee_speed_mps"),
    ("JacoReach-v0", {"orientation_weight": NAN}, "orientation_weight"),
    ("JacoReachPosition-v0", {"standoff_m": 100}, "standoff_m"),
    ("JacoReach-v0", {"perception_method": "bogus"}, "perception_method"),
    ("JacoReach-v0", {"width": 0, "height": 0}, "width"),
    ("JacoReach-v0", {"control_dt": NAN}, "control_dt"),
    ("JacoReach-v0", {"control_dt": -0.05}, "control_dt"),
]


@pytest.mark.parametrize(
    "env_id,kwargs,name", ENV_KWARGS, ids=[f"{e}-{n}" for e, _, n in ENV_KWARGS]
)
def test_bad_env_keywords_name_the_keyword(env_id, kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make(env_id, **kwargs)


CONFIG = [
    ({"home_gain_per_s": NAN}, "home_gain_per_s"),
    ({"slack_penalty": NAN}, "slack_penalty"),
    ({"slack_penalty": -1.0}, "slack_penalty"),
    ({"deceleration_factor": NAN}, "deceleration_factor"),
    ({"deceleration_factor": 2.0}, "deceleration_factor"),
    ({"horizon": 2.5}, "horizon"),
    ({"horizon": True}, "horizon"),
    ({"ts_s": NAN}, "ts_s"),
    ({"ee_speed_max_mps": float("inf")}, "ee_speed_max_mps"),
    ({"joint_low_rad": (NAN,) * 6}, r"joint_low_rad\[0\]"),
    ({"joint_velocity_limit_radps": -1.0}, "joint_velocity_limit_radps"),
    ({"obstacle_margin_m": NAN}, "obstacle_margin_m"),
]


@pytest.mark.parametrize("kwargs,name", CONFIG, ids=[n for _, n in CONFIG])
def test_bad_nmpc_config_names_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        NMPCConfig(**kwargs)


@pytest.fixture
def reach():
    env = gym.make("JacoReach-v0")
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize(
    "call,name",
    [
        (lambda r: r.set_state(np.array(HOME_QPOS), finger_qpos=NAN), "finger_qpos"),
        (lambda r: r.set_state(np.array(HOME_QPOS), finger_qpos=np.inf), "finger_qpos"),
        (lambda r: r.set_state(np.full(6, 1e6)), "qpos"),
        (lambda r: r.set_state(np.full(6, NAN)), "qpos"),
        (lambda r: r.set_state(np.array(HOME_QPOS), qvel=np.full(6, 1e9)), "qvel"),
    ],
    ids=["finger-nan", "finger-inf", "qpos-1e6", "qpos-nan", "qvel-1e9"],
)
def test_bad_robot_state_is_refused_and_the_simulation_untouched(reach, call, name):
    data = reach.unwrapped.data
    before = (data.qpos.copy(), data.qvel.copy(), data.ctrl.copy())
    with pytest.raises(ValueError, match=name):
        call(reach.unwrapped.robot)
    for a, b in zip(before, (data.qpos, data.qvel, data.ctrl), strict=True):
        np.testing.assert_array_equal(a, b)


def test_step_before_reset_says_so():
    env = gym.make("JacoSharedAutonomy-v0").unwrapped
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(np.zeros(7, dtype=np.float32))


def _obs(env_id, **kwargs):
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=0)
    return {k: np.array(v, dtype=float) for k, v in obs.items()}


def _with(obs, key, value):
    out = dict(obs)
    out[key] = value
    return out


@pytest.mark.parametrize(
    "policy,env_id,edit,error,name",
    [
        ("dagger_reach", "JacoReach-v0", lambda o: _with(o, "observation", o["observation"] * NAN),
         ValueError, "'observation'"),
        ("dagger_reach", "JacoReach-v0", lambda o: _with(o, "observation", o["observation"][:27]),
         ValueError, r"observation\['observation'\] must have shape \(28,\)"),
        ("dagger_reach", "JacoReach-v0", lambda o: {}, KeyError, "missing .'observation'"),
        ("dagger_assist", "JacoSharedAutonomy-v0",
         lambda o: _with(o, "candidate_goals", o["candidate_goals"] * NAN),
         ValueError, "'candidate_goals'"),
        ("sac_her_reach_position", "JacoReachPosition-v0",
         lambda o: _with(o, "desired_goal", o["desired_goal"] * NAN), ValueError, "desired_goal"),
        ("sac_her_reach_position", "JacoReachPosition-v0", lambda o: {}, KeyError,
         "missing .'achieved_goal'"),
    ],
    ids=["mlp-nan", "mlp-len27", "mlp-empty", "intent-nan-candidates", "sac-nan-goal",
         "sac-empty"],
)  # fmt: skip
def test_learned_policies_refuse_bad_observations_naming_the_entry(
    policy, env_id, edit, error, name
):
    obs = edit(_obs(env_id))
    with pytest.raises(error, match=name):
        load_policy(policy).predict(obs)


@pytest.mark.parametrize("rule", ["hindsight", "fixed", "cost_blend"])
def test_arbitration_refuses_nan_and_a_changing_number_of_candidates(rule):
    env = gym.make("JacoSharedAutonomy-v0", user="noisy")
    obs, _ = env.reset(seed=0)
    policy = POLICIES[rule].build(0.05)
    policy.predict(obs, episode_start=np.array([True]))
    with pytest.raises(ValueError, match="candidate_goals"):
        policy.predict(_with(obs, "candidate_goals", obs["candidate_goals"] * NAN))
    with pytest.raises(ValueError, match="candidate_goals changed from 3 to 2"):
        policy.predict(_with(obs, "candidate_goals", obs["candidate_goals"][:-7]))
    # a new episode may bring another number of candidates
    policy.predict(_with(obs, "candidate_goals", obs["candidate_goals"][:-7]), episode_start=True)


def test_a_user_command_with_two_modes_is_refused():
    env = gym.make("JacoSharedAutonomy-v0", user="noisy")
    obs, _ = env.reset(seed=0)
    cmd = np.array(obs["user_command"])
    from jaco_env.users.joystick import COMMAND_LAYOUT

    cmd[COMMAND_LAYOUT["mode_one_hot"]] = 1.0
    with pytest.raises(ValueError, match="several active modes"):
        POLICIES["teleop"].build(0.05).predict(_with(obs, "user_command", cmd))


def test_the_pickup_expert_refuses_a_nan_lift():
    from policies.assist.grasping import PickUpExpert

    obs = _obs("JacoPickUp-v0")
    with pytest.raises(ValueError, match="object_lift_m"):
        PickUpExpert().predict(_with(obs, "object_lift_m", np.array([NAN])))


@pytest.mark.parametrize(
    "content,problem",
    [
        ("{not json", "not JSON"),
        ("{}", "no 'base_from_link'"),
        (json.dumps({"base_from_link": [[1, 2], [3, 4]]}), "4 x 4"),
        (json.dumps({"base_from_link": np.full((4, 4), 1e400).tolist()}), "finite"),
        (json.dumps({"base_from_link": np.eye(4).tolist(), "method": "bogus"}), "method"),
    ],
    ids=["not-json", "empty", "2x2", "inf", "bad-method"],
)
def test_a_broken_calibration_file_is_named(tmp_path, content, problem):
    path = tmp_path / "calib.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=rf"calib\.json.*{problem}"):
        CameraCalibration.load(path)


@pytest.mark.parametrize(
    "edit,problem",
    [
        (lambda s: s.update(wrapper="bogus"), "unknown wrapper 'bogus'"),
        (lambda s: s.update(action_low=[0.0] * 3), "action_low and action_high"),
        (lambda s: s.update(action_low=s["action_high"]), "below action_high"),
    ],
    ids=["wrapper", "action-low-shape", "action-low-above"],
)
def test_a_broken_sidecar_is_named(tmp_path, edit, problem):
    import shutil

    from policies.learning.learned import shipped_checkpoint

    src = shipped_checkpoint("ppo_reach_position")
    shutil.copy(src, tmp_path / "m.zip")
    spec = json.loads(src.with_suffix(".json").read_text())
    edit(spec)
    (tmp_path / "m.json").write_text(json.dumps(spec))
    with pytest.raises(ValueError, match=rf"m\.json.*{problem}"):
        load_policy(tmp_path / "m.zip")


@pytest.mark.parametrize(
    "module,argv,flag",
    [
        ("reaching", ["--workers", "-1"], "--workers"),
        ("reaching", ["--episodes", "0"], "--episodes"),
        ("pickup", ["--episodes", "0"], "--episodes"),
        ("soak", ["--episodes", "-1"], "--episodes"),
        ("soak", ["--batch", "0"], "--batch"),
        ("soak", ["--minutes", "nan"], "--minutes"),
    ],
)
def test_bad_cli_numbers_are_refused_naming_the_flag(module, argv, flag, capsys):
    import importlib

    main = importlib.import_module(f"benchmarks.{module}").main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and flag in capsys.readouterr().err


@pytest.mark.parametrize(
    "scenario,problem",
    [
        ('{"env_id": "Bogus-v0"}', "keys"),
        (
            '{"env_id": "Bogus-v0", "env_kwargs": {"control_dt": 0.05}, "policy": "teleop", '
            '"seed": 0, "max_steps": 5}',
            "unknown env id 'Bogus-v0'",
        ),
        ("[1, 2", "not JSON"),
    ],
)
def test_a_bad_soak_replay_is_named(scenario, problem):
    from benchmarks.soak import main

    with pytest.raises((ValueError, SystemExit), match=problem):
        main(["--replay", scenario])
