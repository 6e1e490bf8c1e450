"""Base class of the Jaco environments: loading, frame skip, rendering, seeding, the
action contract, ``reset`` and ``step``, goal errors and the safety flags; the table with
its objects and grasp poses is a :class:`jaco_env.envs.scene.TableScene`.

``reset`` and ``step`` are written once, in :class:`JacoBaseEnv`; a task fills its
hooks (as Gymnasium's ``MujocoEnv.reset`` calls ``reset_model`` and panda-gym's
``RobotTaskEnv`` asks its task for the goal, the reward and success):

``reset(seed)``
    arm at the Kinova home pose plus seeded noise -> ``_reset_task()`` -> observation
    and ``info`` of the initial state (``_reset_outcome``).
``step(action)``
    ``_check_action`` (raises before anything moves) -> servos and ``frame_skip``
    physics substeps -> ``state`` (``robot.state_vector()``) -> ``outcome =
    _evaluate(state)`` -> ``terms = _reward_terms(state, outcome)``, reward = their
    sum -> ``terminated = _is_terminated(outcome)`` -> ``_after_physics(state, terminated)``
    (e.g. a user's reaction to the new state) -> observation and ``info``.

The observation is ``{"observation": state, **_task_obs(state)}``; ``info`` is
``{**outcome, **_task_info(state), "time_s", safety flags, "objects_touched",
"reward_<name>": term}``; ``objects_touched`` names the placed objects an arm geom
(links, hand, fingers) is in contact with after the step (MuJoCo's contact list), in
placement order: in the mocap scenes a touch is where a real object would be pushed.

The goals a task shows come from its goal source (``goal_source=``,
:mod:`jaco_env.envs.goals`): the true grasp poses, or those the simulated D435 and the
perception chain find at reset (:meth:`JacoBaseEnv.observe_goals`); a task judges
success against the true ones either way.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from jaco_env import HOME_QPOS
from jaco_env.checks import finite_number, integer
from jaco_env.envs.goals import ObservedGoals, make_goal_source
from jaco_env.envs.rendering import Rendering, check_render_mode, offered_render_modes
from jaco_env.envs.scene import OBJECT_NAMES, TableScene, Workspace
from jaco_env.kinematics import pose_error, pose_errors_to_goals, quat_angle
from jaco_env.obstacles import MAX_OBSTACLES, OBSTACLE_DIM, ObjectCapsules
from jaco_env.perception.calibration import CameraCalibration
from jaco_env.perception.pipeline import PerceptionResult
from jaco_env.robot import (
    SCENE_CAMERA,
    SCENE_XML,
    STATE_EE_POSE,
    STATE_LAYOUT,
    JacoRobot,
    load_model,
)

# Entries of the robot-state vector the safety flags read.
_QPOS = STATE_LAYOUT["qpos"]
#: Largest ``home_noise_rad`` (rad): a wider draw leaves the joints' ranges.
MAX_HOME_NOISE_RAD = 0.5
_EE_HEIGHT = STATE_LAYOUT["ee_pos"].start + 2
_EE_LINEAR_VEL = slice(STATE_LAYOUT["ee_twist"].start, STATE_LAYOUT["ee_twist"].start + 3)


class JacoBaseEnv(Rendering, gym.Env):
    """Shared machinery of the Jaco environments; ``reset`` and ``step`` call the task
    hooks (module docstring). A subclass sets ``observation_space`` and overrides at
    least ``_reset_task``, ``_evaluate`` and ``_reward_terms``.

    Args:
        control_dt: control period (s); 0.05 s (20 Hz) by default. Must be a multiple
            of the physics timestep (5 ms).
        render_mode: ``"rgb_array"``, ``"depth_array"``, ``"human"`` or ``None``.
        width: render width (px).
        height: render height (px).
        camera_name: camera used for ``rgb_array``/``depth_array``.
        home_noise_rad: standard deviation of the Gaussian noise added to the Kinova
            home pose at reset (rad).
        workspace: where objects go on the table.
        success_position_m: position error under which a goal counts as reached (m).
        success_orientation_deg: orientation error under which a goal counts as
            reached (degrees).
        ground_height_m: EE height under which ``violation_ground`` is raised (m).
        max_ee_speed_mps: EE linear speed above which ``violation_speed`` is raised.
        goal_source: ``"ground_truth"`` (the observed goals are the true grasp poses)
            or ``"camera"`` (perceived at each reset by the simulated D435 through the
            calibration; :mod:`jaco_env.envs.goals`).
        calibration: camera source only: a ``CameraCalibration`` or the path of its
            JSON file; None runs the four-point click calibration at construction.
        calibration_seed: camera source only: seed of that calibration (int >= 0).
        perception_method: camera source only: ``"refined"`` or ``"zapata_impata"``.
        camera_noise: camera source only: D435 depth noise (False: ideal depth).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["human", "rgb_array", "depth_array"],
        "render_fps": 20,
    }
    #: MJCF scene a task runs in (``scene.xml``: mocap objects); a subclass may name
    #: another one that includes the arm, e.g. ``scene_pickup.xml`` (free objects).
    scene_xml: ClassVar[Path] = SCENE_XML
    #: The :class:`TableScene` (sub)class that places that scene's objects.
    scene_class: ClassVar[type[TableScene]] = TableScene

    def __init__(
        self,
        *,
        control_dt: float = 0.05,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 360,
        camera_name: str = SCENE_CAMERA,
        home_noise_rad: float = 0.02,
        workspace: Workspace | None = None,
        success_position_m: float = 0.01,
        success_orientation_deg: float = 3.0,
        ground_height_m: float = 0.05,
        max_ee_speed_mps: float = 0.4,
        goal_source: str = "ground_truth",
        calibration: CameraCalibration | str | os.PathLike | None = None,
        calibration_seed: int = 0,
        perception_method: str = "refined",
        camera_noise: bool = True,
    ):
        check_render_mode(render_mode, self.metadata["render_modes"])
        control_dt = finite_number("control_dt", control_dt, 0.0, low_inclusive=False)
        width, height = integer("width", width, 1, 8192), integer("height", height, 1, 8192)
        home_noise_rad = finite_number("home_noise_rad", home_noise_rad, 0.0, MAX_HOME_NOISE_RAD)
        finite_number("success_position_m", success_position_m, 0.0, low_inclusive=False)
        finite_number("success_orientation_deg", success_orientation_deg, 0.0, 180.0,
                      low_inclusive=False)  # fmt: skip
        finite_number("ground_height_m", ground_height_m, -1.0, 1.0)
        finite_number("max_ee_speed_mps", max_ee_speed_mps, 0.0, low_inclusive=False)
        self.model = load_model(self.scene_xml)
        self.data = mujoco.MjData(self.model)
        self.robot = JacoRobot(self.model, self.data)
        timestep = float(self.model.opt.timestep)
        frame_skip = round(control_dt / timestep)
        if frame_skip < 1 or abs(frame_skip * timestep - control_dt) > 1e-9:
            raise ValueError(
                f"control_dt={control_dt} s must be a positive multiple of the physics "
                f"timestep {timestep} s"
            )
        self.frame_skip = frame_skip
        self._dt = frame_skip * timestep
        self.metadata = {
            **self.metadata,
            "render_fps": round(1.0 / self._dt),
            "render_modes": offered_render_modes(self.metadata["render_modes"]),
        }
        self.render_mode = render_mode
        self.width, self.height, self.camera_name = int(width), int(height), camera_name
        self.home_noise_rad = float(home_noise_rad)
        self.success_position_m = float(success_position_m)
        self.success_orientation_rad = math.radians(success_orientation_deg)
        self.ground_height_m = float(ground_height_m)
        self.max_ee_speed_mps = float(max_ee_speed_mps)
        self.scene = self.scene_class(self.robot, workspace)
        self.workspace = self.scene.workspace
        self.goal_source = make_goal_source(
            goal_source, self.model, calibration, calibration_seed, perception_method, camera_noise
        )

        r = self.robot
        self.action_space = spaces.Box(
            low=np.append(r.joint_vel_low, r.finger_vel_low).astype(np.float32),
            high=np.append(r.joint_vel_high, r.finger_vel_high).astype(np.float32),
            dtype=np.float32,
        )
        self._act_low = self.action_space.low.astype(np.float64)
        self._act_high = self.action_space.high.astype(np.float64)

        self._renderer = None
        self._was_reset = False
        self._time_s = 0.0
        self._last_violations: dict[str, bool] = {}
        self.capsules = ObjectCapsules(self.model, OBJECT_NAMES)
        """The objects' obstacle capsules (``jaco_env.obstacles``)."""
        self._obstacles_at_reset = np.zeros((0, 5))
        m = self.model
        arm_root = m.body("base").id
        self._arm_geom = m.body_rootid[m.geom_bodyid] == arm_root
        self._geom_object = np.full(m.ngeom, -1, dtype=np.int64)
        for k, name in enumerate(OBJECT_NAMES):
            self._geom_object[m.geom_bodyid == m.body(name).id] = k

    @property
    def dt(self) -> float:
        """Control period (s): ``frame_skip`` physics timesteps (Gymnasium's
        ``MujocoEnv.dt``)."""
        return self._dt

    @property
    def control_dt(self) -> float:
        """The control period (s), the same as :attr:`dt`."""
        return self._dt

    @property
    def camera_position_m(self) -> np.ndarray:
        """Position (3,) of the scene camera in the base frame (m) as the robot knows it:
        calibrated with ``goal_source="camera"``, the MJCF's otherwise (the apex of the
        NMPC's line of sight, ``NMPCExpert.set_camera_position``)."""
        return self.goal_source.camera_position_m

    @property
    def calibration(self) -> CameraCalibration | None:
        """The camera calibration the perceived goals go through (None: ground truth)."""
        return self.goal_source.calibration

    @property
    def last_perception(self) -> PerceptionResult | None:
        """What the camera found at the latest reset (None: ground truth)."""
        return self.goal_source.last_result

    # -- Gymnasium API -------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self.goal_source.seeded:
            self.goal_source.reseed(self.np_random_seed)  # draws nothing from np_random
        self._reset_robot()
        self._reset_task()
        self._was_reset = True
        self._obstacles_at_reset = self._placed_obstacles()
        self._show_obstacles = "obstacles" in getattr(self.observation_space, "spaces", {})
        state = self.robot.state_vector()
        outcome, terms = self._reset_outcome(state)
        return self._get_obs(state), self._get_info(state, outcome, terms)

    def step(self, action):
        if not self._was_reset:
            raise ResetNeeded(f"{type(self).__name__}.step() before reset(): call reset() first")
        self._apply_action(self._check_action(action))
        state = self.robot.state_vector()
        outcome = self._evaluate(state)
        terms = self._reward_terms(state, outcome)
        terminated = self._is_terminated(outcome)
        self._after_physics(state, terminated)
        obs = self._get_obs(state)
        info = self._get_info(state, outcome, terms)
        return obs, float(sum(terms.values())), terminated, False, info

    def _get_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        obs = {"observation": state, **self._task_obs(state)}
        if self._show_obstacles:  # a task whose observation space has the entry
            obs["obstacles"] = self.obstacles()
        return obs

    # -- obstacles -------------------------------------------------------------------
    #: Whether the objects are free bodies that move (the pick-up scene): then the
    #: obstacle rows follow the simulation every step.
    objects_move: ClassVar[bool] = False

    def _placed_obstacles(self) -> np.ndarray:
        observed = getattr(self, "observed", None)
        names = getattr(self, "objects", [])
        if observed is None:
            return np.zeros((0, 5))
        if observed.perceived:
            return self.capsules.from_goals(names, observed.poses[:, :3], observed.found)
        return self.capsules.from_simulation(self.data, names)

    def obstacles(self) -> np.ndarray:
        """The observation's ``obstacles`` (``jaco_env.obstacles``): a capsule per
        placed object, from the goal source in use (the simulation, followed every step
        where the objects move, or the camera's view at reset), zero rows after them."""
        rows = self._obstacles_at_reset
        if self.objects_move and not self.goal_source.perceived:
            return self.capsules.from_simulation(self.data, getattr(self, "objects", [])).ravel()
        if rows.shape[0] == 0:
            return np.zeros(MAX_OBSTACLES * OBSTACLE_DIM)
        return rows.flatten()  # a copy: the policy may keep or change it

    def touched_objects(self) -> tuple[str, ...]:
        """The placed objects an arm geom touches now (MuJoCo's contact list), in
        placement order."""
        n = self.data.ncon
        if n == 0:
            return ()
        g = self.data.contact.geom[:n]
        arm, obj = self._arm_geom[g], self._geom_object[g]
        hit = np.concatenate((obj[arm[:, 0], 1], obj[arm[:, 1], 0]))
        hit = {OBJECT_NAMES[k] for k in hit[hit >= 0]}
        return tuple(name for name in getattr(self, "objects", ()) if name in hit)

    def _get_info(
        self, state: np.ndarray, outcome: dict[str, Any], terms: dict[str, float]
    ) -> dict[str, Any]:
        info = {**outcome, **self._task_info(state), "time_s": self._time_s}
        info.update(self.safety_info(state))
        info["objects_touched"] = self.touched_objects()
        for name, value in terms.items():
            info[f"reward_{name}"] = float(value)
        return info

    # -- the task's hooks ----------------------------------------------------------
    def _reset_task(self) -> None:
        """Set up the episode once the arm is at its seeded start: place objects, draw
        goals, reset users; all randomness from ``self.np_random``."""
        raise NotImplementedError

    def _task_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Observation entries after ``observation`` (the robot state ``state``)."""
        return {}

    def _evaluate(self, state: np.ndarray) -> dict[str, Any]:
        """What the step achieved, measured right after the physics (e.g.
        ``is_success``, errors): the first ``info`` entries, and what
        ``_reward_terms`` and ``_is_terminated`` read."""
        raise NotImplementedError

    def _reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        """Named reward terms of the step; the reward is their sum, each is reported
        in ``info`` as ``reward_<name>``."""
        raise NotImplementedError

    def _is_terminated(self, outcome: dict[str, Any]) -> bool:
        """Whether the episode ends at this step (Gymnasium's ``terminated``)."""
        return False

    def _after_physics(self, state: np.ndarray, terminated: bool) -> None:
        """The rest of the world's turn once the step is scored, before the
        observation is made (e.g. a simulated user reacting to the new state). It must
        not move the simulation: the observation shows the state read after the
        physics."""

    def _task_info(self, state: np.ndarray) -> dict[str, Any]:
        """``info`` entries after the outcome, read after ``_after_physics``."""
        return {}

    def _reset_outcome(self, state: np.ndarray) -> tuple[dict[str, Any], dict[str, float]]:
        """Outcome and reward terms that ``reset`` reports for the initial state; by
        default those a step would report there."""
        outcome = self._evaluate(state)
        return outcome, self._reward_terms(state, outcome)

    # -- action contract -----------------------------------------------------------
    def _check_action(self, action) -> np.ndarray:
        """Validate and clip an action; raises ValueError before touching the state."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape == (7,) and np.isfinite(a).all():  # the common case, fast
            return np.minimum(np.maximum(a, self._act_low), self._act_high)
        if a.shape != (7,):
            if a.size == 7 and a.ndim == 2 and 1 in a.shape:
                a = a.reshape(7)
            else:
                raise ValueError(
                    f"action must have shape (7,) (6 joint velocities + 1 finger "
                    f"velocity), got shape {a.shape}"
                )
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"action contains NaN or infinite values at indices {bad}: {a}")
        return np.minimum(np.maximum(a, self._act_low), self._act_high)

    def _apply_action(self, action: np.ndarray) -> None:
        """Command the servos (``action`` already clipped) and advance the physics by one
        control period."""
        self.robot.set_ctrl(action[:6], action[6])
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        # mj_step leaves positions of the last substep's start; refresh the kinematics
        # and velocities so the observation is consistent with qpos/qvel.
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_comVel(self.model, self.data)
        self._time_s += self._dt

    # -- reset helpers -------------------------------------------------------------
    def _reset_robot(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        q = HOME_QPOS + self.home_noise_rad * self.np_random.standard_normal(6)
        self.robot.set_state(q, finger_qpos=self.robot.finger_low + 0.05)
        self._time_s = 0.0

    def sample_scene(
        self, n: int, n_checked: int | None = None, max_tries: int = 50
    ) -> tuple[list[str], np.ndarray]:
        """Place ``n`` seeded-random objects and draw a grasp pose for each, the first
        ``n_checked`` (default all) IK-checked reachable (:meth:`TableScene.sample`).

        Returns:
            Object names and their grasp poses (n, 7).
        """
        return self.scene.sample(self.np_random, n, n_checked, max_tries)

    def observe_goals(self, names: list[str], true_poses: np.ndarray) -> ObservedGoals:
        """The goals the policy is shown for the placed objects ``names`` with true
        grasp poses ``true_poses`` (n, 7), slot i for object i: the truth itself, or
        the camera's perception of the scene now (a missing object's slot holds the
        EE pose; ``ObservedGoals.found``).

        Raises:
            RuntimeError: the camera finds no object on the table.
        """
        offsets = [self.scene.approach_yaw_rad.get(n, 0.0) for n in names]
        placeholder = self.robot.state_vector()[STATE_EE_POSE]
        return self.goal_source.observe(self.data, names, true_poses, offsets, placeholder)

    def grasp_pose(self, name: str, yaw_noise_rad: float = 0.0) -> np.ndarray:
        """Grasp pose (7,) of a placed object (:meth:`TableScene.grasp_pose`)."""
        return self.scene.grasp_pose(name, yaw_noise_rad)

    def solve_ik(
        self, pose: np.ndarray, q0: np.ndarray | None = None, **kwargs
    ) -> np.ndarray | None:
        """Joint positions that reach ``pose`` inside the thesis joint boxes, ``None``
        if none is found (:meth:`TableScene.solve_ik`; the simulation is untouched)."""
        return self.scene.solve_ik(pose, q0, **kwargs)

    @staticmethod
    def pose_space(n: int | None = None) -> spaces.Box:
        """Box of one EE pose (7,) or of ``n`` poses (n, 7): position in +-3 m, unit
        quaternion components in [-1, 1]."""
        high = np.array([3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 1.0])
        if n is not None:
            high = np.tile(high, (n, 1))
        return spaces.Box(-high, high, dtype=np.float64)

    # -- goals and safety ----------------------------------------------------------
    def goal_errors(self, achieved: np.ndarray, desired: np.ndarray) -> tuple[Any, Any]:
        """Position (m) and orientation (rad) errors; works on (..., 7) batches."""
        achieved = np.asarray(achieved, dtype=float)
        desired = np.asarray(desired, dtype=float)
        if achieved.shape == (7,) and desired.ndim == 2 and desired.shape[1] == 7:
            return pose_errors_to_goals(achieved.tolist(), desired.tolist())
        pos = np.linalg.norm(achieved[..., :3] - desired[..., :3], axis=-1)
        ori = quat_angle(achieved[..., 3:7], desired[..., 3:7])
        return pos, ori

    @staticmethod
    def pose_errors(achieved, desired) -> tuple[float, float]:
        """Position (m) and orientation (rad) errors of one pose against one goal, in
        plain float arithmetic (the per-step path; ``goal_errors`` is the batch one;
        :func:`jaco_env.kinematics.pose_error`)."""
        return pose_error(achieved, desired)

    def is_reached(self, achieved: np.ndarray, desired: np.ndarray):
        """Success test of a pose against a goal; vectorised."""
        pos, ori = self.goal_errors(achieved, desired)
        return (pos < self.success_position_m) & (ori < self.success_orientation_rad)

    def safety_info(self, state: np.ndarray) -> dict[str, Any]:
        """EE speed and the safety flags (ground, joint limits, EE speed) of a robot
        state vector (``jaco_env.robot.STATE_LAYOUT``)."""
        vx, vy, vz = state[_EE_LINEAR_VEL].tolist()
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        return {
            "ee_speed_mps": speed,
            "violation_ground": bool(state[_EE_HEIGHT] < self.ground_height_m),
            "violation_joint_limits": self.robot.joint_limit_violation(state[_QPOS]),
            "violation_speed": speed > self.max_ee_speed_mps,
        }

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
