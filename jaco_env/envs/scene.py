"""The work table: where the graspable objects go, their grasp poses, and the IK check
that a grasp is reachable inside the thesis joint boxes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from jaco_env import HOME_QPOS
from jaco_env.kinematics import (
    THESIS_JOINT_HIGH_RAD,
    THESIS_JOINT_LOW_RAD,
    damped_least_squares,
    mat_to_quat,
    rotation_error,
)
from jaco_env.robot import JacoRobot

#: Graspable objects of the scene (body and geom names in ``scene.xml``).
OBJECT_NAMES = ("bottle", "cup", "box", "can", "jar")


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


class TableScene:
    """Places the objects of ``scene.xml`` (mocap bodies) on the table and finds their
    grasp poses; all randomness from the generator each call is given.

    Args:
        robot: the arm, in the model and data whose objects are placed.
        workspace: where objects go on the table.
    """

    def __init__(self, robot: JacoRobot, workspace: Workspace | None = None):
        self.robot = robot
        self.model, self.data = robot.model, robot.data
        self.workspace = workspace or Workspace()
        self._mocap = {n: int(self.model.body(n).mocapid[0]) for n in OBJECT_NAMES}
        self._half_height = {n: self._geom_half_height(n) for n in OBJECT_NAMES}
        self._hidden_pos = np.array([0.0, 0.0, -2.0])
        self._ik_data = mujoco.MjData(self.model)
        self.approach_yaw_rad: dict[str, float] = {}
        """Approach offset from the radial (rad) of each object's grasp in the latest
        :meth:`sample`: the task's choice of side, which a perceived grasp shares."""

    def _geom_half_height(self, name: str) -> float:
        g = self.model.geom(name)
        return float(g.size[2] if g.type[0] == mujoco.mjtGeom.mjGEOM_BOX else g.size[1])

    def place_objects(self, rng: np.random.Generator, n: int, max_tries: int = 200) -> list[str]:
        """Place ``n`` distinct, seeded-random objects on the table; hide the rest.

        Returns:
            The names of the placed objects, in placement order.
        """
        if not 1 <= n <= len(OBJECT_NAMES):
            raise ValueError(f"number of objects must be in 1..{len(OBJECT_NAMES)}, got {n}")
        ws = self.workspace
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
        self._put_objects(names, placed)
        return names

    def _put_objects(self, names: list[str], xy: list[np.ndarray]) -> None:
        """Stand the objects ``names`` upright on the table at the centres ``xy`` (m),
        hide the others, and run ``mj_forward`` (a hook for scenes whose objects are
        not mocap bodies)."""
        for name in OBJECT_NAMES:
            self.data.mocap_pos[self._mocap[name]] = self._hidden_pos
        for name, (x, y) in zip(names, xy, strict=True):
            z = self._half_height[name]
            self.data.mocap_pos[self._mocap[name]] = (x, y, z)
            self.data.mocap_quat[self._mocap[name]] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(self.model, self.data)

    def object_position(self, name: str) -> np.ndarray:
        """Centre (3,) of an object's body (m, base frame), a new array."""
        return self.data.mocap_pos[self._mocap[name]].copy()

    def grasp_pose(self, name: str, yaw_noise_rad: float = 0.0) -> np.ndarray:
        """Grasp pose (7,) = position + quaternion (w first) of a placed object.

        The hand approaches horizontally at the object's centroid (raised to the
        workspace's minimum grasp height), pointing away from the arm's axis.
        """
        pos = self.object_position(name)
        pos[2] = max(pos[2], self.workspace.min_grasp_height_m)
        yaw = math.atan2(pos[1], pos[0]) + yaw_noise_rad
        return np.concatenate([pos, mat_to_quat(side_grasp_rotation(yaw))])

    def sample(
        self, rng: np.random.Generator, n: int, n_checked: int | None = None, max_tries: int = 50
    ) -> tuple[list[str], np.ndarray]:
        """Place ``n`` objects and draw a grasp pose for each, the first ``n_checked``
        (default all) checked reachable by IK.

        Returns:
            Object names and their grasp poses (n, 7); a placement with an unreachable
            checked grasp is drawn again. Each grasp's approach offset from the radial
            (rad) is kept in :attr:`approach_yaw_rad`.
        """
        noise = self.workspace.approach_yaw_noise_rad
        n_checked = n if n_checked is None else n_checked
        for _ in range(max_tries):
            names = self.place_objects(rng, n)
            offsets = [rng.uniform(-noise, noise) for _ in names]
            poses = [self.grasp_pose(name, o) for name, o in zip(names, offsets, strict=True)]
            if all(self.solve_ik(p) is not None for p in poses[:n_checked]):
                self.approach_yaw_rad = dict(zip(names, offsets, strict=True))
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
        low = np.maximum(THESIS_JOINT_LOW_RAD, r.joint_low)
        high = np.minimum(THESIS_JOINT_HIGH_RAD, r.joint_high)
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
            step = damped_least_squares(jac, err, 0.01)
            q = np.clip(q + np.clip(step, -0.3, 0.3), low, high)
        return None
