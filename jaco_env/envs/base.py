"""Base class of the Jaco environments: loading, frame skip, rendering, seeding, the
action contract, object placement with grasp poses, and violation flags.

A concrete environment writes only its task logic (observation extras, reward terms,
termination) on top of :class:`JacoBaseEnv`, in the manner of Gymnasium's
``MujocoEnv`` and panda-gym's robot/task split.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from jaco_env import HOME_QPOS
from jaco_env.kinematics import quat_angle, rotation_error
from jaco_env.robot import SCENE_CAMERA, JacoRobot, load_model

#: Graspable objects of the scene (body and geom names in ``scene.xml``).
OBJECT_NAMES = ("bottle", "cup", "box", "can", "jar")

#: Joint boxes the thesis NMPC imposes (rad, section 4.5.1); sampled goals are
#: reachable inside them.
THESIS_JOINT_LOW = np.array([3.14, 2.50, 0.33, -6.28, -6.28, -6.28])
THESIS_JOINT_HIGH = np.array([6.28, 5.46, 5.95, 6.28, 6.28, 6.28])


@dataclass(frozen=True)
class Workspace:
    """Region of the work table where objects are placed, and how grasps are made."""

    x_range_m: tuple[float, float] = (-0.40, 0.45)
    """Object centre x range on the table (m, base frame)."""
    y_range_m: tuple[float, float] = (-0.78, -0.35)
    """Object centre y range (m); the table is in front of the arm, at -y."""
    radius_range_m: tuple[float, float] = (0.50, 0.72)
    """Horizontal distance of an object from the arm's axis (m)."""
    min_separation_m: float = 0.16
    """Minimum distance between two object centres (m)."""
    min_azimuth_separation_rad: float = 0.3
    """Minimum difference of azimuth between objects, so no object stands on the line
    of approach to another or in the sweep of the arm reaching it."""
    approach_yaw_noise_rad: float = 0.25
    """Uniform noise on the approach direction around the radial one (rad)."""
    min_grasp_height_m: float = 0.07
    """Grasp height floor above the table (m), to keep the fingers clear of it."""


def side_grasp_rotation(yaw_rad: float) -> np.ndarray:
    """Rotation of a side grasp: hand z (approach) horizontal along ``yaw_rad``, hand y
    up. At the Kinova home pose the hand has this form with a yaw of about -0.45 rad.

    This is the thesis grasp for an upright object (perpendicular to its longest axis,
    at the centroid, rotated 180 degrees about z for a natural grip).
    """
    z = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def mat_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (MuJoCo's own)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return q if q[0] >= 0 else -q


class JacoBaseEnv(gym.Env):
    """Shared machinery of the Jaco environments.

    Args:
        control_dt: control period (s); 0.05 s (20 Hz) by default. Must be a multiple
            of the physics timestep (5 ms).
        render_mode: ``"rgb_array"``, ``"depth_array"``, ``"human"`` or ``None``.
        width: render width (px).
        height: render height (px).
        camera_name: camera used for ``rgb_array``/``depth_array``.
        home_noise_rad: standard deviation of the Gaussian noise added to the Kinova
            home pose at reset (rad).
        success_position_m: position error under which a goal counts as reached (m).
        success_orientation_deg: orientation error under which a goal counts as
            reached (degrees).
        ground_height_m: EE height under which ``violation_ground`` is raised (m).
        max_ee_speed_mps: EE linear speed above which ``violation_speed`` is raised.
        workspace: where objects go on the table.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["human", "rgb_array", "depth_array"],
        "render_fps": 20,
    }

    def __init__(
        self,
        control_dt: float = 0.05,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 360,
        camera_name: str = SCENE_CAMERA,
        home_noise_rad: float = 0.02,
        success_position_m: float = 0.01,
        success_orientation_deg: float = 3.0,
        ground_height_m: float = 0.05,
        max_ee_speed_mps: float = 0.4,
        workspace: Workspace | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if (
            render_mode == "human"
            and sys.platform.startswith("linux")
            and not os.environ.get("DISPLAY")
            and not os.environ.get("WAYLAND_DISPLAY")
        ):
            raise RuntimeError(
                "render_mode='human' needs a display (DISPLAY is not set); use "
                "'rgb_array' or 'depth_array' for headless rendering"
            )
        self.model = load_model()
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
        self.control_dt = frame_skip * timestep
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt)}
        self.render_mode = render_mode
        self.width, self.height, self.camera_name = int(width), int(height), camera_name
        self.home_noise_rad = float(home_noise_rad)
        self.success_position_m = float(success_position_m)
        self.success_orientation_rad = math.radians(success_orientation_deg)
        self.ground_height_m = float(ground_height_m)
        self.max_ee_speed_mps = float(max_ee_speed_mps)
        self.workspace = workspace or Workspace()

        r = self.robot
        self.action_space = spaces.Box(
            low=np.append(r.joint_vel_low, r.finger_vel_low).astype(np.float32),
            high=np.append(r.joint_vel_high, r.finger_vel_high).astype(np.float32),
            dtype=np.float32,
        )
        self._act_low = self.action_space.low.astype(np.float64)
        self._act_high = self.action_space.high.astype(np.float64)

        self._mocap = {n: int(self.model.body(n).mocapid[0]) for n in OBJECT_NAMES}
        self._object_half_height = {n: self._half_height(n) for n in OBJECT_NAMES}
        self._object_radius = {n: self._footprint_radius(n) for n in OBJECT_NAMES}
        self._hidden_pos = np.array([0.0, 0.0, -2.0])
        self._ik_data = mujoco.MjData(self.model)
        self._renderer = None
        self._time_s = 0.0
        self._last_violations: dict[str, bool] = {}

    # -- model facts ---------------------------------------------------------------
    def _half_height(self, name: str) -> float:
        g = self.model.geom(name)
        return float(g.size[2] if g.type[0] == mujoco.mjtGeom.mjGEOM_BOX else g.size[1])

    def _footprint_radius(self, name: str) -> float:
        g = self.model.geom(name)
        if g.type[0] == mujoco.mjtGeom.mjGEOM_BOX:
            return float(math.hypot(g.size[0], g.size[1]))
        return float(g.size[0])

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
        ctrl = self.data.ctrl
        ctrl[self.robot._arm_ctrl] = action[:6]
        ctrl[self.robot._finger_ctrl] = action[6]
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        # mj_step leaves positions of the last substep's start; refresh the kinematics
        # and velocities so the observation is consistent with qpos/qvel.
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_comVel(self.model, self.data)
        self._time_s += self.control_dt

    # -- reset helpers -------------------------------------------------------------
    def _reset_robot(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        q = HOME_QPOS + self.home_noise_rad * self.np_random.standard_normal(6)
        self.robot.set_state(q, finger_qpos=self.robot.finger_low + 0.05)
        self._time_s = 0.0

    def _sample_objects(self, n: int, max_tries: int = 200) -> list[str]:
        """Place ``n`` distinct, seeded-random objects on the table; hide the rest.

        Returns:
            The names of the placed objects, in placement order.
        """
        if not 1 <= n <= len(OBJECT_NAMES):
            raise ValueError(f"number of objects must be in 1..{len(OBJECT_NAMES)}, got {n}")
        ws = self.workspace
        rng = self.np_random
        names = [OBJECT_NAMES[i] for i in rng.permutation(len(OBJECT_NAMES))[:n]]
        placed: list[np.ndarray] = []
        for _ in range(max_tries):
            placed.clear()
            for _name in names:
                for _ in range(max_tries):
                    xy = np.array([rng.uniform(*ws.x_range_m), rng.uniform(*ws.y_range_m)])
                    radius = float(np.hypot(*xy))
                    if not ws.radius_range_m[0] <= radius <= ws.radius_range_m[1]:
                        continue
                    az = math.atan2(xy[1], xy[0])
                    if all(
                        np.linalg.norm(xy - p) >= ws.min_separation_m
                        and abs(math.remainder(az - math.atan2(p[1], p[0]), math.tau))
                        >= ws.min_azimuth_separation_rad
                        for p in placed
                    ):
                        placed.append(xy)
                        break
                else:
                    break
            if len(placed) == n:
                break
        else:  # pragma: no cover - the workspace is large enough for five objects
            raise RuntimeError("could not place the objects; the workspace is too small")
        for name in OBJECT_NAMES:
            self.data.mocap_pos[self._mocap[name]] = self._hidden_pos
        for name, xy in zip(names, placed, strict=True):
            z = self._object_half_height[name]
            self.data.mocap_pos[self._mocap[name]] = (xy[0], xy[1], z)
            self.data.mocap_quat[self._mocap[name]] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(self.model, self.data)
        return names

    def grasp_pose(self, name: str, yaw_noise_rad: float = 0.0) -> np.ndarray:
        """Grasp pose (7,) = position + quaternion (w first) of a placed object.

        The hand approaches horizontally at the object's centroid (raised to the
        workspace's minimum grasp height), pointing away from the arm's axis.
        """
        pos = self.data.mocap_pos[self._mocap[name]].copy()
        pos[2] = max(pos[2], self.workspace.min_grasp_height_m)
        yaw = math.atan2(pos[1], pos[0]) + yaw_noise_rad
        return np.concatenate([pos, mat_to_quat(side_grasp_rotation(yaw))])

    def sample_scene(
        self, n: int, n_checked: int | None = None, max_tries: int = 50
    ) -> tuple[list[str], np.ndarray]:
        """Place ``n`` objects and draw a grasp pose for each, the first ``n_checked``
        (default all) checked reachable by IK.

        Returns:
            Object names and their grasp poses (n, 7); a placement with an unreachable
            checked grasp is drawn again.
        """
        noise = self.workspace.approach_yaw_noise_rad
        n_checked = n if n_checked is None else n_checked
        for _ in range(max_tries):
            names = self._sample_objects(n)
            poses = [self.grasp_pose(name, self.np_random.uniform(-noise, noise)) for name in names]
            if all(self.solve_ik(p) is not None for p in poses[:n_checked]):
                return names, np.array(poses)
        raise RuntimeError(f"no reachable placement of {n} objects in {max_tries} tries")

    def solve_ik(
        self,
        pose: np.ndarray,
        q0: np.ndarray | None = None,
        iterations: int = 150,
        tol_m: float = 1e-3,
        tol_rad: float = math.radians(0.5),
    ) -> np.ndarray | None:
        """Damped-least-squares IK on MuJoCo's site Jacobian inside the thesis joint
        boxes and the model's limits; ``None`` if the pose is not reached.

        Uses a scratch ``MjData``; the simulation state is untouched.
        """
        m, d = self.model, self._ik_data
        r = self.robot
        low = np.maximum(THESIS_JOINT_LOW, r.joint_low)
        high = np.minimum(THESIS_JOINT_HIGH, r.joint_high)
        q = np.clip(HOME_QPOS if q0 is None else q0, low, high).astype(float)
        target_p = np.asarray(pose[:3], dtype=float)
        target_q = np.asarray(pose[3:7], dtype=float)
        jp = np.zeros((3, m.nv))
        jr = np.zeros((3, m.nv))
        cur_q = np.empty(4)
        for _ in range(iterations):
            d.qpos[r.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            e_p = target_p - d.site_xpos[r.ee_site]
            mujoco.mju_mat2Quat(cur_q, d.site_xmat[r.ee_site])
            err_rot = rotation_error(target_q, cur_q)
            if np.linalg.norm(e_p) < tol_m and np.linalg.norm(err_rot) < tol_rad:
                return q
            mujoco.mj_jacSite(m, d, jp, jr, r.ee_site)
            jac = np.vstack([jp[:, r.dof_adr], jr[:, r.dof_adr]])
            err = np.concatenate([e_p, err_rot])
            step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
            q = np.clip(q + np.clip(step, -0.3, 0.3), low, high)
        return None

    @staticmethod
    def pose_space(n: int | None = None) -> spaces.Box:
        """Box of one EE pose (7,) or of ``n`` poses (n, 7): position in +-3 m, unit
        quaternion components in [-1, 1]."""
        high = np.array([3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 1.0])
        if n is not None:
            high = np.tile(high, (n, 1))
        return spaces.Box(-high, high, dtype=np.float64)

    # -- goals and safety ----------------------------------------------------------
    def ee_pose(self) -> np.ndarray:
        """Current EE pose (7,): position + unit quaternion, w first."""
        return np.concatenate([self.robot.ee_pos, self.robot.ee_quat])

    def goal_errors(self, achieved: np.ndarray, desired: np.ndarray) -> tuple[Any, Any]:
        """Position (m) and orientation (rad) errors; works on (..., 7) batches."""
        achieved = np.asarray(achieved, dtype=float)
        desired = np.asarray(desired, dtype=float)
        pos = np.linalg.norm(achieved[..., :3] - desired[..., :3], axis=-1)
        ori = quat_angle(achieved[..., 3:7], desired[..., 3:7])
        return pos, ori

    @staticmethod
    def pose_errors(achieved, desired) -> tuple[float, float]:
        """Position (m) and orientation (rad) errors of one pose against one goal, in
        plain float arithmetic (the per-step path; ``goal_errors`` is the batch one)."""
        ax, ay, az, aw, a1, a2, a3 = (float(v) for v in achieved)
        dx, dy, dz, dw, d1, d2, d3 = (float(v) for v in desired)
        pos = math.sqrt((ax - dx) ** 2 + (ay - dy) ** 2 + (az - dz) ** 2)
        if aw * dw + a1 * d1 + a2 * d2 + a3 * d3 < 0.0:
            aw, a1, a2, a3 = -aw, -a1, -a2, -a3
        diff = math.sqrt((dw - aw) ** 2 + (d1 - a1) ** 2 + (d2 - a2) ** 2 + (d3 - a3) ** 2)
        total = math.sqrt((dw + aw) ** 2 + (d1 + a1) ** 2 + (d2 + a2) ** 2 + (d3 + a3) ** 2)
        return pos, 4.0 * math.atan2(diff, total)  # same formula as kinematics.quat_angle

    def is_reached(self, achieved: np.ndarray, desired: np.ndarray):
        """Success test of a pose against a goal; vectorised."""
        pos, ori = self.goal_errors(achieved, desired)
        return (pos < self.success_position_m) & (ori < self.success_orientation_rad)

    def safety_info(self, state: np.ndarray) -> dict[str, Any]:
        """EE speed and the safety flags (ground, joint limits, EE speed) of a robot
        state vector (``jaco_env.robot.STATE_LAYOUT``)."""
        vx, vy, vz = state[22:25].tolist()
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        return {
            "ee_speed_mps": speed,
            "violation_ground": bool(state[17] < self.ground_height_m),
            "violation_joint_limits": self.robot.joint_limit_violation(state[0:6]),
            "violation_speed": speed > self.max_ee_speed_mps,
        }

    # -- rendering -----------------------------------------------------------------
    def render(self):
        """Render per ``render_mode``: ``rgb_array`` (H, W, 3) uint8 and ``depth_array``
        (H, W) float32 in metres from ``camera_name`` (MuJoCo's ``Renderer``), ``human``
        in a MuJoCo window (Gymnasium's ``MujocoRenderer``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; nothing to render")
            return None
        if self.render_mode == "human":
            if self._renderer is None:
                from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

                self._renderer = MujocoRenderer(self.model, self.data)
            return self._renderer.render("human")
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
            if self.render_mode == "depth_array":
                self._renderer.enable_depth_rendering()
        self._renderer.update_scene(self.data, camera=self.camera_name)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
