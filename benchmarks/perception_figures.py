"""The figures of ``benchmarks.perception``: the thesis's Fig. 4-1 (the camera view and
the point cloud with the calibration points) and Fig. 4-2 (an object's cloud with each
method's grasp frame), rendered headless (``benchmarks.perception_report`` writes the
summary and the report)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from jaco_env.perception.calibration import CALIBRATION_QPOS
from jaco_env.perception.cloud import depth_to_points, transform_points
from jaco_env.perception.grasp import quat_to_mat


def _save(fig, path) -> None:
    """Lay out, write ``path`` (110 dpi) and close ``fig``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_calibration(frame, calibration, marker_cam, marker_robot, path) -> None:
    """Fig. 4-1: (a) the RGB view with the marker, (b) the point cloud in the robot
    frame with the four calibration points (clicked, mapped; and by kinematics)."""
    fig = plt.figure(figsize=(13, 5.2))
    ax = fig.add_subplot(1, 2, 1)
    ax.imshow(frame.rgb)
    ax.set_title("(a) RGB view: the red marker at calibration pose 1")
    ax.axis("off")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d", computed_zorder=False)
    pts, pix = depth_to_points(frame.depth_m, frame.intrinsics, 2, calibration.base_from_optical)
    keep = ((pts[:, 0] > -0.5) & (pts[:, 0] < 0.6) & (pts[:, 1] > -0.95) & (pts[:, 1] < 0.3)) & (
        (pts[:, 2] > -0.02) & (pts[:, 2] < 0.6)
    )
    colours = frame.rgb.reshape(-1, 3)[pix[keep]] / 255.0
    ax3.scatter(*pts[keep].T, c=colours, s=0.6, depthshade=False, zorder=1)
    mapped = transform_points(calibration.base_from_link, marker_cam)
    ax3.scatter(
        *marker_robot.T,
        s=90,
        facecolors="none",
        edgecolors="k",
        linewidths=1.5,
        label="marker by kinematics",
        zorder=3,
    )
    ax3.scatter(*mapped.T, s=40, c="r", marker="x", label="mean of 5 clicks, calibrated", zorder=4)
    for i, p in enumerate(marker_robot):
        ax3.text(p[0], p[1], p[2] + 0.04, f"p{i + 1}", fontsize=10, zorder=5)
    camera = calibration.base_from_optical[:3, 3]
    ax3.view_init(elev=35, azim=float(np.degrees(np.arctan2(camera[1] + 0.5, camera[0]))))
    ax3.set_box_aspect((1.1, 1.25, 0.6))
    ax3.set_title(f"(b) point cloud, robot frame ({len(CALIBRATION_QPOS)} calibration points)")
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.legend(loc="upper left", fontsize=8)
    _save(fig, path)


def figure_grasp(results: dict, name: str, true_goal: np.ndarray, viewpoint, path) -> None:
    """Fig. 4-2: one object's cloud with each method's grasp frame and contacts, seen
    from the camera's side; the true grasp frame dashed."""
    fig = plt.figure(figsize=(12, 5.8))
    sight = np.asarray(true_goal[:3]) - np.asarray(viewpoint)
    azimuth = float(np.degrees(np.arctan2(-sight[1], -sight[0])))
    for k, (method, result) in enumerate(results.items()):
        obj = result.by_name().get(name)
        ax = fig.add_subplot(1, len(results), k + 1, projection="3d")
        if obj is None:
            ax.set_title(f"{method}: {name} not found")
            continue
        p = obj.points_m
        ax.scatter(*p.T, s=3, c="0.55", alpha=0.5, depthshade=False)
        for goal, style, width in ((obj.goal, "-", 2.5), (true_goal, "--", 1.2)):
            rot = quat_to_mat(goal[3:])
            for axis, colour in zip(range(3), "rgb", strict=True):
                end = goal[:3] + 0.06 * rot[:, axis]
                ax.plot(*np.stack([goal[:3], end]).T, style, c=colour, lw=width)
        ax.scatter(*obj.contacts_m.T, s=70, c="m", marker="D", label="contacts")
        ax.scatter(*obj.goal[:3], s=40, c="k", label="grasp point")
        pos_mm = np.linalg.norm(obj.goal[:3] - true_goal[:3]) * 1e3
        ax.set_title(
            f"{method}: {name}, {pos_mm:.1f} mm from the true grasp\n"
            "hand x red, y green, z (approach) blue; dashed: truth",
            fontsize=10,
        )
        lo, hi = p.min(axis=0), p.max(axis=0)
        mid, half = (lo + hi) / 2, max(hi - lo) / 2 + 0.04
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(max(mid[2] - half, 0.0), mid[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=20, azim=azimuth)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(loc="upper left", fontsize=8)
    _save(fig, path)


__all__ = ["figure_calibration", "figure_grasp"]
