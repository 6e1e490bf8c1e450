"""Drive the Jaco yourself: ``python -m jaco_env.teleop`` (or ``jaco-teleop``).

Opens the MuJoCo viewer on ``JacoTeleop-v0`` (or another teleoperation id) with a
person behind the thesis joystick interface, through the keyboard or a gamepad, and
the reference teleoperation policy turning the command into joint velocities.

Keyboard: arrows = stick (up = forward, left = left), U/O = twist CCW/CW, K = centre
the stick, J = left button (mode 1 <-> 3, fingers), L = right button (mode 1 <-> 2,
orientation), H = both buttons (home).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

import jaco_env  # noqa: F401  (registers the ids)
from jaco_env.users.adapters import GamepadAdapter, KeyboardAdapter, PersonUser


def run_session(env, policy, viewer, max_episodes: int | None = None, realtime: bool = True):
    """The teleoperation loop: step the env with the policy's action, sync the viewer.

    Args:
        env: a teleoperation environment (unwrapped or wrapped) whose user is a person.
        policy: SB3-style ``predict`` on its observations.
        viewer: object with ``is_running()`` and ``sync()`` (``mujoco.viewer`` handle).
        max_episodes: stop after this many episodes (None: until the window closes).
        realtime: sleep so that one control step takes ``control_dt`` of wall time.

    Returns:
        List of the final ``info`` of each finished episode.
    """
    dt = env.unwrapped.control_dt
    obs, _ = env.reset()
    results = []
    while viewer.is_running() and (max_episodes is None or len(results) < max_episodes):
        start = time.monotonic()
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        viewer.sync()
        if terminated or truncated:
            results.append(info)
            if info["is_success"]:
                outcome = "success"
            else:
                outcome = "wrong goal" if info["is_wrong_goal"] else "time out"
            print(
                f"episode {len(results)}: {outcome} after {info['time_s']:.1f} s, "
                f"{info['mode_switches']} mode switches"
            )
            obs, _ = env.reset()
        if realtime:
            time.sleep(max(0.0, dt - (time.monotonic() - start)))
    return results


def main(argv: list[str] | None = None) -> None:
    """Parse arguments, open the viewer and run the session until the window closes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", choices=("keyboard", "gamepad"), default="keyboard")
    parser.add_argument("--env", default="JacoTeleop-v0", help="teleoperation env id")
    parser.add_argument("--n-goals", type=int, default=None, help="candidate objects")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--dead-zone", type=float, default=0.05)
    args = parser.parse_args(argv)

    import mujoco.viewer

    from policies.teleop import TeleopPolicy

    adapter = KeyboardAdapter() if args.device == "keyboard" else GamepadAdapter()
    kwargs = {"user": PersonUser(adapter), "dead_zone": args.dead_zone}
    if args.n_goals is not None:
        kwargs["n_goals"] = args.n_goals
    env = gym.make(args.env, **kwargs)
    env.reset(seed=args.seed)
    base = env.unwrapped
    callback = adapter.key_callback if isinstance(adapter, KeyboardAdapter) else None
    print(__doc__)
    with mujoco.viewer.launch_passive(base.model, base.data, key_callback=callback) as viewer:
        run_session(env, TeleopPolicy(), viewer)
    env.close()


if __name__ == "__main__":
    main()
