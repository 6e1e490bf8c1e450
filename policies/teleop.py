"""Reference teleoperation policy: the user's twist through damped least squares; and
the person-at-the-controls session, ``python -m policies.teleop --device keyboard``
(or ``jaco-teleop``).

The policy works on the observations of ``JacoTeleop-v0`` and ``JacoSharedAutonomy-v0``
(Dict with ``observation`` = robot state, ``user_command`` = ``COMMAND_LAYOUT`` vector)
and answers the stable-baselines3 ``predict`` signature, so one evaluation loop serves
it, the NMPC and learned assistants. It is pure teleoperation: no assistance.

The session opens the MuJoCo viewer on ``JacoTeleop-v0`` (``JacoSharedAutonomy-v0``
with an assistant) with a person behind the thesis joystick interface, through the
keyboard or a gamepad (``jaco_env.users.adapters``), and this policy or one of the
benchmark's assistants (``--assist hindsight``) turning the command into joint
velocities, behind the predictive safety filter (:class:`policies.safety.SafetyFilterWrapper`;
``--no-safety-filter`` drives without it), so the constraints hold whatever the person
commands. The viewer, its overlay and the recorder are in :mod:`policies.person`;
``python -m policies.teleop --help`` lists the options, ``SESSION_KEYS`` the keys.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import jaco_env  # noqa: F401  (registers the ids)
from jaco_env.kinematics import jacobian
from jaco_env.robot import STATE_LAYOUT, JacoRobot, load_model
from jaco_env.users.adapters import KEYBOARD_HELP, GamepadAdapter, KeyboardAdapter, PersonUser
from jaco_env.users.joystick import COMMAND_LAYOUT
from policies.homing import Homing, model_joint_limits


def scale_to_limits(qdot: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Scale a joint-velocity vector uniformly so each entry is within ``+-limit``
    (keeps the direction of the EE motion, unlike per-joint clipping)."""
    ratio = float(np.max(np.abs(qdot) / limit))
    return qdot / ratio if ratio > 1.0 else qdot


class TeleopPolicy:
    """``qdot = J^T (J J^T + damping^2 I)^-1 twist``, plus homing on request.

    Args:
        damping: DLS damping lambda (m-equivalent); larger is more robust near
            singularities and less exact.
        home_gain_per_s: proportional gain of the joint-space homing motion (1/s).
        joint_vel_limit: per-joint speed limits (rad/s); read from the model if None.
        finger_vel_limit: finger speed limit (rad/s); read from the model if None.
        joint_limited: which arm joints have position limits (no wrap when homing);
            read from the model if None.
    """

    def __init__(
        self,
        damping: float = 0.05,
        home_gain_per_s: float = 1.5,
        joint_vel_limit: np.ndarray | None = None,
        finger_vel_limit: float | None = None,
        joint_limited: np.ndarray | None = None,
    ):
        _, vel_high, limited = model_joint_limits()
        if finger_vel_limit is None:
            import mujoco

            model = load_model()
            finger_vel_limit = JacoRobot(model, mujoco.MjData(model)).finger_vel_high
        self.damping = float(damping)
        self.joint_vel_limit = np.asarray(
            vel_high if joint_vel_limit is None else joint_vel_limit, dtype=float
        )
        self.finger_vel_limit = float(finger_vel_limit)
        self.joint_limited = np.asarray(
            limited if joint_limited is None else joint_limited, dtype=bool
        )
        self.homing = Homing(
            home_gain_per_s, -self.joint_vel_limit, self.joint_vel_limit, self.joint_limited
        )
        """Joint-space homing on the home request (the symmetric speed limits)."""

    @property
    def home_gain_per_s(self) -> float:
        """Proportional gain of the homing motion (1/s)."""
        return self.homing.gain_per_s

    def joint_velocities(
        self, qpos: np.ndarray, twist: np.ndarray, finger_vel: float, home: bool
    ) -> np.ndarray:
        """Action (7,) = joint velocities (rad/s) and finger velocity for one state."""
        if home:
            return np.append(self.homing.command(qpos), 0.0)
        jac = jacobian(qpos)
        lam2 = self.damping**2
        qdot = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), twist)
        finger = float(np.clip(finger_vel, -self.finger_vel_limit, self.finger_vel_limit))
        return np.append(scale_to_limits(qdot, self.joint_vel_limit), finger)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3-style prediction on one observation or a batch (vector env).

        Returns:
            ``(action, state)``: action (7,) or (n, 7) float32; ``state`` is passed
            through (the policy is stateless).
        """
        robot = np.asarray(observation["observation"], dtype=float)
        cmd = np.asarray(observation["user_command"], dtype=float)
        single = robot.ndim == 1
        robot, cmd = np.atleast_2d(robot), np.atleast_2d(cmd)
        actions = np.stack(
            [
                self.joint_velocities(
                    r[STATE_LAYOUT["qpos"]],
                    c[COMMAND_LAYOUT["twist"]],
                    float(c[COMMAND_LAYOUT["finger_vel"]][0]),
                    bool(c[COMMAND_LAYOUT["home_request"]][0] > 0.5),
                )
                for r, c in zip(robot, cmd, strict=True)
            ]
        ).astype(np.float32)
        return (actions[0] if single else actions), state


# -- a person at the controls -----------------------------------------------------------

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


def build_assist(name: str, control_dt_s: float):
    """The policy of ``--assist name`` for an env's control period (s): the reference
    :class:`TeleopPolicy` for ``none``, else the benchmark's entry of that name (the
    NMPC and arbitration it evaluates, ``benchmarks.reaching_policies.POLICIES``)."""
    if name == "none":
        return TeleopPolicy()
    if name not in ASSISTS:
        raise ValueError(f"unknown assistant {name!r}; choose from {ASSISTS}")
    from benchmarks.reaching_policies import POLICIES

    return POLICIES[name].build(control_dt_s)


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
        recorder: an :class:`policies.person.recorder.EpisodeRecorder`, or None.
        overlay: object with ``show(env, obs, info, record, episode, outcome)`` called
            before each sync (:class:`policies.person.viewer.ViewerOverlay`), or None.
        pause_s: how long a finished episode's outcome stays on screen (s).

    Returns:
        List of the final ``info`` of each finished episode.
    """
    from policies.person.overlay import outcome_of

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
    from policies.person.recorder import EpisodeRecorder
    from policies.person.viewer import SessionKeys, ViewerOverlay, close_viewer, open_viewer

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
    policy = build_assist(args.assist, env.unwrapped.control_dt)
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
    "TeleopPolicy",
    "applied_action",
    "build_assist",
    "main",
    "parse_args",
    "run_session",
    "scale_to_limits",
]


if __name__ == "__main__":
    main()
