"""The whole pick-up with users and policies: the NMPC expert picks up alone, the
simulated users close the hand in mode 3 and lift in mode 1, the assistance closes the
hand only when confident and around the predicted object, and the benchmark runs."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

from benchmarks import pickup as pickup_benchmark
from jaco_env.users import USER_MODELS, make_user
from jaco_env.users.core import UserView
from jaco_env.users.joystick import AXIS_LEFT, Mode
from policies.assist.arbitration import HindsightAssist
from policies.assist.grasping import PHASES, PickUpAssist, PickUpConfig, PickUpExpert
from policies.registry import POLICIES


def run(env, policy, seed: int, steps: int = 600) -> tuple[list[dict], list]:
    obs, info = env.reset(seed=seed)
    infos, start = [info], True
    for _ in range(steps):
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    return infos, obs


# -- the expert -------------------------------------------------------------------------
def test_the_expert_picks_up_the_goal_through_its_phases():
    env = gym.make("JacoPickUp-v0", terminate_on_success=True)
    expert = PickUpExpert(env.unwrapped.dt)
    infos, _ = run(env, expert, seed=3)
    last = infos[-1]
    assert last["is_success"] and last["objects_knocked_over"] == ()
    assert last["time_s"] < 8.0
    assert not any(i["violation_ground"] or i["violation_speed"] for i in infos)
    seen = list(dict.fromkeys(expert.phase_log))
    assert seen == list(PHASES[: len(seen)]) and "lift" in seen
    assert expert.last_record.phase in ("lift", "hold") and expert.last_record.attempt == 1
    assert expert.last_record.nmpc is expert.expert.last_record


def test_the_expert_checks_its_input():
    expert = PickUpExpert(0.05)
    with pytest.raises(KeyError, match="finger_contacts"):
        expert.predict({"observation": np.zeros(28), "desired_goal": np.zeros(7)})
    with pytest.raises(ValueError, match="control_dt"):
        PickUpExpert(0.1, expert=expert.expert)
    with pytest.raises(ValueError, match="lifted_m"):
        PickUpConfig(lifted_m=0.5)


# -- the users --------------------------------------------------------------------------
def _view(**kw) -> UserView:
    goal = np.array([0.3, -0.4, 0.1, 1.0, 0.0, 0.0, 0.0])
    base = dict(
        ee_pos=goal[:3].copy(),
        ee_rot=np.eye(3),
        ee_quat=goal[3:].copy(),
        finger_qpos=np.full(3, 0.7),
        mode=Mode.FINGERS,
        candidate_goals=goal[None],
        goal_index=0,
        time_s=5.0,
        grasp=True,
        task="pickup",
        lift_height_m=0.10,
    )
    return UserView(**{**base, **kw})


def test_a_user_closes_then_squeezes_then_switches_and_lifts():
    user = make_user("goal_directed")
    user.reset(np.random.default_rng(0), goal_index=0, n_goals=1, dt_s=0.05)
    assert user.act(_view()).axes[AXIS_LEFT] == 1.0  # at the goal: close the hand
    squeeze = [user.act(_view(held_lift_m=0.0)) for _ in range(6)]
    assert all(a.axes[AXIS_LEFT] == 1.0 for a in squeeze)  # 0.3 s more closing
    presses = [user.act(_view(held_lift_m=0.0)) for _ in range(20)]
    assert any(any(a.buttons) for a in presses)  # then a mode switch (after its pause)
    lift = user.act(_view(held_lift_m=0.02, mode=Mode.POSITION))
    assert lift.axes[np.argmax(np.abs(lift.axes))] != 0 and not any(lift.buttons)
    done = user.act(_view(held_lift_m=0.14, mode=Mode.POSITION))
    assert not np.any(done.axes)  # lifted: lets go of the stick


@pytest.mark.parametrize(("name", "seed"), [("goal_directed", 1), ("laggy", 0)])
def test_teleoperation_picks_the_object_up(name, seed):
    env = gym.make("JacoTeleop-v0", task="pickup", user=name, max_episode_steps=600)
    policy = POLICIES["teleop"].make(env.unwrapped.dt, task="pickup")
    infos, obs = run(env, policy, seed=seed)
    last = infos[-1]
    assert last["is_success"] and not last["is_wrong_goal"]
    assert last["object_lift_m"] >= 0.10 and last["is_grasped"]
    assert last["mode_switches"] >= 2  # to mode 3 and back to mode 1
    assert obs["candidate_contacts"].shape == (3,) and obs["candidate_lift_m"].shape == (1,)
    assert {"object_dropped", "objects_knocked_over", "lift_held_s"} <= set(last)


def test_the_reach_task_is_the_default_and_a_bad_task_is_named():
    env = gym.make("JacoTeleop-v0")
    assert env.unwrapped.task.name == "reach" and "candidate_contacts" not in env.observation_space
    with pytest.raises(ValueError, match="task"):
        gym.make("JacoTeleop-v0", task="juggle")
    with pytest.raises(ValueError, match="hold_time_s"):
        gym.make("JacoTeleop-v0", task="pickup", hold_time_s=-1.0)


# -- the assistance ------------------------------------------------------------------
def test_assisted_pickup_is_faster_and_closes_the_hand_for_the_user():
    env = gym.make("JacoSharedAutonomy-v0", task="pickup", max_episode_steps=600)
    policy = POLICIES["hindsight"].make(env.unwrapped.dt, task="pickup")
    infos, _ = run(env, policy, seed=0)
    last = infos[-1]
    assert last["is_success"] and not last["is_wrong_goal"] and last["time_s"] < 10.0
    # The user never needed mode 3: the assistance closed the hand.
    assert 3 not in {i["user_mode"] for i in infos}


def test_the_task_chooses_the_assistance_not_the_observation():
    from policies.assist.tasks import PickUpTaskAssist, ReachAssist, TaskAssist, task_assist
    from policies.blending import SharedAutonomyPolicy
    from policies.nmpc_expert import NMPCExpert

    assert isinstance(task_assist("pickup"), PickUpTaskAssist)
    assert isinstance(task_assist("reach"), ReachAssist)
    assert type(task_assist("a_new_task")) is ReachAssist  # no entry: the plain help
    with pytest.raises(TypeError, match="task name"):
        task_assist(None)
    assert type(POLICIES["hindsight"].make(0.05, task="pickup").task_assist) is PickUpTaskAssist
    assert type(POLICIES["hindsight"].make(0.05).task_assist) is ReachAssist
    none = SharedAutonomyPolicy(NMPCExpert(), HindsightAssist(), task="pickup", task_assist=False)
    assert type(none.task_assist) is TaskAssist
    # On a pick-up observation the reach assistance never closes the hand: what the
    # policy does is the task's choice, whatever keys the observation carries.
    env = gym.make("JacoSharedAutonomy-v0", task="pickup", max_episode_steps=600)
    reach_policy = POLICIES["hindsight"].make(env.unwrapped.dt, task="reach")
    infos, _ = run(env, reach_policy, seed=0)
    first = next((k for k, i in enumerate(infos) if i["is_grasped"]), len(infos) - 1)
    assert 3 in {i["user_mode"] for i in infos[: first + 1]}  # the user had to close it


def test_the_assistance_closes_only_when_confident_and_around_the_goal():
    assist = PickUpAssist()
    env = gym.make("JacoSharedAutonomy-v0", task="pickup").unwrapped
    obs, _ = env.reset(seed=0)
    from policies.core.observation import parse_observation

    parsed = parse_observation(obs)
    goals = parsed.goals
    at_goal = {**obs}
    state = obs["observation"].copy()
    state[15:18], state[18:22] = goals[1, :3], goals[1, 3:]
    at_goal["observation"] = state
    p = parse_observation(at_goal)
    sure, unsure = np.array([0.05, 0.9, 0.05]), np.array([0.3, 0.4, 0.3])
    assert assist.step(at_goal, p, sure, 1).finger_velocity > 0
    assert assist.step(at_goal, p, unsure, 1).finger_velocity == 0.0
    assert assist.step(obs, parsed, sure, 1).finger_velocity == 0.0  # hand far away
    held = {**at_goal, "candidate_contacts": np.array([0, 0, 0, 1, 1, 0, 0, 0, 0], float)}
    step = assist.step(held, p, sure, 1)
    assert step.lifting and step.goals[1, 2] == pytest.approx(goals[1, 2] + 0.15)


def test_the_assistance_opens_a_closed_empty_hand_near_the_goal():
    """A fist cannot take the object and the NMPC keeps it out, so with no finger
    command of the user the assistance opens a closed, empty hand near the goal."""
    import dataclasses

    from policies.assist.grasping import ready_hand
    from policies.core.observation import parse_observation
    from policies.nmpc.obstacles import GRASP_FINGERS_OPEN_RAD

    assist = PickUpAssist()
    env = gym.make("JacoSharedAutonomy-v0", task="pickup").unwrapped
    obs, _ = env.reset(seed=0)
    parsed = parse_observation(obs)
    goal = parsed.goals[1]
    near = dataclasses.replace(parsed, ee_pos=goal[:3] + np.array([0.0, 0.0, 0.1]))
    fist = dataclasses.replace(near, finger_qpos=np.full(3, 1.2))
    sure = np.array([0.05, 0.9, 0.05])
    assert assist.step(obs, fist, sure, 1).finger_velocity < 0  # opens
    assert assist.step(obs, near, sure, 1).finger_velocity == 0.0  # already open
    far = dataclasses.replace(fist, ee_pos=goal[:3] + np.array([0.0, 0.0, 0.4]))
    assert assist.step(obs, far, sure, 1).finger_velocity == 0.0  # not near the goal
    user_closes = dataclasses.replace(fist, finger_vel=0.5)
    assert assist.step(obs, user_closes, sure, 1).finger_velocity == 0.5  # the user wins
    held = {**obs, "candidate_contacts": np.array([0, 0, 0, 1, 1, 0, 0, 0, 0], float)}
    assert assist.step(held, fist, sure, 1).finger_velocity == 0.0  # it holds the object
    edge = dataclasses.replace(near, finger_qpos=np.full(3, GRASP_FINGERS_OPEN_RAD))
    assert ready_hand(edge, goal) == 0.0 and ready_hand(fist, goal, speed_radps=0.7) == -0.7


def test_the_robot_stays_with_the_object_the_hand_closes_on():
    """A goal switch of the belief while the fingers close around a candidate (no
    contact yet) would pull the hand through it: the robot's side keeps that one until
    the hand opens again."""
    import dataclasses

    from policies.core.observation import parse_observation

    assist = PickUpAssist()
    env = gym.make("JacoSharedAutonomy-v0", task="pickup").unwrapped
    obs, _ = env.reset(seed=0)
    parsed = parse_observation(obs)
    goal = parsed.goals[1]
    at = dataclasses.replace(parsed, ee_pos=goal[:3] + 0.01, ee_quat=goal[3:7])
    other = np.array([0.9, 0.05, 0.05])  # the belief has moved to candidate 0
    closing = dataclasses.replace(at, finger_qpos=np.full(3, 0.8))
    assert assist.step(obs, closing, other, 0).goal_index == 1
    open_hand = dataclasses.replace(at, finger_qpos=np.full(3, 0.3))
    assert assist.step(obs, open_hand, other, 0).goal_index == 0  # open: free to switch
    away = dataclasses.replace(closing, ee_pos=goal[:3] + np.array([0.0, 0.0, 0.08]))
    assert assist.step(obs, away, other, 0).goal_index == 0  # not at candidate 1


def test_the_arm_holds_still_while_the_assistance_grasps():
    """Once the assistance closes the hand (confident, at the grasp pose, no finger
    command of the user) the robot's side alone holds the arm still, at most
    ``grasp_hold_s``; the user's opening command ends it."""
    import dataclasses

    from policies.assist.grasping import PickUpAssistConfig
    from policies.blending import SharedAutonomyPolicy
    from policies.core.observation import parse_observation

    env = gym.make("JacoSharedAutonomy-v0", task="pickup").unwrapped
    obs, _ = env.reset(seed=0)
    parsed = parse_observation(obs)
    goal = parsed.goals[1]
    at = dataclasses.replace(parsed, ee_pos=goal[:3], ee_quat=goal[3:7])
    sure = np.array([0.05, 0.9, 0.05])
    assist = PickUpAssist(PickUpAssistConfig(grasp_hold_s=0.2), dt_s=0.05)
    steps = [assist.step(obs, at, sure, 1) for _ in range(6)]
    assert [s.grasping for s in steps] == [True] * 4 + [False] * 2  # 0.2 s of 0.05 s
    assert all(s.finger_velocity > 0 for s in steps)  # it keeps closing
    opening = dataclasses.replace(at, finger_vel=-0.5)
    assert not assist.step(obs, opening, sure, 1).grasping
    assert assist.step(obs, at, sure, 1).grasping  # a new grasp: the hold again

    # In the policy: the arm command is the hold, whatever the user's twist.
    policy, twin = (POLICIES["cost_blend"].make(0.05, task="pickup") for _ in range(2))
    step = policy.task_assist.step(obs, at, sure, 1)
    assert isinstance(policy, SharedAutonomyPolicy) and step.grasping
    pushed = dataclasses.replace(at, twist=np.array([0.2, 0.0, -0.2, 0.0, 0.0, 0.0]))
    a = policy._assisted_step(pushed, sure, step)
    np.testing.assert_allclose(a.joint_velocities, twin.robot.hold_still(at, goal), atol=1e-12)
    assert a.alpha == 0.0


def test_every_user_model_is_accepted_by_the_pickup_task():
    for name in USER_MODELS:
        env = gym.make("JacoSharedAutonomy-v0", task="pickup", user=name)
        obs, info = env.reset(seed=0)
        assert info["is_grasped"] is False and env.observation_space.contains(obs)


# -- the benchmark ----------------------------------------------------------------------
def test_the_pickup_benchmark_runs_and_checks_its_targets(tmp_path):
    args = [
        "--episodes", "1", "--users", "goal_directed", "--policies", "teleop", "hindsight",
        "--auto-per-kind", "1", "--workers", "1", "--no-plots", "--out", str(tmp_path),
    ]  # fmt: skip
    doc = pickup_benchmark.main(args)
    assert set(doc["autonomous"]) == {"bottle", "cup", "box", "can", "jar"}
    names = {c["target"] for c in doc["targets"]}
    assert "goal_directed teleop: success >= 80 %" in names
    assert any(n.startswith("goal_directed hindsight") for n in names)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["meta"]["policies"] == ["teleop", "hindsight"]
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 3  # header + 2 rows
    # Knocked over per policy, all users pooled, with a target for the autonomous
    # expert and each arbitration (not the teleoperation baselines).
    assert "hindsight: knocked over <= 2 % (all users)" in names
    assert "autonomous (JacoPickUp-v0): knocked over <= 2 % (all users)" in names
    assert not any(n.startswith("teleop: knocked") for n in names)
    assert set(doc["safety"]) == {"autonomous (JacoPickUp-v0)", "teleop", "hindsight"}
    assert doc["safety"]["autonomous (JacoPickUp-v0)"]["episodes"] == 5
    assert math.isnan(doc["safety"]["teleop"]["filter_intervention_share"]["mean"])
    report = (tmp_path / "report.md").read_text()
    assert "## Knocked over, violations and the safety filter per policy" in report


def test_the_pickup_benchmark_runs_every_policy_behind_the_safety_filter(tmp_path):
    args = [
        "--episodes", "1", "--users", "goal_directed", "--policies", "hindsight",
        "--auto-per-kind", "1", "--workers", "1", "--no-plots", "--safety-filter",
        "--out", str(tmp_path),
    ]  # fmt: skip
    doc = pickup_benchmark.main(args)
    for stats in doc["safety"].values():
        share = stats["filter_intervention_share"]["mean"]
        assert 0.0 <= share <= 1.0  # measured, not NaN
        assert stats["any_violation"]["mean"] == 0.0


def test_pooled_safety_counts_knock_overs_and_violations_per_policy():
    row = {"any_knocked_over": 0.0, "knocked_over": 0.0, "filter_intervention_share": 0.5}
    row.update(
        {k.replace("violation_", "violation_steps_"): 0.0 for k in pickup_benchmark.VIOLATIONS}
    )
    knocked = {**row, "policy": "fixed", "any_knocked_over": 1.0, "knocked_over": 2.0}
    rows = [{**row, "policy": "fixed"}] * 3 + [knocked]
    hit = {**row, "violation_steps_ground": 4.0}
    pooled = pickup_benchmark.pooled_safety([row, hit], rows, ["fixed"])
    assert pooled["fixed"]["any_knocked_over"]["mean"] == 0.25
    assert pooled["fixed"]["knocked_over"]["mean"] == 0.5
    assert pooled["autonomous (JacoPickUp-v0)"]["any_violation"]["mean"] == 0.5
    checks = pickup_benchmark.knock_targets(pooled)
    assert [(c["target"].split(":")[0], c["met"]) for c in checks] == [
        ("autonomous (JacoPickUp-v0)", True),
        ("fixed", False),
    ]


def test_a_user_holding_what_it_no_longer_wants_opens_the_hand():
    user = make_user("goal_directed")
    user.reset(np.random.default_rng(0), goal_index=0, n_goals=2, dt_s=0.05)
    goals = np.array([[0.3, -0.4, 0.1, 1, 0, 0, 0], [0.0, -0.5, 0.1, 1, 0, 0, 0]], float)
    view = _view(candidate_goals=goals, held_index=1, held_lift_m=0.01)
    assert user.act(view).axes[AXIS_LEFT] == -1.0  # mode 3, stick to open
    lift = user.act(_view(candidate_goals=goals, held_index=0, held_lift_m=0.01))
    assert lift.axes[AXIS_LEFT] == 1.0  # its own goal: squeeze, then lift


def test_an_opening_command_in_the_air_must_last_before_it_passes():
    env = gym.make("JacoSharedAutonomy-v0", task="pickup").unwrapped
    obs, _ = env.reset(seed=0)
    from policies.core.observation import parse_observation

    assist = PickUpAssist(dt_s=0.05)
    sure = np.array([0.05, 0.9, 0.05])
    held = {
        **obs,
        "candidate_contacts": np.array([0, 0, 0, 1, 1, 0, 0, 0, 0], float),
        "candidate_lift_m": np.array([0.0, 0.05, 0.0]),
        "user_command": obs["user_command"].copy(),
    }
    held["user_command"][6] = -1.0  # the finger velocity: open
    parsed = parse_observation(held)
    fingers = [assist.step(held, parsed, sure, 1).finger_velocity for _ in range(8)]
    assert fingers[:5] == [0.0] * 5 and fingers[5:] == [-1.0] * 3  # 0.3 s at 20 Hz
    on_table = {**held, "candidate_lift_m": np.zeros(3)}
    assist.reset()
    assert assist.step(on_table, parse_observation(on_table), sure, 1).finger_velocity == -1.0


def test_the_registry_gives_the_assistance_the_envs_control_period():
    """The soak and the person's viewer run at 10-100 Hz: the assistance's timers
    (release confirmation, grasp hold) count in the env's control period."""
    for dt in (0.01, 0.05, 0.1):
        assist = POLICIES["fixed"].make(dt, task="pickup").task_assist
        assert assist._confirm_steps == round(0.3 / dt)
        assert assist._hold_steps == round(2.5 / dt)


def test_a_baseline_without_success_makes_the_time_target_not_comparable():
    from benchmarks.pickup_report import count_met, user_targets

    def cell(success, time, effort):
        return {
            "success": {"mean": success},
            "wrong_goal": {"mean": 0.0},
            "time_to_success_s": {"mean": time},
            "user_effort_s": {"mean": effort},
        }

    summary = {
        "teleop": {"laggy": cell(0.0, float("nan"), 10.0)},
        "thesis_teleop": {"laggy": cell(0.0, float("nan"), 11.0)},
        "hindsight": {"laggy": cell(1.0, 8.0, 3.0)},
    }
    _, checks = user_targets(summary, ["laggy"], ["hindsight"])
    time = [c for c in checks if "time to success" in c["target"]]
    assert time[0]["met"] is None and "no successful episode" in time[0]["why"]
    assert count_met(checks) == (3, 3, 1)
