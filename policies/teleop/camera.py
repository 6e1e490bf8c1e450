"""The viewer's default camera: a free camera that frames the arm, the work table and
every place an object can stand, seen from behind the arm.

From behind the arm (azimuth -90 deg, looking along -Y) the joystick's mode-1 axes
match the screen: a forward push moves the hand into the screen, a left push to the
left. :func:`frame_points` finds the look-at point and the distance that fit a set of
points into the view; :func:`scene_points` lists the points of the scene to fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from jaco_env import HOME_QPOS
from jaco_env.envs.scene import Workspace
from jaco_env.kinematics import joint_positions

__all__ = [
    "CameraFraming",
    "apply_framing",
    "camera_axes",
    "frame_points",
    "project",
    "scene_points",
]

#: Height above the table (m) the framing keeps in view over every object spot:
#: the tallest object (the bottle with its neck, 0.27 m) plus some air.
OBJECT_TOP_M = 0.3
#: Height (m) kept in view above the arm's highest joint at home, for its motion.
ARM_HEADROOM_M = 0.15


@dataclass(frozen=True)
class CameraFraming:
    """A MuJoCo free camera (``mjvCamera`` with ``type = mjCAMERA_FREE``)."""

    lookat: tuple[float, float, float]
    """Point the camera orbits and looks at (m, world frame)."""
    distance_m: float
    """Distance of the camera from ``lookat`` (m)."""
    azimuth_deg: float
    """Heading of the view direction about +Z from +X (deg); -90 looks along -Y."""
    elevation_deg: float
    """Pitch of the view direction (deg); negative looks down."""


def camera_axes(azimuth_deg: float, elevation_deg: float) -> tuple[np.ndarray, ...]:
    """``(forward, right, up)`` unit vectors of a free camera, as MuJoCo computes them."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    return forward, np.cross(forward, up), up


def project(points: np.ndarray, framing: CameraFraming, fovy_deg: float) -> np.ndarray:
    """Image coordinates (n, 2) of world points: ``(right, up)`` over the half-height of
    the view at each point's depth (so |up| <= 1 is inside vertically, |right| <=
    aspect inside horizontally); NaN for a point behind the camera."""
    forward, right, up = camera_axes(framing.azimuth_deg, framing.elevation_deg)
    eye = np.asarray(framing.lookat) - framing.distance_m * forward
    rel = np.atleast_2d(points) - eye
    depth = rel @ forward
    half = math.tan(math.radians(fovy_deg) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([rel @ right, rel @ up], axis=1) / (depth[:, None] * half)
    out[depth <= 0] = np.nan
    return out


def frame_points(
    points: np.ndarray,
    fovy_deg: float,
    aspect: float,
    azimuth_deg: float = -90.0,
    elevation_deg: float = -35.0,
    margin: float = 0.08,
    iterations: int = 8,
) -> CameraFraming:
    """The closest free camera with the given angles that shows every point.

    The look-at point is moved in the image plane until the points' extents are
    centred, then the distance is the smallest that keeps each point ``margin`` (a
    fraction of the half-height and half-width) inside the border.

    Args:
        points: (n, 3) world points to keep in view (m).
        fovy_deg: vertical field of view (deg): ``model.vis.global_.fovy``.
        aspect: width / height of the viewport.
        azimuth_deg: heading of the view direction (deg).
        elevation_deg: pitch of the view direction (deg), negative down.
        margin: free border (fraction of the half-extents).
        iterations: centring passes.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    forward, right, up = camera_axes(azimuth_deg, elevation_deg)
    ty = math.tan(math.radians(fovy_deg) / 2.0) * (1.0 - margin)
    tx = ty * aspect
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    for _ in range(iterations):
        distance, sx, sy, depth = _fit(pts - center, forward, right, up, tx, ty)
        # Move the look-at point by the offset of the extremes' midpoint, at mean depth.
        mid = float(np.mean(depth))
        center = center + 0.5 * mid * (right * (sx.max() + sx.min()) * tx)
        center = center + 0.5 * mid * (up * (sy.max() + sy.min()) * ty)
    distance = _fit(pts - center, forward, right, up, tx, ty)[0]
    return CameraFraming(tuple(float(c) for c in center), distance, azimuth_deg, elevation_deg)


def _fit(rel, forward, right, up, tx, ty):
    """Smallest distance that keeps points ``rel`` (relative to the look-at point)
    within ``tx``, ``ty`` (tangents of the half-angles), and their image coordinates
    and depths there."""
    along, across, vert = rel @ forward, rel @ right, rel @ up
    # A point is inside if |across| <= tx (distance + along), and the same for vert.
    distance = float(max(np.max(np.abs(across) / tx - along), np.max(np.abs(vert) / ty - along)))
    depth = distance + along
    return distance, across / (depth * tx), vert / (depth * ty), depth


def scene_points(model: mujoco.MjModel, workspace: Workspace | None = None) -> np.ndarray:
    """Points (n, 3) the default view keeps in sight (m): the arm's base and joints at
    the Kinova home pose with headroom, the work table's top corners and the corners of
    the region where objects stand, up to :data:`OBJECT_TOP_M` above the table."""
    ws = workspace or Workspace()
    joints = np.array([np.zeros(3), *joint_positions(np.asarray(HOME_QPOS))])
    top = joints[np.argmax(joints[:, 2])] + (0.0, 0.0, ARM_HEADROOM_M)
    table = model.geom("table")
    pos, size = table.pos, table.size
    table_top = pos[2] + size[2]
    corners = [
        (pos[0] + sx * size[0], pos[1] + sy * size[1], table_top)
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    spots = [(x, y, table_top + OBJECT_TOP_M) for x in ws.x_range_m for y in ws.y_range_m]
    return np.vstack([joints, top, corners, spots])


def apply_framing(cam: mujoco.MjvCamera, framing: CameraFraming) -> None:
    """Make ``cam`` the free camera of ``framing`` (the viewer's ``handle.cam``)."""
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.fixedcamid = -1
    cam.trackbodyid = -1
    cam.lookat[:] = framing.lookat
    cam.distance = framing.distance_m
    cam.azimuth = framing.azimuth_deg
    cam.elevation = framing.elevation_deg
