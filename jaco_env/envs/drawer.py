"""``JacoDrawer-v0``: grasp the handle of a drawer in a desk cabinet on the table, pull
the drawer open by at least 15 cm without pulling harder than the force bound, and let
go.

The env is a :class:`jaco_env.tasks.DrawerTask` with no operator, in the drawer scene
(``scene_drawer.xml``: ``scene_pickup.xml``, whose objects wait on the side table, and
the cabinet with its drawer on a slide joint; :mod:`jaco_env.tasks.drawer` documents
the cabinet, the drawer's physics, the measurements and the default force bound).

Observation (Dict, float64):

- ``observation`` (28,): the robot state, as in every env;
- ``achieved_goal`` (7,): the EE pose; ``desired_goal`` (7,): the handle's grasp pose
  now (the bar's centre, the side grasp with the approach axis into the cabinet): the
  pose at reset (the true one, or the perceived one with ``goal_source="camera"``)
  carried along ``drawer_axis`` by the opening (m, from the slide joint: the
  simulator's, as the pick-up's ``object_pose``);
- ``drawer_axis`` (3,): the drawer's opening direction (unit, base frame): the
  reset's handle grasp pose's approach axis reversed (the perceived one with the
  camera; ``info["drawer_axis"]`` is the true one);
- ``drawer_opening_m`` (1,): how far the drawer is open (m; 0 closed, 0.22 at its stop);
- ``finger_contacts`` (3,): 1.0 where finger 1 (the thumb), 2 or 3 touches the handle;
- ``pull_force_n`` (1,): the hand's pull on the drawer (N, below; a wrist
  force-torque sensor on a real rig), clipped to +-1000;
- ``obstacles``: the cabinet's carcass as four upright capsules (``jaco_env.obstacles``),
  placed from the handle's grasp pose at reset (the perceived one with the camera;
  none if the camera found no handle), then zero rows.

Action: as ``JacoPickUp-v0``: six joint velocities and one finger velocity (rad/s,
positive closes), with the KG-3's worm-gear hand (an idle finger command keeps the grip).

Success (:class:`jaco_env.tasks.DrawerTask`): the drawer is open by ``open_m`` (0.15 m)
or more, no arm geom touches the drawer or its handle, and the force bound
(``pull_force_bound_n``, 40 N) was never exceeded; it holds while that holds
(``terminate_on_success`` ends the episode there).

``info``: ``is_success``, ``is_grasped`` (the thumb and another finger on the handle),
``is_released``, ``drawer_opening_m``, ``pull_force_n`` (the net contact force of the
arm's geoms on the drawer and its handle along the opening direction, N, negative
pushing it shut; MuJoCo's ``mj_contactForce``; the largest in magnitude over the
control step's physics steps), ``max_pull_force_n`` (its largest magnitude since the
reset), ``pull_force_exceeded`` (latched once a magnitude passed
``pull_force_bound_n``), ``position_error_m`` and
``orientation_error_rad`` (EE to the handle's true grasp pose now), ``drawer_axis``,
``target_object`` and ``goal_object`` (``"handle"``), ``true_goal_pose`` (the handle's
grasp pose at reset), ``goal_found``, ``objects_not_found``, ``objects_touched``
(``("handle",)`` while an arm geom touches the drawer), ``time_s``, the safety flags
and the reward terms.

Reward (named terms, each in ``info`` as ``reward_<name>``): dense: ``reach`` = -(EE
position error + ``orientation_weight`` x orientation error) to the handle's grasp pose
until it is grasped or the drawer is open, ``grasp`` = +0.5 while grasped, ``open`` =
+5 x the opening (m, capped at ``open_m``), ``force`` = -1 once the bound was exceeded,
``success`` = +1 on success. Sparse: ``success`` = -1 until success, then 0.
``compute_reward(achieved_goal, desired_goal, info)`` gives the same from an
observation's goals and the step's ``info``.

Reset: Kinova home plus seeded noise; the objects parked; the cabinet's pose drawn
(front centre x 0.26-0.33 m, y -0.575 to -0.545 m, yaw +-0.1 rad; the handle's grasp
IK-checked reachable closed and 0.20 m open); the drawer closed and still. Everything
is deterministic under the seed.

``goal_source="camera"``: the D435 captures the scene once at reset and the handle is
found in the depth image (:func:`perceive_handle`): the points standing proud of the
drawer front, as an upright bar; ``info["goal_found"]`` is False and ``desired_goal``
the EE pose if it finds none.

Args:
    reward_type: ``"dense"`` or ``"sparse"``.
    orientation_weight: metres of position error worth one radian (dense reward).
    open_m: opening that counts as open (m, under the 0.22 m travel).
    pull_force_bound_n: bound on the hand's pull on the drawer (N, either way; 40).
    terminate_on_success: end the episode on success.
    **kwargs: forwarded to :class:`JacoBaseEnv` (control_dt, render_mode, ...).
"""

from __future__ import annotations

import math
import time
from typing import Any

import mujoco
import numpy as np

from jaco_env.envs.goals import ObservedGoals
from jaco_env.envs.jaco import GoalRewardMixin, JacoEnv
from jaco_env.envs.scene import side_grasp_rotation
from jaco_env.kinematics import mat_to_quat
from jaco_env.operators import NoOperator
from jaco_env.perception.calibration import CameraCalibration
from jaco_env.perception.camera import Frame
from jaco_env.perception.pipeline import PerceivedObject, PerceptionConfig, PerceptionResult
from jaco_env.perception.segmentation import segment_scene
from jaco_env.perception.zapata import GraspEstimate
from jaco_env.robot import STATE_EE_POSE
from jaco_env.tasks.drawer import HANDLE, DrawerTask

#: RANSAC iterations of the drawer front's plane.
PLANE_ITERATIONS = 200
#: Inlier distance of that plane (m).
PLANE_TOLERANCE_M = 0.004
#: The handle's bar is what stands this far proud of the drawer front (m): past its
#: standoffs' 5.5 cm less the bar's radius, short of the bar's 4.4-6.6 cm.
HANDLE_PROUD_M = 0.048
#: Fewest points (decimated) of a bar that counts as the handle.
HANDLE_MIN_POINTS = 20


class JacoDrawerEnv(GoalRewardMixin, JacoEnv):
    """Pull the drawer open by its handle within the force bound and let go; the
    observation, action, success rule, ``info``, reward and reset are in the module
    docstring (:mod:`jaco_env.envs.drawer`)."""

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        open_m: float = 0.15,
        pull_force_bound_n: float = 40.0,
        terminate_on_success: bool = False,
        **kwargs: Any,
    ):
        task = DrawerTask(reward_type, orientation_weight, open_m, pull_force_bound_n)
        super().__init__(task, NoOperator(1, terminate_on_success), **kwargs)

    # -- the physics: the force on the drawer at every physics step ----------------
    def _apply_action(self, action: np.ndarray) -> None:
        # JacoBaseEnv._apply_action's physics, one step at a time, so that the task
        # sees the force of each (a spike lasts a few milliseconds).
        finger = self.task.command_fingers(action[6])
        self.robot.set_ctrl(action[:6], finger)
        m, d = self.model, self.data
        for _ in range(self.frame_skip):
            mujoco.mj_step(m, d)
            self.task.sample_force()
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        self._time_s += self._dt

    # -- the cabinet as obstacles, the handle as the touched object ----------------
    def _placed_obstacles(self) -> np.ndarray:
        observed = getattr(self, "observed", None)
        if observed is None or not observed.found[0]:  # no cabinet the robot knows of
            return np.zeros((0, 5))
        return self.task.cabinet_obstacles(self.observed.poses[0])

    def touched_objects(self) -> tuple[str, ...]:
        return (HANDLE,) if self.task.touching else ()

    # -- the camera's view of the handle -------------------------------------------
    def observe_goals(self, names, true_poses) -> ObservedGoals:
        """The handle's goal as the goal source shows it: the truth, or the handle the
        camera finds (:func:`perceive_handle`; the EE pose and ``goal_found`` False if
        it finds none).

        Raises:
            RuntimeError: the camera sees nothing standing on the table.
        """
        source = self.goal_source
        if not source.perceived:
            return super().observe_goals(names, true_poses)
        if not source.seeded:
            source.reseed(-1)
        rng = source._rng  # the source's perception stream, seeded at reset
        frame = source.camera.capture(self.data, rng)
        try:
            result = perceive_handle(frame, source.calibration, rng)
        except ValueError as err:
            raise RuntimeError(f"goal_source='camera' sees nothing to perceive ({err})") from err
        source.last_result = result
        found = np.array([bool(result.objects)])
        found.flags.writeable = False
        if result.objects:
            poses = result.goals()[:1].copy()
        else:
            poses = self.robot.state_vector()[STATE_EE_POSE][None].copy()
        return ObservedGoals(poses, found, () if found[0] else tuple(names), perceived=True)


def _vertical_plane(xy: np.ndarray, camera_xy: np.ndarray, rng: np.random.Generator):
    """RANSAC of the vertical plane with the most points of ``xy`` (n, 2) within
    :data:`PLANE_TOLERANCE_M` whose normal, turned toward the camera, faces the arm's
    axis (within 60 deg): the cabinet's front, not its side. Returns the unit normal
    (2,) and a point (2,) of the least-squares fit to its inliers, or None."""
    best_count, best = 0, None
    n = xy.shape[0]
    for _ in range(PLANE_ITERATIONS):
        i, j = rng.integers(n, size=2)
        d = xy[j] - xy[i]
        length = math.hypot(d[0], d[1])
        if length < 0.05:
            continue
        normal = np.array([-d[1], d[0]]) / length
        if normal @ (camera_xy - xy[i]) < 0:
            normal = -normal
        if normal @ -xy[i] < 0.5 * float(np.linalg.norm(xy[i])):
            continue
        count = int(np.count_nonzero(np.abs((xy - xy[i]) @ normal) < PLANE_TOLERANCE_M))
        if count > best_count:
            best_count, best = count, (normal, xy[i])
    if best is None:
        return None
    normal, point = best
    inliers = xy[np.abs((xy - point) @ normal) < 1.5 * PLANE_TOLERANCE_M]
    centre = inliers.mean(axis=0)
    fitted = np.linalg.svd(inliers - centre)[2][1]  # the direction of least spread
    return fitted * np.sign(fitted @ normal), centre


def perceive_handle(
    frame: Frame,
    calibration: CameraCalibration,
    rng: np.random.Generator,
    config: PerceptionConfig | None = None,
) -> PerceptionResult:
    """Find the drawer's handle in a depth frame, and its grasp (robot base frame).

    The thesis chain's scene step (:func:`jaco_env.perception.segmentation.segment_scene`:
    crop, table plane, clusters) gives the cabinet as the largest cluster; a RANSAC
    over its points finds the vertical face that looks at the camera and the arm (the
    drawer front, :func:`_vertical_plane`); the handle's bar is what stands
    :data:`HANDLE_PROUD_M` to 0.12 m proud of it (the standoffs are shorter). The
    bar's axis: the visible half-cylinder's points lie on average pi/4 of its radius
    nearer the camera than the axis (points spread evenly over the image), the radius
    half their width across the line of sight (widened by the noisy D435's lost edge
    pixels, as the refined method does), its centre height the middle of their
    extent. The grasp is the side grasp there, its approach axis against the face's
    normal.

    Returns:
        A :class:`PerceptionResult` with the handle as its one object, or none.

    Raises:
        ValueError: nothing in the work volume.
    """
    cfg = config or PerceptionConfig()
    start, wall = time.thread_time(), time.perf_counter()
    timings: dict[str, float] = {}
    base_from_optical = calibration.base_from_optical
    seg = segment_scene(
        frame.depth_m, frame.intrinsics, base_from_optical, rng, cfg.segmentation, timings
    )
    objects = []
    camera = base_from_optical[:3, 3]
    plane = (
        _vertical_plane(seg.clusters[0].points[:, :2], camera[:2], rng) if seg.clusters else None
    )
    if plane is not None:
        normal, point = plane
        cluster = seg.clusters[0]
        proud = (cluster.points[:, :2] - point) @ normal
        keep = (proud > HANDLE_PROUD_M) & (proud < 0.12)
        bar = cluster.points[keep]
        if bar.shape[0] >= HANDLE_MIN_POINTS:
            sight = bar[:, :2].mean(axis=0) - camera[:2]
            sight /= np.linalg.norm(sight)
            across = np.array([-sight[1], sight[0]])
            low, high = np.percentile(bar[:, :2] @ across, [1, 99])
            edge = 0.0
            if frame.noisy:
                depth = float(np.median(cluster.points_optical[keep, 2]))
                edge = cfg.edge_loss_px * depth / frame.intrinsics.fx
            radius = 0.5 * (high - low) + edge
            axis_xy = bar[:, :2].mean(axis=0) + math.pi / 4 * radius * sight
            z_low, z_high = np.percentile(bar[:, 2], [1, 99])
            centre = np.array([axis_xy[0], axis_xy[1], 0.5 * (z_low + z_high)])
            rotation = side_grasp_rotation(math.atan2(-normal[1], -normal[0]))
            offset = np.r_[radius * across, 0.0]
            estimate = GraspEstimate(
                position=centre,
                rotation=rotation,
                contacts=np.stack([centre + offset, centre - offset]),
                centroid=bar.mean(axis=0),
                axis=np.array([0.0, 0.0, 1.0]),
                width_m=2.0 * radius,
                rank=float("nan"),
                n_points=int(bar.shape[0]),
            )
            objects.append(
                PerceivedObject(
                    goal=np.concatenate([centre, mat_to_quat(rotation)]),
                    contacts_m=estimate.contacts,
                    centroid_m=estimate.centroid,
                    axis=estimate.axis,
                    width_m=estimate.width_m,
                    points_m=bar,
                    pixels=cluster.pixels[keep],
                    estimate=estimate,
                    shape="cylinder",
                    name=HANDLE,
                )
            )
    timings["total"] = (time.thread_time() - start) * 1e3
    timings["wall"] = (time.perf_counter() - wall) * 1e3
    return PerceptionResult("drawer_handle", tuple(objects), seg.table, frame.timestamp_s, timings)


__all__ = ["JacoDrawerEnv", "perceive_handle"]
