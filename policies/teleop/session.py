"""The person-at-the-controls session, ``python -m policies.teleop --device keyboard``
(or ``jaco-teleop``).

The session opens the MuJoCo viewer on ``JacoTeleop-v0`` (``JacoSharedAutonomy-v0``
with an assistant) with a person behind the thesis joystick interface, through the
keyboard or a gamepad (``jaco_env.users.adapters``), and this policy or one of the
benchmark's assistants (``--assist hindsight``) turning the command into joint
velocities, behind the predictive safety filter (:class:`policies.safety.SafetyFilterWrapper`;
``--no-safety-filter`` drives without it), so the constraints hold whatever the person
commands. The viewer, its overlay and the recorder are :mod:`.viewer`, :mod:`.overlay` and
:mod:`.recorder`;
``python -m policies.teleop --help`` lists the options, ``SESSION_KEYS`` the keys.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import jaco_env  # noqa: F401  (registers the ids)
from jaco_env.users.adapters import KEYBOARD_HELP, GamepadAdapter, KeyboardAdapter, PersonUser
from policies.core.dls import TeleopPolicy

#: The keyboard layout, printed when a session starts (``?`` or F1 shows it in the viewer).
SESSION_KEYS = (
    "Keyboard:\n"
    + "\n".join(f"  {k:<8} {v}" for k, v in KEYBOARD_HELP)
    + ("\n  ? or F1  key help in the viewer\nClose the window to stop.")
)
#: Assistants a person can drive with (``--assist``): the reference DLS teleoperation
#: (``none``) or a hidden-goal policy of the reaching benchmark, by its table name.
ASSISTS = ("none", "teleop", "fixed", "ramp", "predict_then_act", "hindsight", "cost_blend")
#: ``policy`` column of a recorded episode without an assistant.
DLS_NAME = "teleop_dls"


def build_assist(name: str, control_dt_s: float, task: str = "reach"):
    """The policy of ``--assist name`` for an env's control period (s): the reference
    :class:`TeleopPolicy` for ``none``, else the benchmark's entry of that name (the
    NMPC and arbitration it evaluates, ``policies.registry.POLICIES``)."""
    if name == "none":
        return TeleopPolicy()
    if name not in ASSISTS:
        raise ValueError(f"unknown assistant {name!r}; choose from {ASSISTS}")
    from policies.registry import POLICIES

    return POLICIES[name].make(control_dt_s, task)


def _last_record(policy):
    """The assistant's record of its latest step (belief, alpha), or None."""
    history = getattr(policy, "history", None)
    return history[-1] if history else None


def run_session(
    env,
    policy,
    viewer,
    max_episodes: int | None = None,
    realtime: bool = True,
    *,
    seed: int | None = None,
    recorder=None,
    overlay=None,
    pause_s: float = 0.0,
):
    """The teleoperation loop: step the env with the policy's action, sync the viewer.

    Args:
        env: a teleoperation environment (unwrapped or wrapped) whose user is a person.
        policy: SB3-style ``predict`` on its observations (told each episode start).
        viewer: object with ``is_running()`` and ``sync()`` (``mujoco.viewer`` handle).
        max_episodes: stop after this many episodes (None: until the window closes).
        realtime: sleep so that one control step takes ``dt`` of wall time.
        seed: episode ``i`` (from 0) resets with ``seed + i``; None: unseeded resets.
        recorder: an :class:`policies.teleop.recorder.EpisodeRecorder`, or None.
        overlay: object with ``show(env, obs, info, record, episode, outcome)`` called
            before each sync (:class:`policies.teleop.viewer.ViewerOverlay`), or None.
        pause_s: how long a finished episode's outcome stays on screen (s).

    Returns:
        List of the final ``info`` of each finished episode.
    """
    from policies.teleop.overlay import outcome_of

    dt = env.unwrapped.control_dt
    results: list[dict] = []

    def reset():
        s = None if seed is None else seed + len(results)
        obs, info = env.reset(seed=s)
        if recorder is not None:
            recorder.begin(obs, info, s)
        if overlay is not None:
            overlay.show(env, obs, info, None, len(results) + 1, None)
        return obs, info

    obs, info = reset()
    start = True
    while viewer.is_running() and (max_episodes is None or len(results) < max_episodes):
        t0 = time.monotonic()
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        policy_time_s, start = time.monotonic() - t0, False
        record = _last_record(policy)
        obs, _, terminated, truncated, info = env.step(action)
        if recorder is not None:
            recorder.step(applied_action(action, info), obs, info, record, policy_time_s)
        outcome = outcome_of(info, terminated, truncated)
        if overlay is not None:
            overlay.show(env, obs, info, record, len(results) + 1, outcome)
        viewer.sync()
        if outcome is not None:
            results.append(info)
            print(
                f"episode {len(results)}: {outcome} after {info['time_s']:.1f} s, "
                f"{info['mode_switches']} mode switches",
                flush=True,
            )
            if recorder is not None:
                print(f"  recorded {recorder.end_episode().dataset_path}", flush=True)
            _hold(viewer, pause_s)
            if viewer.is_running() and (max_episodes is None or len(results) < max_episodes):
                obs, info = reset()
                start = True
        if realtime:
            time.sleep(max(0.0, dt - (time.monotonic() - t0)))
    if recorder is not None and recorder.steps:
        recorder.discard()  # the window closed mid-episode: not a finished episode
    return results


def applied_action(action, info: dict) -> np.ndarray:
    """The action the env applied: the safety filter's command (``info["safety_filter"]``,
    :class:`policies.safety.SafetyFilterWrapper`) with the proposal's finger velocity, or
    the proposal itself without the filter."""
    a = np.asarray(action, dtype=float).reshape(-1)
    safety = info.get("safety_filter")
    if safety is None:
        return a
    return np.append(np.asarray(safety["command"], dtype=float), a[6:])


def _hold(viewer, seconds: float) -> None:
    """Keep the viewer live, the scene still, for ``seconds`` (s)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end and viewer.is_running():
        viewer.sync()
        time.sleep(0.05)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The session's command line (``--help``)."""
    p = argparse.ArgumentParser(
        prog="python -m policies.teleop",
        description="Drive the Jaco yourself in the MuJoCo viewer.",
        epilog=SESSION_KEYS,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--device", choices=("keyboard", "gamepad"), default="keyboard")
    p.add_argument(
        "--assist",
        choices=ASSISTS,
        default="none",
        help="none: the reference DLS teleoperation; else the benchmark's policy of that name",
    )
    p.add_argument(
        "--env",
        default=None,
        help="teleoperation env id (JacoTeleop-v0 without an assistant, "
        "JacoSharedAutonomy-v0 with one)",
    )
    p.add_argument("--n-goals", type=int, default=None, help="candidate objects")
    p.add_argument(
        "--no-safety-filter",
        dest="safety_filter",
        action="store_false",
        help="drive without the predictive safety filter (policies.safety), which by "
        "default corrects every command that would break a joint, speed, ground, "
        "line-of-sight or obstacle constraint",
    )
    p.add_argument("--seed", type=int, default=0, help="episode i resets with seed + i")
    p.add_argument("--dead-zone", type=float, default=0.05, help="joystick dead zone (fraction)")
    p.add_argument("--record", metavar="DIR", default=None, help="record each finished episode")
    p.add_argument("--max-episodes", type=int, default=None, help="stop after N episodes")
    p.add_argument("--episode-s", type=float, default=None, help="episode time limit (s)")
    p.add_argument("--pause-s", type=float, default=2.0, help="outcome shown for this long (s)")
    p.add_argument("--azimuth", type=float, default=-120.0, help="camera heading (deg)")
    p.add_argument("--elevation", type=float, default=-45.0, help="camera pitch (deg)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    """Parse arguments, open the viewer and run the session until the window closes."""
    args = parse_args(argv)
    from policies.teleop.recorder import EpisodeRecorder
    from policies.teleop.viewer import SessionKeys, ViewerOverlay, close_viewer, open_viewer

    adapter = KeyboardAdapter() if args.device == "keyboard" else GamepadAdapter()
    env_id = args.env or ("JacoTeleop-v0" if args.assist == "none" else "JacoSharedAutonomy-v0")
    kwargs = {"dead_zone": args.dead_zone}
    if args.n_goals is not None:
        kwargs["n_goals"] = args.n_goals
    env = gym.make(env_id, user=PersonUser(adapter), **kwargs)
    if args.episode_s is not None:
        steps = max(1, round(args.episode_s / env.unwrapped.control_dt))
        env = gym.wrappers.TimeLimit(env, max_episode_steps=steps)
        kwargs["max_episode_steps"] = steps
    if args.safety_filter:
        from policies.safety import SafetyFilterWrapper

        env = SafetyFilterWrapper(env)
    policy = build_assist(args.assist, env.unwrapped.control_dt, env.unwrapped.task.name)
    user = f"person:{args.device}"
    recorder = None
    if args.record is not None:
        meta = {
            "env_id": env_id,
            "env_kwargs": {**kwargs, "user": user},
            "assist": args.assist,
            "safety_filter": args.safety_filter,
        }
        name = DLS_NAME if args.assist == "none" else args.assist
        recorder = EpisodeRecorder(args.record, env, policy=name, user=user, meta=meta)
    keys = SessionKeys(adapter if args.device == "keyboard" else None)
    print(SESSION_KEYS if args.device == "keyboard" else "Gamepad: see ? in the viewer.")
    env.reset(seed=args.seed)  # the first scene, for the viewer's first frame
    viewer = open_viewer(env, keys, args.azimuth, args.elevation)
    overlay = ViewerOverlay(viewer, keys, args.assist, args.device, args.record)
    safety = "on" if args.safety_filter else "off"
    print(
        f"viewer open: {env_id}, assistant {args.assist}, safety filter {safety}, seed {args.seed}",
        flush=True,
    )
    try:
        run_session(
            env,
            policy,
            viewer,
            args.max_episodes,
            seed=args.seed,
            recorder=recorder,
            overlay=overlay,
            pause_s=args.pause_s,
        )
    finally:
        overlay.close()
        close_viewer(viewer)
        env.close()


__all__ = [
    "ASSISTS",
    "SESSION_KEYS",
    "applied_action",
    "build_assist",
    "main",
    "parse_args",
    "run_session",
]
