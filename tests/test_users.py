"""Simulated users: the registry, each model's behaviour on a synthetic view, seeding,
composition, and the mode-switching calibration against Herlant et al. (17.4 %)."""

from __future__ import annotations

import itertools
import pickle

import numpy as np
import pytest

from jaco_env.users import USER_MODELS, make_user, user_keywords
from jaco_env.users.joystick import JoystickInput, Mode
from jaco_env.users.models import (
    GoalDirectedParams,
    GoalDirectedUser,
    LaggyUser,
    NoisyUser,
    UserModel,
    UserView,
    powerlaw_noise,
    sample_vmf,
)

DT = 0.05
IDENTITY_QUAT = np.array([1.0, 0, 0, 0])


def _view(goal_pos=(0.1, 0.0, 0.0), goal_quat=IDENTITY_QUAT, mode=Mode.POSITION, n_goals=1):
    goals = np.tile(np.concatenate([goal_pos, goal_quat]), (n_goals, 1))
    goals[1:, 0] += np.arange(1, n_goals)  # other goals elsewhere
    return UserView(
        ee_pos=np.zeros(3),
        ee_rot=np.eye(3),
        ee_quat=IDENTITY_QUAT,
        finger_qpos=np.full(3, 0.2),
        mode=mode,
        candidate_goals=goals,
        goal_index=0,
        time_s=0.0,
    )


def _reset(user: UserModel, seed=0, n_goals=1) -> UserModel:
    user.reset(np.random.default_rng(seed), goal_index=0, n_goals=n_goals, dt_s=DT)
    return user


# -- registry ------------------------------------------------------------------------


@pytest.mark.parametrize("name", USER_MODELS)
def test_every_listed_model_builds_and_acts(name):
    user = _reset(make_user(name), n_goals=2)
    for _ in range(20):
        inp = user.act(_view(n_goals=2))
        assert isinstance(inp, JoystickInput)
    assert user.goal_index in (0, 1)
    pickle.loads(pickle.dumps(user))


def test_unknown_name_lists_valid_models():
    with pytest.raises(ValueError, match="valid models: goal_directed, noisy, laggy"):
        make_user("sleepy")
    with pytest.raises(ValueError, match="unknown user model 'drunk'"):
        make_user("laggy+drunk")
    with pytest.raises(ValueError, match="repeats"):
        make_user("noisy+noisy")


def test_unknown_keyword_lists_valid_ones():
    with pytest.raises(ValueError, match=r"unknown keyword.*'kappa'.*valid:.*noise_prob"):
        make_user("noisy", kappa=3.0)
    assert "lag_prob" in user_keywords("laggy+noisy")
    assert "switch_time_s" in user_keywords("laggy+noisy")


def test_bad_parameter_values_raise():
    with pytest.raises(ValueError, match="noise_prob"):
        make_user("noisy", noise_prob=1.5)
    with pytest.raises(ValueError, match="kappa"):
        make_user("direction_noise", kappa=0.0)


def test_plus_syntax_composes_outermost_first():
    user = make_user("laggy+noisy", lag_prob=0.3, noise_prob=0.2, switch_time_s=0.5)
    assert isinstance(user, LaggyUser) and isinstance(user.inner, NoisyUser)
    assert isinstance(user.inner.inner, GoalDirectedUser)
    assert user.params.lag_prob == 0.3 and user.inner.params.noise_prob == 0.2
    assert user.inner.inner.params.switch_time_s == 0.5


# -- the goal-directed user ------------------------------------------------------------


def test_goal_directed_pushes_towards_goal_in_joystick_axes():
    user = _reset(make_user("goal_directed"))
    # goal 10 cm along +X of the base = a full left push in mode 1
    np.testing.assert_allclose(user.act(_view((0.1, 0, 0))).axes, [1, 0, 0])
    # goal along -Y = forward push
    np.testing.assert_allclose(user.act(_view((0, -0.02, 0))).axes, [0, 0.2, 0], atol=1e-12)


def test_goal_directed_switches_modes_to_rotate_and_pays_time():
    user = _reset(GoalDirectedUser(GoalDirectedParams(switch_time_s=0.25)))
    yaw = 0.5  # rotation about the base z axis, beyond rotate_first_rad
    quat = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    inputs = [user.act(_view((0.1, 0, 0), quat)) for _ in range(6)]
    assert all(not np.any(i.axes) for i in inputs[:5]), "idle while deciding"
    assert user.is_switching
    assert inputs[5].buttons == (False, True), "right button to reach mode 2"
    inp = user.act(_view((0.1, 0, 0), quat, mode=Mode.ORIENTATION))
    # EE2 at the identity: x2 = z0 x z2 degenerate -> x0; base z = z2 -> twist axis
    assert inp.axes[2] > 0 and not user.is_switching


def _yaw(angle):
    return np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)])


def test_goal_directed_goes_on_with_a_switch_unless_the_error_passes_the_redo_threshold():
    p = GoalDirectedParams()
    user = _reset(GoalDirectedUser(p))
    rotated = p.orientation_done_rad - 0.01  # done rotating: switch to translate
    assert not np.any(user.act(_view((0.1, 0, 0), _yaw(rotated), Mode.ORIENTATION)).axes)
    assert user.is_switching
    # the arm drifts back over the done threshold during the pause: the user goes on
    # with the switch (it used to turn again and dither at the threshold)
    drift = (p.orientation_done_rad + p.orientation_redo_rad) / 2
    for _ in range(3):
        assert not np.any(user.act(_view((0.1, 0, 0), _yaw(drift), Mode.ORIENTATION)).axes)
        assert user.is_switching
    # past the redo threshold it turns again
    far = p.orientation_redo_rad + 0.02
    assert np.any(user.act(_view((0.1, 0, 0), _yaw(far), Mode.ORIENTATION)).axes)
    assert not user.is_switching
    # the pause, not interrupted, ends with the press to mode 1
    user = _reset(GoalDirectedUser(p))
    presses = [user.act(_view((0.1, 0, 0), _yaw(drift if i else rotated), Mode.ORIENTATION))
               for i in range(round(p.switch_time_s / DT) + 1)]  # fmt: skip
    assert all(not np.any(i.axes) and not any(i.buttons) for i in presses[:-1])
    assert any(presses[-1].buttons)


def test_goal_directed_closes_fingers_in_mode_3_when_grasping():
    user = _reset(make_user("goal_directed"))
    view = _view((0.0, 0, 0))
    view = UserView(**{**view.__dict__, "grasp": True})
    for _ in range(round(0.65 / DT)):
        assert not np.any(user.act(view).axes)
    assert user.act(view).buttons == (True, False)
    view = UserView(**{**view.__dict__, "mode": Mode.FINGERS})
    assert user.act(view).axes[0] == 1.0


def test_goal_directed_is_idle_at_the_goal_and_while_homing():
    user = _reset(make_user("goal_directed"))
    assert user.act(_view((0.001, 0, 0))) == JoystickInput()
    view = UserView(**{**_view().__dict__, "homing": True})
    assert user.act(view) == JoystickInput()


# -- degraded users -------------------------------------------------------------------


def _inputs(name, n=400, seed=0, **kwargs):
    user = _reset(make_user(name, **kwargs), seed=seed, n_goals=3)
    view = _view((0.1, 0, 0), n_goals=3)
    return user, [user.act(view) for _ in range(n)]


def test_same_generator_seed_same_inputs():
    for name in USER_MODELS:
        _, a = _inputs(name, n=50, seed=4)
        _, b = _inputs(name, n=50, seed=4)
        assert a == b, name


def test_noisy_user_replaces_input_with_probability_p():
    _, inputs = _inputs("noisy", noise_prob=0.5)
    clean = np.array([np.allclose(i.axes, [1, 0, 0]) for i in inputs])
    assert 0.4 < 1 - clean.mean() < 0.6


def test_laggy_user_repeats_previous_input_with_probability_p():
    user = _reset(make_user("laggy", lag_prob=0.8))
    # a moving goal makes every fresh input different
    inputs = [user.act(_view((0.01 + 1e-4 * k, 0, 0))) for k in range(400)]
    repeats = np.mean([a == b for a, b in itertools.pairwise(inputs)])
    assert 0.72 < repeats < 0.88


def test_direction_noise_keeps_magnitude_and_spreads_direction():
    _, inputs = _inputs("direction_noise", kappa=20.0, dropout_prob=0.0)
    axes = np.array([i.axes for i in inputs])
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-9)
    angle = np.degrees(np.arccos(np.clip(axes[:, 0], -1, 1)))
    assert 8 < np.sqrt(np.mean(angle**2)) < 20  # vMF kappa 20: ~13 deg rms
    _, inputs = _inputs("direction_noise", dropout_prob=0.1, dropout_duration_s=0.5)
    dropped = np.mean([not np.any(i.axes) for i in inputs])
    assert 0.2 < dropped < 0.6


def test_vmf_sampler_concentration():
    rng = np.random.default_rng(0)
    mu = np.array([0.0, 0.0, 1.0])
    for kappa in (5.0, 50.0):
        s = np.array([sample_vmf(rng, mu, kappa) for _ in range(2000)])
        np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0)
        # E[cos] = coth(kappa) - 1/kappa for the 3-D vMF
        assert s[:, 2].mean() == pytest.approx(1 / np.tanh(kappa) - 1 / kappa, abs=0.01)


def test_coloured_noise_is_correlated_by_exponent():
    rng = np.random.default_rng(0)
    for exponent, lo, hi in ((0.0, -0.1, 0.1), (1.0, 0.4, 0.95), (2.0, 0.95, 1.0)):
        x = powerlaw_noise(rng, exponent, 4096, 1)[:, 0]
        lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
        assert lo < lag1 < hi, (exponent, lag1)
    _, inputs = _inputs("coloured_noise", noise_std=0.2)
    assert np.std([i.axes[1] for i in inputs]) == pytest.approx(0.2, rel=0.3)


def test_boltzmann_temperature_controls_rationality():
    _, greedy = _inputs("boltzmann", temperature=0.0)
    assert all(np.allclose(i.axes, [1, 0, 0]) for i in greedy)
    _, warm = _inputs("boltzmann", temperature=0.3)
    _, hot = _inputs("boltzmann", temperature=100.0)

    def optimal(inputs):
        return np.mean([np.allclose(i.axes, [1, 0, 0]) for i in inputs])

    assert 1.0 > optimal(warm) > optimal(hot) > 0.0


def test_goal_switching_user_changes_its_goal_index():
    user, _ = _inputs("goal_switching", goal_switch_rate_per_s=2.0, max_goal_switches=1)
    assert user.goal_index in (1, 2) and user.n_goal_switches == 1
    user, _ = _inputs("goal_switching", goal_switch_rate_per_s=0.0)
    assert user.goal_index == 0
    # with one candidate there is nothing to switch to
    one = _reset(make_user("goal_switching", goal_switch_rate_per_s=100.0), n_goals=1)
    one.act(_view())
    assert one.goal_index == 0
    # never while the hand holds an object (pick-up): the switch waits for the release
    sure = _reset(make_user("goal_switching", goal_switch_rate_per_s=1e6), n_goals=3)
    holding = UserView(**{**_view(n_goals=3).__dict__, "task": "pickup", "held_index": 0})
    for _ in range(20):
        sure.act(holding)
    assert sure.goal_index == 0 and sure.n_goal_switches == 0
    sure.act(_view(n_goals=3))
    assert sure.goal_index in (1, 2)


# -- calibration -----------------------------------------------------------------------


def test_switching_time_is_15_to_20_percent_of_an_orienting_reach():
    """Herlant et al. 2016: able-bodied Jaco users spend 17.4 % of task time switching
    modes. Seeded JacoTeleop-v0 reaches (all need a change of yaw) with the reference
    teleoperation policy."""
    from jaco_env.envs.teleop import JacoTeleopEnv
    from policies.teleop import TeleopPolicy

    env, policy = JacoTeleopEnv(), TeleopPolicy()
    fractions = []
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        assert info["orientation_error_rad"] > 0.2, "the reach needs a rotation"
        for _ in range(400):
            obs, _, terminated, _, info = env.step(policy.predict(obs)[0])
            if terminated:
                break
        assert info["is_success"] and info["mode_switches"] >= 2
        fractions.append(info["user_switch_time_s"] / info["time_s"])
    assert 0.15 <= np.mean(fractions) <= 0.20, fractions
