"""The thesis's perception chain in one call: depth frame -> objects -> grasp goals in
the robot base frame, in the environments' goal convention.

    frame = D435Camera(model).capture(data, rng)
    result = perceive_grasps(frame, calibration, method="refined", rng=rng)
    result.goals()          # (n, 7) grasp poses, one per object found

``method="zapata_impata"`` is the faithful method of Zapata-Impata et al. (2019)
computed in the camera's optical frame as the thesis did; ``method="refined"`` fits
each standing object (see :mod:`jaco_env.perception.refined`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from jaco_env.perception.calibration import CameraCalibration
from jaco_env.perception.camera import Frame
from jaco_env.perception.cloud import Plane, transform_points
from jaco_env.perception.grasp import MIN_GRASP_HEIGHT_M, env_goal
from jaco_env.perception.refined import RefinedConfig, refined_grasp
from jaco_env.perception.segmentation import Cluster, SegmentationConfig, segment_scene
from jaco_env.perception.zapata import GraspEstimate, ZapataConfig, zapata_impata_grasp

#: Grasp methods of :func:`perceive_grasps`.
METHODS = ("refined", "zapata_impata")


@dataclass(frozen=True)
class PerceptionConfig:
    """Parameters of the whole chain."""

    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    """The scene step (the faithful method runs it without the footprint merge)."""
    zapata: ZapataConfig = field(default_factory=ZapataConfig)
    """Constants of the faithful method."""
    refined: RefinedConfig = field(default_factory=RefinedConfig)
    """Parameters of the refined fit."""
    min_grasp_height_m: float = MIN_GRASP_HEIGHT_M
    """Grasp heights are raised to this (m), as the environments do."""
    edge_loss_px: float = 1.0
    """Pixels a noisy D435 frame loses at each side of a silhouette (its invalid edge
    pixels); the refined fit widens the silhouette by as much."""


@dataclass(frozen=True)
class PerceivedObject:
    """One object found in a frame, with its grasp (robot base frame)."""

    goal: np.ndarray
    """(7,) grasp pose, position (m) + quaternion (w first), as ``desired_goal``."""
    contacts_m: np.ndarray
    """(2, 3) the two finger contacts (m)."""
    centroid_m: np.ndarray
    """(3,) centroid of the object's points (m)."""
    axis: np.ndarray
    """(3,) the object's axis (unit, up)."""
    width_m: float
    """Distance between the contacts (m)."""
    points_m: np.ndarray
    """(n, 3) the object's points (m)."""
    pixels: np.ndarray
    """(n,) their flat pixel indices ``v * W + u``."""
    estimate: GraspEstimate
    """The method's raw estimate (optical frame for the faithful method, base frame
    for the refined one)."""
    shape: str | None = None
    """Fitted primitive of the refined method (``"cylinder"``/``"box"``)."""
    name: str | None = None
    """Name of the body most of its pixels show, from the frame's segmentation: for
    scoring only, None without ground truth."""
    purity: float = float("nan")
    """Share of its pixels showing that body (scoring only)."""


@dataclass(frozen=True)
class PerceptionResult:
    """What :func:`perceive_grasps` found in one frame."""

    method: str
    """The grasp method used."""
    objects: tuple[PerceivedObject, ...]
    """Objects found, largest cluster first."""
    table: Plane
    """The table plane (robot base frame, normal up)."""
    timestamp_s: float
    """The frame's time (s)."""
    timings_ms: dict[str, float]
    """CPU time of each stage (ms, this thread): deproject, crop, planes, clusters,
    grasps, total; and ``wall``, the elapsed time (ms)."""

    def goals(self) -> np.ndarray:
        """(n, 7) grasp poses of the objects found."""
        return np.array([o.goal for o in self.objects]).reshape(-1, 7)

    def by_name(self) -> dict[str, PerceivedObject]:
        """The largest object per ground-truth name (scoring only)."""
        out: dict[str, PerceivedObject] = {}
        for o in self.objects:
            if o.name is not None and o.name not in out:
                out[o.name] = o
        return out

    def nearest(self, position_m: np.ndarray) -> PerceivedObject | None:
        """The object whose grasp point is nearest ``position_m`` (3,), or None."""
        if not self.objects:
            return None
        d = np.linalg.norm(self.goals()[:, :3] - np.asarray(position_m)[None, :3], axis=1)
        return self.objects[int(np.argmin(d))]


def _name(frame: Frame, pixels: np.ndarray) -> tuple[str | None, float]:
    if frame.labels is None or pixels.size == 0:
        return None, float("nan")
    ids, counts = np.unique(frame.labels.ravel()[pixels], return_counts=True)
    best = int(np.argmax(counts))
    name = frame.label_names[ids[best]] if ids[best] >= 0 else None
    return name, float(counts[best] / counts.sum())


def clear_edges(
    depth_m: np.ndarray,
    pixels: np.ndarray,
    lateral_sign: float,
    stride: int,
    margin_m: float = 0.02,
) -> tuple[bool, bool]:
    """Whether the object's silhouette edges are real: no nearer surface (an occluder)
    borders its leftmost or rightmost pixel of the rows, looking ``stride`` and 2
    ``stride`` pixels beyond. Returned as (low, high) lateral edges: image left is the
    low lateral side when ``lateral_sign`` > 0."""
    w = depth_m.shape[1]
    rows, cols = pixels // w, pixels % w
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    ends = np.r_[starts[1:], rows.size] - 1
    r = rows[starts]
    clear = []
    for edge, sign in ((cols[starts], -1), (cols[ends], 1)):
        own = depth_m[r, edge]
        blocked = np.zeros(r.size, dtype=bool)
        for k in (1, 2):
            beyond = depth_m[r, np.clip(edge + sign * k * stride, 0, w - 1)]
            blocked |= (beyond > 0) & (beyond < own - margin_m)
        clear.append(bool(np.count_nonzero(blocked) <= max(2, 0.1 * r.size)))
    left, right = clear
    return (left, right) if lateral_sign > 0 else (right, left)


def _to_base(estimate: GraspEstimate, base_from_optical: np.ndarray) -> GraspEstimate:
    """An optical-frame estimate's geometry in the robot base frame."""
    rot = base_from_optical[:3, :3]
    return replace(
        estimate,
        position=transform_points(base_from_optical, estimate.position[None])[0],
        rotation=rot @ estimate.rotation,
        contacts=transform_points(base_from_optical, estimate.contacts),
        centroid=transform_points(base_from_optical, estimate.centroid[None])[0],
        axis=rot @ estimate.axis,
    )


def perceive_grasps(
    frame: Frame,
    calibration: CameraCalibration,
    method: str = "refined",
    rng: np.random.Generator | None = None,
    config: PerceptionConfig | None = None,
) -> PerceptionResult:
    """Find the objects on the table in ``frame`` and their grasp goals.

    Args:
        frame: a capture of :class:`~jaco_env.perception.camera.D435Camera`.
        calibration: camera -> robot base (from :func:`~jaco_env.perception.calibrate`).
        method: ``"refined"`` or ``"zapata_impata"``.
        rng: seeds RANSAC (default: a generator seeded with 0).
        config: parameters of the chain.

    Raises:
        ValueError: unknown method, or a frame with no valid depth in the work volume.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    cfg = config or PerceptionConfig()
    rng = np.random.default_rng(0) if rng is None else rng
    start, wall = time.thread_time(), time.perf_counter()
    seg_cfg = cfg.segmentation
    if method == "zapata_impata":
        seg_cfg = replace(seg_cfg, merge_footprints=False)
    timings: dict[str, float] = {}
    base_from_optical = calibration.base_from_optical
    seg = segment_scene(frame.depth_m, frame.intrinsics, base_from_optical, rng, seg_cfg, timings)
    t = time.thread_time()
    objects = []
    for cluster in seg.clusters:
        try:
            estimate, shape = _grasp(frame, cluster, seg.table, base_from_optical, method, cfg)
        except ValueError:
            continue  # too few points or an empty cutting slice: no grasp for it
        # the faithful method works in the optical frame, the refined one in the base frame
        base = _to_base(estimate, base_from_optical) if method == "zapata_impata" else estimate
        name, purity = _name(frame, cluster.pixels)
        objects.append(
            PerceivedObject(
                goal=env_goal(base.position, base.rotation, cfg.min_grasp_height_m),
                contacts_m=base.contacts,
                centroid_m=base.centroid,
                axis=base.axis,
                width_m=estimate.width_m,
                points_m=cluster.points,
                pixels=cluster.pixels,
                estimate=estimate,
                shape=shape,
                name=name,
                purity=purity,
            )
        )
    now = time.thread_time()
    timings["grasps"] = (now - t) * 1e3
    timings["total"] = (now - start) * 1e3
    timings["wall"] = (time.perf_counter() - wall) * 1e3
    return PerceptionResult(method, tuple(objects), seg.table, frame.timestamp_s, timings)


def _grasp(frame, cluster: Cluster, table: Plane, base_from_optical, method, cfg):
    """The grasp of one cluster with ``method``; the refined one also names its shape."""
    if method == "zapata_impata":
        rot = base_from_optical[:3, :3]
        estimate = zapata_impata_grasp(
            cluster.points_optical, rot.T @ table.normal, config=cfg.zapata
        )
        return estimate, None
    stride = cfg.segmentation.stride
    # The fit's lateral axis (up x line of sight) against image x: which side is low.
    sight = cluster.points.mean(axis=0) - base_from_optical[:3, 3]
    lateral = np.cross(table.normal, sight)
    clear = clear_edges(
        frame.depth_m, cluster.pixels, float(lateral @ base_from_optical[:3, 0]), stride
    )
    edge = 0.0
    if frame.noisy and cfg.edge_loss_px > 0:
        edge = (
            cfg.edge_loss_px * float(np.median(cluster.points_optical[:, 2])) / frame.intrinsics.fx
        )
    estimate, fit = refined_grasp(
        cluster.points,
        table,
        viewpoint=base_from_optical[:3, 3],
        edge_loss_m=edge,
        clear_edges=clear,
        config=cfg.refined,
    )
    return estimate, fit.shape


__all__ = [
    "METHODS",
    "PerceivedObject",
    "PerceptionConfig",
    "PerceptionResult",
    "clear_edges",
    "perceive_grasps",
]
