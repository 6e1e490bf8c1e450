"""The SB3 ``predict`` of the NMPC expert on the ``jaco_env`` dict observations: the
observation read into a ``solve`` (reach target through the pre-grasp funnel, or the
user's twist and mode around the hold pose), the home request, and batches solved row
by row, each row with its own warm start.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from jaco_env.robot import STATE_DIM, STATE_LAYOUT
from jaco_env.users.joystick import JoystickCommand
from policies.core.policy import Policy
from policies.core.references import approach_target
from policies.nmpc.numerics import finite
from policies.nmpc.ocp import SLACK_GROUPS

_OBS_KEYS = ("desired_goal", "user_command", "twist_ref", "finger_vel_ref", "obstacles")


class SB3Predict(Policy):
    """The SB3 ``predict`` (:class:`policies.core.policy.Policy`) and its per-row
    memory for the NMPC expert (a mixin).

    It drives the expert's ``solve``, ``observe_obstacles``, ``occlusion_target``,
    ``reset`` and ``_record`` and reads and restores its warm start (``_buf``,
    ``_cold``, ``_last_command``, ``_hold``, ``_backend``) for one memory per batch row.
    """

    def _predict(self, observation, deterministic):
        """One ``jaco_env`` dict observation (the SB3 ``predict`` of
        :class:`policies.core.policy.Policy`).

        Reads the joint angles and EE pose from ``observation["observation"]``
        (``STATE_LAYOUT``) and, when present:

        - ``desired_goal`` (7,): the target pose, approached through the pre-grasp
          funnel ``config.approach`` (``policies.core.references.approach_target``), as in
          ``JacoReach-v0``; its position is the object of the line of sight
          (:meth:`occlusion_target`);
        - ``user_command`` (16,), ``jaco_env.users.joystick.COMMAND_LAYOUT`` (as in
          ``JacoTeleop-v0`` / ``JacoSharedAutonomy-v0``): the twist is ``twist_ref``,
          the finger velocity passes through, the joystick mode selects the weight
          mode (``config.joystick_modes``) and a home request drives the joints home
          (``policies.core.homing.Homing``, record status ``homing``). Without
          ``desired_goal`` the target is the goal-free hold pose
          (``policies.core.references.HoldReference``), which is also the object of the
          line of sight (no object is known: the camera keeps seeing the hand);
        - ``twist_ref`` (6,) / ``finger_vel_ref`` (1,): optional overrides of the twist
          and finger velocity.

        Batches (leading dimension) are solved one by one, each row with its own warm
        start (``Policy``'s per-row memory: :meth:`_save_memory`, :meth:`_load_memory`).

        Returns:
            The action (7,): 6 joint velocities + finger velocity.

        Raises:
            TypeError: not a dict observation.
            KeyError: no ``observation``, or neither ``desired_goal`` nor
                ``user_command``.
            ValueError: malformed entries (e.g. a ``user_command`` without an active
                mode).
        """
        extra = {k: observation.get(k) for k in _OBS_KEYS}
        if extra["desired_goal"] is None and extra["user_command"] is None:
            raise KeyError(
                "NMPCExpert.predict needs 'desired_goal' (a reach target) or "
                f"'user_command' (teleoperation) in the observation, got {sorted(observation)}"
            )
        robot = np.asarray(observation["observation"], dtype=float)
        if robot.shape == (STATE_DIM,) and not np.isfinite(robot).all():
            raise ValueError(f"'observation' (the robot state) contains NaN or inf: {robot}")
        if robot.shape != (STATE_DIM,):
            raise ValueError(
                f"'observation' must have shape ({STATE_DIM},) or (B, {STATE_DIM}), "
                f"got {robot.shape}"
            )
        return self._predict_one(robot, **extra)

    def _predict_one(self, robot, desired_goal, user_command, twist_ref, finger_vel_ref, obstacles):
        if obstacles is not None:
            self.observe_obstacles(obstacles)
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pos, ee_quat = robot[STATE_LAYOUT["ee_pos"]], robot[STATE_LAYOUT["ee_quat"]]
        twist = finger = mode = joystick_mode = obj = None
        if user_command is not None:
            cmd = JoystickCommand.from_vector(user_command)
            if cmd.home_request:
                return self._action(self._home(qpos, robot[STATE_LAYOUT["qvel"]]), 0.0)
            twist, finger, joystick_mode = cmd.twist, cmd.finger_vel, cmd.mode
            mode = self.config.joystick_modes[int(cmd.mode) - 1]
        if twist_ref is not None:
            twist = twist_ref
        if finger_vel_ref is not None:
            finger = finger_vel_ref
        if desired_goal is not None:
            goal = finite("desired_goal", desired_goal, (7,))
            target = approach_target(ee_pos, ee_quat, goal, self.config.approach)
            obj = self.occlusion_target(goal)
        else:
            target = self._hold(ee_pos, ee_quat, joystick_mode)
        fingers = robot[STATE_LAYOUT["finger_qpos"]]
        u = self.solve(
            qpos,
            target,
            twist,
            mode=mode,
            occlusion_target_m=obj,
            fingers=fingers,
            qvel=robot[STATE_LAYOUT["qvel"]],
        )
        return self._action(u, finger)

    def _home(self, qpos, qvel=None) -> np.ndarray:
        """Joint-space homing on a joystick home request (the NMPC restarts cold after),
        rate-limited from the measured joint velocities ``qvel`` when given."""
        u = self._homing.command(finite("qpos", qpos, (6,)), qvel)
        self.reset()
        self._last_command[:] = u
        self.last_record = self._record(
            u,
            status="homing",
            success=True,
            rti_iterations=0,
            qp_status=0,
            slack=dict.fromkeys(SLACK_GROUPS, 0.0),
            preparation_s=0.0,
            feedback_s=0.0,
            mode="home",
            pos_error_m=math.nan,
            ang_error_rad=math.nan,
        )
        return u

    def _action(self, u: np.ndarray, finger) -> np.ndarray:
        f = 0.0 if finger is None else float(np.asarray(finger).reshape(-1)[0])
        f = min(max(f, -self.finger_vel_limit), self.finger_vel_limit)
        return np.append(u, f).astype(np.float32)

    def _save_memory(self) -> tuple:
        buf = self._buf
        return (
            buf.X.copy(),
            buf.U.copy(),
            buf.dz.copy(),
            self._cold,
            self._last_command.copy(),
            copy.deepcopy(self._hold),
            self._backend.save(),
        )

    def _load_memory(self, mem: tuple) -> None:
        buf = self._buf
        buf.X[:], buf.U[:], buf.dz[:], self._cold, last, hold, saved = mem
        self._last_command[:] = last
        self._hold = copy.deepcopy(hold)
        self._backend.load(saved)


__all__ = ["SB3Predict"]
