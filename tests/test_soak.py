"""The soak: its adversarial users keep to the joystick's contract, its counters see
what they are meant to see, and the short soak over every env and policy finds no
exception, no NMPC-policy violation, no nondeterministic episode and no leak."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import jaco_env
from benchmarks import soak
from benchmarks.soak_report import memory_figures
from jaco_env.users import JoystickInput, UserView
from jaco_env.users.joystick import Mode


def _view() -> UserView:
    goal = np.array([0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])
    return UserView(
        ee_pos=np.zeros(3),
        ee_rot=np.eye(3),
        ee_quat=np.array([1.0, 0, 0, 0]),
        finger_qpos=np.zeros(3),
        mode=Mode(1),
        candidate_goals=goal[None],
        goal_index=0,
        time_s=0.0,
    )


@pytest.mark.parametrize("name", sorted(soak.ADVERSARIES))
def test_adversaries_are_seeded_users_with_valid_inputs(name):
    def inputs(seed):
        user = soak.ADVERSARIES[name]()
        user.reset(np.random.default_rng(seed), goal_index=2, n_goals=3, dt_s=0.05)
        assert user.goal_index == 2
        return [user.act(_view()) for _ in range(200)]

    first = inputs(0)
    assert all(isinstance(x, JoystickInput) and np.isfinite(x.axes).all() for x in first)
    assert all(np.abs(x.axes).max() <= 1.0 for x in first)
    assert first == inputs(0)  # the env's generator is the only source of randomness
    both = sum(x.buttons == (True, True) for x in first)
    presses = sum(any(x.buttons) for x in first)
    if name == "BothButtonsUser":
        assert both > 0
    if name == "ModeThrashUser":
        assert presses >= 200 // 6 and both == 0  # a press every 1-3 steps
    if name == "ExtremeInputUser":  # full deflection, subnormals and the tolerance edge
        values = np.abs(np.concatenate([x.axes for x in first]))
        assert (values == 1.0).any() and ((values > 0) & (values < 1e-300)).any()


def test_random_actions_repeat_from_the_same_start():
    env = gym.make("JacoReach-v0")
    policy = soak.RandomActions(env.action_space)
    obs, _ = env.reset(seed=1)
    run = [policy.predict(obs, episode_start=np.array([k == 0]))[0] for k in range(30)]
    again = [policy.predict(obs, episode_start=np.array([k == 0]))[0] for k in range(30)]
    np.testing.assert_array_equal(run, again)
    assert len({a.tobytes() for a in run}) > 1


class _Speeding:
    """Turns joints 1-3 at their full speed: the EE leaves the speed limit behind."""

    def __init__(self, space, fail_at=None):
        self.high, self.fail_at, self.t = space.high, fail_at, 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.t += 1
        if self.t == self.fail_at:
            raise FloatingPointError("boom")
        return np.where(np.arange(7) < 3, self.high, 0.0).astype(np.float32), state


def test_the_counters_see_violations_exceptions_and_nondeterminism():
    env = gym.make("JacoReach-v0")
    tally, scenario = soak.Tally(), {"policy": "speeding", "seed": 3}
    first = soak.run_episode(env, _Speeding(env.action_space), 3, 60, tally, scenario)
    assert tally.steps["speeding"] == 60 and tally.episodes["speeding"] == 1
    assert tally.violation_episodes["speeding"]["speed"] == 1
    assert tally.worst_speed["speeding"][0] > 0.4 * 1.02
    assert (
        soak.run_episode(env, _Speeding(env.action_space), 3, 60, soak.Tally(), scenario) == first
    )
    other = soak.run_episode(env, _Speeding(env.action_space), 4, 60, soak.Tally(), scenario)
    assert other != first  # the hash is the trajectory's
    for _ in range(2):
        try:
            soak.run_episode(env, _Speeding(env.action_space, 5), 3, 60, tally, scenario)
        except FloatingPointError as exc:
            soak.record_exception(tally, exc, scenario)
    ((key, entry),) = tally.exceptions.items()
    assert key.startswith("FloatingPointError: boom @ ") and "test_soak.py" in key
    assert (
        entry["count"] == 2 and entry["scenario"] == scenario and "Traceback" in entry["traceback"]
    )


def test_memory_figure():
    """Judged on the memory in use (the third entry); the raw RSS beside it."""
    samples = [
        (s, 150.0 + s / 100, 100.0 + (20.0 if s < 100 else 0.0) + s / 1000)
        for s in range(0, 1001, 50)
    ]
    m = memory_figures(samples)
    assert m["warmup_steps"] == 100 and m["rss_warm_mb"] == pytest.approx(100.1)
    assert m["growth"] == pytest.approx((101.0 - 100.1) / 100.1)
    assert m["raw_growth"] == pytest.approx((160.0 - 151.0) / 151.0)


def test_the_warm_cache_holds_every_key_the_campaign_draws():
    """Every (policy, control period, task) a drawn batch can ask for is prebuilt."""
    policies = soak.soak_policies()
    built = []
    fake = [
        dataclasses.replace(p, build=lambda dt, space, task, n=p.name: built.append(n) or n)
        for p in policies
    ]
    cache: dict = {}
    soak.warm_policy_cache(fake, cache)
    rng = np.random.default_rng(0)
    for _ in range(300):
        base, fits = soak.draw_batch(rng, fake)
        env = soak.make_env(base)
        task = env.unwrapped.task.name
        env.close()
        for p in fits:
            assert (p.name, base["env_kwargs"]["control_dt"], task) in cache


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    return soak.main(["--quick", "--out", str(tmp_path_factory.mktemp("soak"))])


def test_quick_soak_finds_nothing(quick):
    goals = quick["goals"]
    assert goals["exceptions == 0"], list(quick["exceptions"])
    assert goals["NMPC-policy violation episodes == 0"], quick["examples"]
    assert goals["nondeterministic episodes == 0"], quick["nondeterministic"]
    assert goals["no descriptor or renderer leak"], quick["creations"]
    c, f = quick["campaign"], quick["creations"]
    assert c["episodes"] == 120 and c["reruns"] >= 40 and c["steps"] >= 120 * 10
    assert f["created"] == 50 and f["fd_leak"] <= 0 and f["renderers_end"] == 0
    # Every policy ran; the NMPC-driven ones reported their solver statuses.
    names = {p.name for p in soak.soak_policies()}
    assert set(quick["policies"]) == names
    for name, p in quick["policies"].items():
        assert p["episodes"] > 0
        assert (sum(p["nmpc_status"].values()) > 0) == p["nmpc_driven"], name


def test_every_env_ran_with_random_settings():
    rng = np.random.default_rng(0)
    policies = soak.soak_policies()
    draws = [soak.draw_batch(rng, policies) for _ in range(200)]
    assert {d[0]["env_id"] for d in draws} == set(jaco_env.ENV_IDS)
    kw = [d[0]["env_kwargs"] for d in draws]
    assert {k["control_dt"] for k in kw} == set(soak.CONTROL_DTS_S)
    counts = {k.get("n_goals", k.get("n_objects")) for k in kw}
    assert counts == {1, 2, 3, 4, 5, None}  # None: the drawer, no object in play
    for d in draws:  # each env within its own limit of objects
        limit = soak.MAX_OBJECTS.get(d[0]["env_id"], 5)
        assert d[0]["env_kwargs"].get("n_objects", 0) <= limit
    assert {k["user"] for k in kw if "user" in k} == set(soak.ADVERSARIES)
    for scenario, fits in draws:
        assert fits and all(scenario["env_id"] in p.envs for p in fits)
        if not scenario["env_kwargs"].get("reveal_goal", True):
            assert not any(p.oracle for p in fits)


def test_the_bad_input_probes_tell_clear_from_silent():
    from benchmarks.soak_probes import run_probe

    env = gym.make("JacoReach-v0")
    obs, _ = env.reset(seed=0)

    class Accepts:
        def predict(self, observation, **_):
            return np.zeros(7, dtype=np.float32), None

    assert run_probe("nan_state_to_policy", env, Accepts(), obs)[0] == "silent"
    for kind in ("nan_action", "short_action", "nan_joint_state"):
        outcome, detail = run_probe(kind, env, Accepts(), obs)
        assert outcome == "clear", detail


def test_quick_soak_probes_are_all_clear(quick):
    assert quick["probes"] and all(k.endswith(" clear") for k in quick["probes"]), quick["probes"]
    assert quick["goals"]["bad-input probes: every one a clear error, state untouched"]
