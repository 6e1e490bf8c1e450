"""A person at the controls: the overlay's texts and markers, the default camera's
framing, the session's keys, the recorder (the benchmark's row and the imitation
dataset), the reference policy's homing, and the viewer itself under a virtual
display (Xvfb), driven with xdotool."""

from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from benchmarks.reaching_episode import run_episode
from jaco_env.kinematics import jacobian
from jaco_env.robot import STATE_LAYOUT, home_error
from jaco_env.users.adapters import KEY_UP, KEYBOARD_HELP, KeyboardAdapter, PersonUser
from jaco_env.users.joystick import COMMAND_LAYOUT, JoystickCommand, JoystickInput, Mode
from policies.core.homing import HOMING_EE_ANGULAR_SPEED_RADPS, HOMING_EE_SPEED_MPS
from policies.learning.dataset import ExpertDataset
from policies.teleop import TeleopPolicy, scale_to_limits
from policies.teleop.camera import apply_framing, frame_points, project, scene_points
from policies.teleop.overlay import (
    CANDIDATE_RGBA,
    GOAL_RGBA,
    GUESS_RGBA,
    OverlayView,
    draw_markers,
    outcome_of,
    overlay_texts,
    overlay_view,
    scene_markers,
)
from policies.teleop.recorder import EpisodeRecorder
from policies.teleop.session import ASSISTS, build_assist, run_session
from policies.teleop.viewer import KEY_F1, KEY_SLASH, SessionKeys
from policies.trace import episode_metrics

REPO = Path(__file__).resolve().parents[1]
GRID = mujoco.mjtGridPos


def _command(mode=Mode.POSITION, axes=(0.0, 1.0, 0.0), twist=(0.0, -0.2, 0, 0, 0, 0), home=False):
    return JoystickCommand(
        twist=np.array(twist, dtype=float),
        finger_vel=0.0,
        mode=mode,
        home_request=home,
        axes=np.array(axes, dtype=float),
        buttons=(False, True),
    )


def _view(**kw) -> OverlayView:
    goals = np.array([[0.3, -0.5, 0.1, 1, 0, 0, 0], [-0.2, -0.6, 0.08, 1, 0, 0, 0]], dtype=float)
    args = dict(
        command=_command(),
        time_s=3.25,
        limit_s=20.0,
        episode=2,
        objects=("cup", "box"),
        goals=goals,
        goal_index=1,
        ee_pos=np.array([0.2, -0.26, 0.5]),
        tolerance_m=0.02,
    )
    args.update(kw)
    return OverlayView(**args)


# -- overlay --------------------------------------------------------------------------


def test_overlay_texts_show_mode_stick_buttons_goal_time_and_status():
    texts = overlay_texts(_view())
    assert len(texts) == 2  # status block and hint line; no help until asked
    _, pos, labels, values = texts[0]
    assert pos == int(GRID.mjGRID_TOPLEFT)
    assert labels.split("\n") == ["Mode", "Stick", "Buttons", "Goal", "Time", "Status", "Safety"]
    lines = values.split("\n")
    assert lines[0].startswith("1 linear")
    assert lines[1] == "forward +1.00  left +0.00  twist +0.00"
    assert lines[2] == "left -   right ON"
    assert lines[3].startswith("box")
    assert lines[4] == "3.2 s of 20 s   episode 2"
    assert lines[5] == "driving"
    assert "? or F1" in texts[1][2]
    angular = overlay_texts(_view(command=_command(Mode.ORIENTATION)))[0][3]
    assert angular.startswith("2 angular")
    homing = overlay_texts(_view(command=_command(home=True)))[0][3]
    assert homing.split("\n")[5] == "going home (wait)"
    assert lines[6].startswith("OFF")  # no filter record: the session runs without it


def test_overlay_says_what_the_safety_filter_corrected():
    passed = {"intervened": False, "change_radps": 0.0, "active": [], "soft_fallback": False}
    assert overlay_texts(_view(safety=passed))[0][3].split("\n")[6] == "on, your command passes"
    hit = {**passed, "intervened": True, "change_radps": 0.5, "active": ["ground", "obstacle"]}
    line = overlay_texts(_view(safety=hit))[0][3].split("\n")[6]
    assert line == "CORRECTED 0.50 rad/s: ground, obstacle"
    soft = overlay_texts(_view(safety={**hit, "soft_fallback": True}))[0][3].split("\n")[6]
    assert soft.endswith("(soft fallback)")


def test_the_session_drives_behind_the_safety_filter_by_default_and_records_its_command(
    tmp_path,
):
    from policies.safety import SafetyFilterWrapper
    from policies.teleop.session import applied_action, parse_args

    assert parse_args([]).safety_filter and not parse_args(["--no-safety-filter"]).safety_filter

    class Down(TeleopPolicy):
        """The person pushes the hand down into the table at full speed."""

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            qdot = np.linalg.solve(jacobian(observation["observation"][:6]), [0, 0, -0.3, 0, 0, 0])
            return np.append(qdot, 0.0).astype(np.float32), None

    env = SafetyFilterWrapper(_person_env(steps=100, env_id="JacoTeleop-v0"))
    recorder = EpisodeRecorder(tmp_path, env, policy="teleop_dls", user="person:script")
    shown = []

    class Overlay:
        def show(self, env, obs, info, record, episode, outcome):
            shown.append(overlay_view(env, obs, info, record).safety)

    run_session(
        env, Down(), _Viewer(), 1, realtime=False, seed=3, recorder=recorder, overlay=Overlay()
    )
    assert shown[0] is None and all(s is not None for s in shown[1:])
    assert any(s["intervened"] and "ground" in s["active"] for s in shown[1:])
    data = ExpertDataset.load(tmp_path / "episode_0000.npz")
    ee_z = data.obs["observation"][:, STATE_LAYOUT["ee_pos"]][:, 2]
    assert ee_z.min() >= env.unwrapped.ground_height_m  # the ground held
    # The recorded actions are the applied (filtered) ones, not the person's.
    commands = np.array([s["command"] for s in shown[1:]])
    np.testing.assert_allclose(data.actions[:, :6], commands, atol=1e-6)
    info = {"safety_filter": {"command": [0.1] * 6}}
    np.testing.assert_allclose(applied_action(np.arange(7.0), info), [0.1] * 6 + [6.0])
    np.testing.assert_allclose(applied_action(np.arange(7.0), {}), np.arange(7.0))


@pytest.mark.parametrize(
    ("outcome", "status"),
    [("success", "SUCCESS in 3.2 s"), ("wrong goal", "WRONG GOAL"), ("time out", "TIME OUT")],
)
def test_overlay_status_shows_the_outcome(outcome, status):
    assert overlay_texts(_view(outcome=outcome))[0][3].split("\n")[5].startswith(status)


def test_overlay_outcome_of_a_step():
    assert outcome_of({"is_success": True}, True, False) == "success"
    assert outcome_of({"is_success": False, "is_wrong_goal": True}, True, False) == "wrong goal"
    assert outcome_of({"is_success": False, "is_wrong_goal": False}, False, True) == "time out"
    assert outcome_of({"is_success": False}, False, False) is None


def test_overlay_shows_the_assistants_alpha_and_belief():
    view = _view(assist="hindsight", alpha=0.3, belief=np.array([0.25, 0.75]), predicted_goal=1)
    labels, values = overlay_texts(view)[0][2:]
    rows = dict(zip(labels.split("\n"), values.split("\n"), strict=True))
    assert rows["Assistant"] == "hindsight"
    assert rows["alpha"] == "0.30 (your share)"
    assert rows["Belief"] == "box 75%  cup 25%"  # most likely first


def test_key_help_lists_every_key_and_moves_out_of_the_viewers_help():
    keys = KeyboardAdapter()
    shown = SessionKeys(keys)
    view = _view()
    assert not shown.show_help
    shown(KEY_SLASH)  # "?" (or "/")
    texts = overlay_texts(view, shown.show_help, shown.viewer_help)
    assert len(texts) == 3 and texts[2][1] == int(GRID.mjGRID_BOTTOMRIGHT)
    for key, meaning in KEYBOARD_HELP:
        assert key in texts[2][2] and meaning in texts[2][3]
    shown(KEY_SLASH)
    assert not shown.show_help
    assert len(overlay_texts(view, shown.show_help, shown.viewer_help)) == 2
    shown(KEY_F1)  # the viewer shows its own help top left too: the status goes right
    assert shown.show_help and shown.viewer_help
    assert overlay_texts(view, shown.show_help, shown.viewer_help)[0][1] == int(
        GRID.mjGRID_TOPRIGHT
    )
    assert "Stick" in overlay_texts(view, device="gamepad", show_help=True)[2][2]


def test_session_keys_forward_the_stick_and_undo_the_viewers_toggles():
    keyboard = KeyboardAdapter(hold_s=1e9)
    keys = SessionKeys(keyboard)
    opt = mujoco.MjvOption()
    flags, groups = np.array(opt.flags), np.array(opt.geomgroup)
    keys.watch(opt)
    for code in (ord("Q"), ord("Z"), ord("X"), ord("H"), ord("C"), KEY_UP):
        opt.flags[:] = 1 - flags  # what the viewer's own shortcut did first
        opt.geomgroup[:] = 0
        keys(code)
        np.testing.assert_array_equal(opt.flags, flags)
        np.testing.assert_array_equal(opt.geomgroup, groups)
    assert keyboard.poll().axes[1] == 1.0  # the up arrow reached the adapter
    opt.flags[:] = 1 - flags
    keys(ord("T"))  # not a session key: the viewer's toggle stays
    np.testing.assert_array_equal(opt.flags, 1 - flags)


def test_scene_markers_highlight_goal_guess_and_the_stick():
    view = _view(belief=np.array([0.6, 0.4]), predicted_goal=0)
    markers = scene_markers(view)
    discs = [m for m in markers if m.kind == "disc"]
    assert [d.rgba for d in discs] == [GUESS_RGBA, GOAL_RGBA]
    labels = [m.label for m in markers if m.label]
    assert labels == ["cup 60%", "GOAL box 40%"]
    stick = markers[-1]
    assert stick.kind == "arrow" and stick.pos == tuple(view.ee_pos)
    np.testing.assert_allclose(np.subtract(stick.to, stick.pos), [0.0, -0.12, 0.0])
    plain = scene_markers(_view(command=_command(axes=(0, 0, 0), twist=(0,) * 6)))
    assert [m.rgba for m in plain if m.kind == "disc"] == [CANDIDATE_RGBA, GOAL_RGBA]
    assert len(plain) == len(markers) - 1  # no stick arrow at rest
    fingers = scene_markers(_view(command=_command(Mode.FINGERS)))
    assert len(fingers) == len(plain)
    scn = mujoco.MjvScene(mujoco.MjModel.from_xml_string("<mujoco/>"), 50)
    draw_markers(scn, markers)
    assert scn.ngeom == len(markers)
    assert scn.geoms[3].label == "cup 60%"


class _Script:
    """A scripted joystick: forward for ``n_forward`` polls, then left, then rest."""

    def __init__(self, n_forward=15, n_left=10):
        self.n, self.n_forward, self.n_left = 0, n_forward, n_left

    def poll(self) -> JoystickInput:
        self.n += 1
        if self.n <= self.n_forward:
            return JoystickInput(np.array([0.0, 1.0, 0.0]))
        if self.n <= self.n_forward + self.n_left:
            return JoystickInput(np.array([1.0, 0.0, 0.0]))
        return JoystickInput()


def _person_env(steps=30, env_id="JacoSharedAutonomy-v0", **kw):
    return gym.make(env_id, user=PersonUser(_Script()), max_episode_steps=steps, **kw)


def test_overlay_view_reads_the_env_command_and_record():
    env = _person_env()
    obs, info = env.reset(seed=4)
    view = overlay_view(env, obs, info, episode=3, assist="none")
    base = env.unwrapped
    assert view.objects == tuple(base.objects) and len(view.goals) == base.n_goals
    assert view.goal_index == info["true_goal_index"] and view.limit_s == pytest.approx(1.5)
    np.testing.assert_allclose(view.ee_pos, base.robot.ee_pos)
    assert view.command.axes[1] == 1.0 and view.belief is None
    policy = build_assist("none", base.control_dt)
    obs, _, _, _, info = env.step(policy.predict(obs)[0])

    class Record:
        alpha, belief, predicted_goal = 0.5, np.array([0.2, 0.3, 0.5]), 2

    view = overlay_view(env, obs, info, Record(), assist="fixed")
    assert view.alpha == 0.5 and view.predicted_goal == 2 and view.time_s == pytest.approx(0.05)


# -- camera ---------------------------------------------------------------------------


def _inside(points, cam, aspect):
    """Whether MuJoCo's own free camera (``mjv_updateScene``) sees every point."""
    pos = 0.5 * (np.array(cam[0].pos) + np.array(cam[1].pos))  # the two eyes' midpoint
    forward, up = np.array(cam[0].forward), np.array(cam[0].up)
    right = np.cross(forward, up)
    half = cam[0].frustum_top / cam[0].frustum_near
    rel = np.atleast_2d(points) - pos
    depth = rel @ forward
    x, y = (rel @ right) / (depth * half), (rel @ up) / (depth * half)
    return bool(np.all(depth > 0) and np.all(np.abs(x) <= aspect) and np.all(np.abs(y) <= 1.0))


@pytest.mark.parametrize("aspect", [1.6, 1.0])
def test_default_camera_frames_the_arm_base_the_table_and_every_placed_object(aspect):
    env = gym.make("JacoSharedAutonomy-v0", n_goals=5)
    base = env.unwrapped
    model = base.model
    fovy = model.vis.global_.fovy
    framing = frame_points(scene_points(model), fovy, aspect, -120.0, -45.0)
    cam, opt, pert = mujoco.MjvCamera(), mujoco.MjvOption(), mujoco.MjvPerturb()
    apply_framing(cam, framing)
    scn = mujoco.MjvScene(model, 2000)
    for seed in range(6):
        env.reset(seed=seed)
        data = base.data
        mujoco.mjv_updateScene(model, data, opt, pert, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
        objects = [data.body(name).xpos.copy() for name in base.objects]
        tops = [p + np.array([0.0, 0.0, 2 * p[2]]) for p in objects]
        points = np.array([np.zeros(3), base.robot.ee_pos, *objects, *tops])
        assert _inside(points, scn.camera, aspect), seed
        xy = project(points, framing, fovy)
        assert np.all(np.abs(xy[:, 0]) <= aspect) and np.all(np.abs(xy[:, 1]) <= 1.0)
    # Tight: the extreme scene points touch the margin on one side or the other.
    xy = project(scene_points(model), framing, fovy)
    assert max(np.max(np.abs(xy[:, 0])) / aspect, np.max(np.abs(xy[:, 1]))) > 0.9


def test_camera_from_behind_the_arm_maps_the_stick_to_the_screen():
    framing = frame_points(np.array([[0.0, 0.0, 0.0], [0.0, -0.6, 0.0]]), 45.0, 1.6, -90.0, -35)
    xy = project(np.array([[0.0, -0.3, 0.0], [0.1, -0.3, 0.0]]), framing, 45.0)
    assert xy[1, 0] < xy[0, 0]  # +X (a left push) is to the left on screen
    near, far = project(np.array([[0.0, -0.1, 0.0], [0.0, -0.5, 0.0]]), framing, 45.0)
    assert far[1] > near[1]  # -Y (a forward push) goes up the screen, away
    assert math.isclose(framing.azimuth_deg, -90.0)


# -- recorder -------------------------------------------------------------------------


class _Viewer:
    def __init__(self, frames=10_000):
        self.frames, self.synced = frames, 0

    def is_running(self):
        return self.synced < self.frames

    def sync(self):
        self.synced += 1


def test_recorder_writes_the_benchmarks_row_and_an_imitation_dataset(tmp_path):
    env = _person_env(steps=30)
    policy = TeleopPolicy()
    recorder = EpisodeRecorder(tmp_path, env, policy="teleop_dls", user="person:script")
    results = run_session(
        env, policy, _Viewer(), max_episodes=2, realtime=False, seed=7, recorder=recorder
    )
    assert len(results) == 2
    # The benchmark's own episode of the same scene, user script and policy.
    env_b = _person_env(steps=30)
    trace = run_episode(policy, env_b, 7)
    expected = episode_metrics(trace)
    with open(tmp_path / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and [r["seed"] for r in rows] == ["7", "8"]
    assert list(rows[0]) == ["policy", "user", "seed", *expected]
    assert rows[0]["policy"] == "teleop_dls" and rows[0]["user"] == "person:script"
    for key, value in expected.items():
        if "time_m" in key and "policy" in key:  # wall-clock timing differs
            continue
        got = float(rows[0][key])
        assert (math.isnan(got) and math.isnan(value)) or got == pytest.approx(value), key
    data = ExpertDataset.load(tmp_path / "episode_0000.npz")
    assert len(data) == 30 and set(data.obs) == set(env.observation_space.spaces)
    np.testing.assert_allclose(data.actions, trace.action.astype(np.float32), atol=1e-6)
    ee = data.obs["observation"][:, STATE_LAYOUT["ee_pos"]]
    np.testing.assert_allclose(ee, trace.ee_pos[:-1], atol=1e-6)
    np.testing.assert_array_equal(data.step_index, np.arange(30))
    assert data.meta["source"] == "person" and data.meta["seed"] == 7
    assert ExpertDataset.load(tmp_path / "episode_0001.npz").meta["seed"] == 8
    # A later session appends to the same table and numbers its files on.
    again = EpisodeRecorder(tmp_path, env, policy="teleop_dls", user="person:script")
    run_session(env, policy, _Viewer(), max_episodes=1, realtime=False, seed=9, recorder=again)
    with open(tmp_path / "episodes.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 3
    assert (tmp_path / "episode_0002.npz").exists()


def test_recorder_keeps_the_assistants_belief_and_drops_an_unfinished_episode(tmp_path):
    env = _person_env(steps=200)
    recorder = EpisodeRecorder(tmp_path, env, policy="fixed")
    obs, info = env.reset(seed=1)
    recorder.begin(obs, info, 1)

    class Record:
        def __init__(self, n):
            self.belief, self.alpha, self.predicted_goal = np.full(n, 1.0 / n), 0.5, 0
            self.reference_twist, self.solve_time_s, self.feedback_time_s = np.zeros(6), 1e-3, 0.0

    policy = TeleopPolicy()
    for _ in range(5):
        action = policy.predict(obs)[0]
        obs, _, _, _, info = env.step(action)
        recorder.step(action, obs, info, Record(env.unwrapped.n_goals), 2e-3)
    trace = recorder.trace()
    assert trace.steps == 5 and trace.alpha.tolist() == [0.5] * 5
    assert trace.belief.shape == (5, env.unwrapped.n_goals)
    assert episode_metrics(trace)["solver_time_mean_ms"] == pytest.approx(1.0)
    # The window closes mid-episode: nothing is written.
    run_session(env, policy, _Viewer(frames=3), realtime=False, seed=2, recorder=recorder)
    assert not (tmp_path / "episodes.csv").exists()


def test_session_passes_episode_starts_and_the_overlay_sees_every_step():
    env = _person_env(steps=10, env_id="JacoTeleop-v0")
    seen = []

    class Overlay:
        def show(self, env, obs, info, record, episode, outcome):
            seen.append((episode, outcome))

    class Policy(TeleopPolicy):
        def __init__(self):
            super().__init__()
            self.starts = []

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            self.starts.append(bool(episode_start[0]))
            return super().predict(observation)

    policy = Policy()
    run_session(env, policy, _Viewer(), max_episodes=2, realtime=False, seed=0, overlay=Overlay())
    assert policy.starts == ([True] + [False] * 9) * 2
    assert seen[0] == (1, None) and seen[10] == (1, "time out") and seen[11] == (2, None)
    assert len(seen) == 22


# -- the reference policy and the assistants ----------------------------------------


def test_teleop_homing_is_the_gain_scaled_into_joint_and_ee_speed_limits():
    """The reference policy homes along the proportional direction, scaled (never
    turned) into the joint velocity limits and the EE speed limits."""
    policy = TeleopPolicy()
    rng = np.random.default_rng(0)
    home = np.zeros(16)
    home[COMMAND_LAYOUT["mode_one_hot"].start] = 1.0
    home[COMMAND_LAYOUT["home_request"]] = 1.0
    slowed = 0
    for _ in range(200):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        state = np.zeros(28)
        state[STATE_LAYOUT["qpos"]] = q
        action, _ = policy.predict({"observation": state, "user_command": home})
        former = scale_to_limits(
            policy.home_gain_per_s * home_error(q, policy.joint_limited), policy.joint_vel_limit
        )
        ratio = action[:6] / former
        assert action[6] == 0.0 and ratio.min() > 0.0 and np.ptp(ratio) < 1e-5
        assert ratio.max() <= 1.0 + 1e-6
        twist = jacobian(q) @ action[:6]
        assert np.linalg.norm(twist[:3]) <= HOMING_EE_SPEED_MPS + 1e-6
        assert np.linalg.norm(twist[3:]) <= HOMING_EE_ANGULAR_SPEED_RADPS + 1e-6
        slowed += ratio.max() < 1.0 - 1e-6
    assert slowed > 20, "the EE limits bind on a good share of random poses"


def test_assist_names_are_the_benchmarks_hidden_goal_policies():
    from policies.registry import POLICIES

    assert ASSISTS[0] == "none" and isinstance(build_assist("none", 0.05), TeleopPolicy)
    for name in ASSISTS[1:]:
        assert name in POLICIES and not POLICIES[name].oracle
    with pytest.raises(ValueError, match="unknown assistant"):
        build_assist("autonomous", 0.05)


# -- the viewer under a virtual display ---------------------------------------------


@pytest.fixture
def xvfb():
    """A virtual X display ``:N`` on a free number, stopped after the test."""
    missing = [t for t in ("Xvfb", "xdotool", "import") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"needs {', '.join(missing)} (apt-get install xvfb xdotool imagemagick)")
    for n in range(90 + os.getpid() % 50, 400):
        if Path(f"/tmp/.X11-unix/X{n}").exists() or Path(f"/tmp/.X{n}-lock").exists():
            continue
        proc = subprocess.Popen(
            ["Xvfb", f":{n}", "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 10.0
        while proc.poll() is None and not Path(f"/tmp/.X11-unix/X{n}").exists():
            if time.monotonic() > deadline:
                break
            time.sleep(0.1)
        if proc.poll() is None and Path(f"/tmp/.X11-unix/X{n}").exists():
            break
        proc.kill()
        proc.wait()
    else:  # pragma: no cover - no display number free
        pytest.skip("no free X display number")
    try:
        yield f":{n}"
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:  # pragma: no cover
            proc.kill()
            proc.wait()


def test_viewer_session_moves_the_arm_forward_and_renders_under_xvfb(xvfb, tmp_path):
    from PIL import Image

    env = {**os.environ, "DISPLAY": xvfb, "MUJOCO_GL": "glfw"}
    cmd = [
        sys.executable,
        *("-m", "policies.teleop", "--device", "keyboard", "--max-episodes", "1"),
        *("--episode-s", "5", "--pause-s", "0", "--seed", "0", "--record", str(tmp_path)),
    ]
    proc = subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: list[str] = []
    ready = threading.Event()

    def read():
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("viewer open"):
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert ready.wait(30), "the viewer did not open:\n" + "".join(lines[-30:])

        def x(*args):
            subprocess.run(["xdotool", *args], env=env, check=True, timeout=20)

        x("mousemove", "400", "300")  # focus follows the pointer without a window manager
        x("key", "--repeat", "10", "--delay", "100", "Up")  # the forward push for 1 s
        found = subprocess.run(
            ["xdotool", "search", "--name", "MuJoCo"], env=env, capture_output=True, timeout=20
        ).stdout.split()
        window = found[0].decode() if found else "root"  # the viewer's window, else all
        shot = tmp_path / "shot.png"
        subprocess.run(["import", "-window", window, str(shot)], env=env, check=True, timeout=20)
        try:
            rc = proc.wait(45)
        except subprocess.TimeoutExpired:
            pytest.fail("the session did not end:\n" + "".join(lines[-30:]))
        assert rc == 0, "".join(lines[-30:])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(5)
    data = ExpertDataset.load(tmp_path / "episode_0000.npz")
    ee = data.obs["observation"][:, STATE_LAYOUT["ee_pos"]]
    moved = ee[-1] - ee[0]
    assert moved[1] < -0.03, moved  # forward push: -Y of the base
    assert abs(moved[0]) < 0.5 * abs(moved[1]) and abs(moved[2]) < 0.5 * abs(moved[1]), moved
    assert (tmp_path / "episodes.csv").read_text().startswith("policy,user,seed,")
    image = np.asarray(Image.open(shot).convert("RGB"))
    assert image.shape[0] > 100 and image.std() > 10.0
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 100  # not a uniform image
