"""Reference teleoperation policy: the user's twist through damped least squares; and
the person-at-the-controls session, ``python -m policies.teleop --device keyboard``
(or ``jaco-teleop``).

The policy works on the observations of ``JacoTeleop-v0`` and ``JacoSharedAutonomy-v0``
(Dict with ``observation`` = robot state, ``user_command`` = ``COMMAND_LAYOUT`` vector)
and answers the stable-baselines3 ``predict`` signature, so one evaluation loop serves
it, the NMPC and learned assistants. It is pure teleoperation: no assistance.

The session opens the MuJoCo viewer on ``JacoTeleop-v0`` (or another teleoperation id)
with a person behind the thesis joystick interface, through the keyboard or a gamepad
(``jaco_env.users.adapters``), and this policy turning the command into joint
velocities; ``SESSION_KEYS`` lists the keys.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import jaco_env  # noqa: F401  (registers the ids)
from jaco_env.kinematics import jacobian
from jaco_env.robot import STATE_LAYOUT, JacoRobot, home_error, load_model
from jaco_env.users.adapters import GamepadAdapter, KeyboardAdapter, PersonUser
from jaco_env.users.joystick import COMMAND_LAYOUT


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
        if joint_vel_limit is None or finger_vel_limit is None or joint_limited is None:
            import mujoco

            model = load_model()
            robot = JacoRobot(model, mujoco.MjData(model))
            joint_vel_limit = robot.joint_vel_high if joint_vel_limit is None else joint_vel_limit
            if finger_vel_limit is None:
                finger_vel_limit = robot.finger_vel_high
            joint_limited = robot.joint_limited if joint_limited is None else joint_limited
        self.damping = float(damping)
        self.home_gain_per_s = float(home_gain_per_s)
        self.joint_vel_limit = np.asarray(joint_vel_limit, dtype=float)
        self.finger_vel_limit = float(finger_vel_limit)
        self.joint_limited = np.asarray(joint_limited, dtype=bool)

    def joint_velocities(
        self, qpos: np.ndarray, twist: np.ndarray, finger_vel: float, home: bool
    ) -> np.ndarray:
        """Action (7,) = joint velocities (rad/s) and finger velocity for one state."""
        if home:
            qdot = self.home_gain_per_s * home_error(qpos, self.joint_limited)
            finger = 0.0
        else:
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

#: The keyboard layout, printed when a session starts.
SESSION_KEYS = """Keyboard: arrows = stick (up = forward, left = left), U/O = twist CCW/CW,
K = centre the stick, J = left button (mode 1 <-> 3, fingers), L = right button
(mode 1 <-> 2, orientation), H = both buttons (home). Close the window to stop."""


def run_session(env, policy, viewer, max_episodes: int | None = None, realtime: bool = True):
    """The teleoperation loop: step the env with the policy's action, sync the viewer.

    Args:
        env: a teleoperation environment (unwrapped or wrapped) whose user is a person.
        policy: SB3-style ``predict`` on its observations.
        viewer: object with ``is_running()`` and ``sync()`` (``mujoco.viewer`` handle).
        max_episodes: stop after this many episodes (None: until the window closes).
        realtime: sleep so that one control step takes ``dt`` of wall time.

    Returns:
        List of the final ``info`` of each finished episode.
    """
    dt = env.unwrapped.dt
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
    parser = argparse.ArgumentParser(description="Drive the Jaco yourself in the MuJoCo viewer.")
    parser.add_argument("--device", choices=("keyboard", "gamepad"), default="keyboard")
    parser.add_argument("--env", default="JacoTeleop-v0", help="teleoperation env id")
    parser.add_argument("--n-goals", type=int, default=None, help="candidate objects")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--dead-zone", type=float, default=0.05)
    args = parser.parse_args(argv)

    import mujoco.viewer

    adapter = KeyboardAdapter() if args.device == "keyboard" else GamepadAdapter()
    kwargs = {"user": PersonUser(adapter), "dead_zone": args.dead_zone}
    if args.n_goals is not None:
        kwargs["n_goals"] = args.n_goals
    env = gym.make(args.env, **kwargs)
    env.reset(seed=args.seed)
    base = env.unwrapped
    callback = adapter.key_callback if isinstance(adapter, KeyboardAdapter) else None
    print(SESSION_KEYS)
    with mujoco.viewer.launch_passive(base.model, base.data, key_callback=callback) as viewer:
        run_session(env, TeleopPolicy(), viewer)
    env.close()


__all__ = ["SESSION_KEYS", "TeleopPolicy", "main", "run_session", "scale_to_limits"]


if __name__ == "__main__":
    main()
