"""Scene segmentation: the depth image becomes a table plane and one cluster per object.

The scene step of Zapata-Impata et al. (2019): drop invalid points, crop to the work
volume, remove the dominant planes by RANSAC (the table top and the arm's bench share
the plane z = 0 here), keep what stands above the table, and split it by Euclidean
clustering. Crop and planes are computed in the robot base frame through the
calibration, so the work volume is stated where it is known.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from jaco_env.perception.cloud import (
    Plane,
    depth_to_points,
    euclidean_clusters,
    ransac_plane,
    transform_points,
    voxel_downsample,
)


@dataclass(frozen=True)
class WorkVolume:
    """Axis-aligned box of the robot base frame holding the table top (m)."""

    x_m: tuple[float, float] = (-0.50, 0.60)
    """x range (m)."""
    y_m: tuple[float, float] = (-0.95, -0.15)
    """y range (m); the table is in front of the arm, at -y."""
    z_m: tuple[float, float] = (-0.05, 0.40)
    """z range (m): from just under the table top to above the tallest object."""

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Mask (n,) of the points (n, 3) inside the box."""
        mask = np.ones(points.shape[0], dtype=bool)
        for i, (lo, hi) in enumerate((self.x_m, self.y_m, self.z_m)):
            c = points[:, i]
            mask &= (c >= lo) & (c <= hi)
        return mask


@dataclass(frozen=True)
class SegmentationConfig:
    """Parameters of the scene step."""

    stride: int = 2
    """Decimation of the depth image (every n-th row and column), as RealSense's
    decimation filter; 2 at 640 x 480 keeps a point every 3 mm at 1 m."""
    work_volume: WorkVolume = field(default_factory=WorkVolume)
    """Crop box in the robot base frame."""
    plane_iterations: int = 50
    """RANSAC iterations per plane."""
    plane_threshold_m: float = 0.02
    """RANSAC inlier distance (m)."""
    max_planes: int = 1
    """Planes removed at most: the table top first, then e.g. a bench or floor at
    another height inside the work volume (here the bench top is the table's plane)."""
    min_plane_fraction: float = 0.2
    """A plane after the first is removed only if it holds this share of the cropped
    points..."""
    parallel_cos: float = 0.95
    """...and is parallel to the table (|cos| of the normals above this): a bench or a
    floor, never an object's side."""
    voxel_m: float = 0.006
    """Voxel edge of the grid the clustering runs on (m)."""
    cluster_tolerance_m: float = 0.01
    """Euclidean clustering distance (m)."""
    min_cluster_points: int = 25
    """Smallest cluster kept, in voxels."""
    merge_footprints: bool = True
    """Merge clusters whose footprints on the table overlap: an occluder or a surface
    seen at a grazing angle can split one standing object into several clusters."""
    footprint_cell_m: float = 0.01
    """Cell of the footprint grid (m); footprints touch when cells are neighbours."""


@dataclass(frozen=True)
class Cluster:
    """One segmented object: its points at the decimated resolution, in the robot base
    and the camera's optical frame, and the pixels they come from."""

    points: np.ndarray
    """(n, 3) points in the robot base frame (m), at the decimated resolution."""
    points_optical: np.ndarray
    """(n, 3) the same points in the camera's optical frame (m)."""
    pixels: np.ndarray
    """(n,) flat pixel indices ``v * W + u`` of the points."""


@dataclass(frozen=True)
class Segmentation:
    """Result of the scene step (:func:`segment_scene`): the table plane and the clusters
    of the objects standing on it."""

    table: Plane
    """Table plane in the robot base frame, normal pointing up (toward the camera)."""
    clusters: tuple[Cluster, ...]
    """Object clusters, largest first."""
    n_points: int
    """Valid points of the (decimated) depth image."""
    n_cropped: int
    """Points left in the work volume."""


def merge_by_footprint(points: np.ndarray, labels: np.ndarray, table: Plane, cell_m: float):
    """Relabel clusters so that those whose footprints on the table (cells of
    ``cell_m``, 8-connected) touch share a label; labels stay 0.. by decreasing size."""
    n = int(labels.max()) + 1
    if n < 2:
        return labels
    keep = labels >= 0
    frame = table.frame()
    cells = np.floor(((points[keep] - frame[:3, 3]) @ frame[:3, :2]) / cell_m).astype(np.int64)
    cells -= cells.min(axis=0) - 1  # >= 1, so that the grown cells stay >= 0
    span = int(cells[:, 1].max()) + 2
    own = np.unique((cells[:, 0] * span + cells[:, 1]) * n + labels[keep])
    cell, owner = own // n, own % n
    grown = (cell[:, None] + (np.arange(-1, 2)[:, None] * span + np.arange(-1, 2)).ravel()).ravel()
    pairs = np.unique(grown * n + np.repeat(owner, 9))
    key, who = pairs // n, pairs % n
    same = (key[1:] == key[:-1]) & (who[1:] != who[:-1])
    parent = np.arange(n)

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for a, b in zip(who[:-1][same], who[1:][same], strict=True):
        ra, rb = root(int(a)), root(int(b))
        parent[max(ra, rb)] = min(ra, rb)
    if not same.any():
        return labels
    roots = np.array([root(i) for i in range(n)])
    merged = np.where(keep, roots[np.maximum(labels, 0)], -1)
    sizes = np.bincount(merged[keep], minlength=n)
    order = np.argsort(-sizes, kind="stable")
    order = order[sizes[order] > 0]
    relabel = np.full(n, -1, dtype=np.int64)
    relabel[order] = np.arange(order.size)
    return np.where(keep, relabel[np.maximum(merged, 0)], -1)


def segment_scene(
    depth_m: np.ndarray,
    intrinsics,
    base_from_optical: np.ndarray,
    rng: np.random.Generator,
    config: SegmentationConfig | None = None,
    timings_ms: dict[str, float] | None = None,
) -> Segmentation:
    """Run the scene step on a depth image.

    Args:
        depth_m: (H, W) depth (m), 0 or NaN where invalid.
        intrinsics: its :class:`~jaco_env.perception.camera.Intrinsics`.
        base_from_optical: (4, 4) optical frame -> robot base (the calibration).
        rng: seeds RANSAC.
        config: parameters (defaults if None).
        timings_ms: if given, filled with the CPU time of each stage (ms).

    Raises:
        ValueError: bad shapes, no valid depth, or nothing in the work volume.
    """
    cfg = config or SegmentationConfig()
    clock = _Clock(timings_ms)
    pts, pix = depth_to_points(depth_m, intrinsics, cfg.stride, base_from_optical)
    clock.lap("deproject")
    keep = cfg.work_volume.contains(pts)
    if keep.sum() < 3:
        raise ValueError(
            f"no point of the depth image lies in the work volume {cfg.work_volume} "
            "(wrong calibration, or the camera sees no table)"
        )
    pts, pix = pts[keep], pix[keep]
    clock.lap("crop")
    cam_centre = base_from_optical[:3, 3]
    table = None
    above = np.ones(pts.shape[0], dtype=bool)
    remaining = np.arange(pts.shape[0])
    for i in range(cfg.max_planes):
        if remaining.size < 3:
            break
        plane, inliers = ransac_plane(
            pts[remaining], rng, cfg.plane_iterations, cfg.plane_threshold_m
        )
        plane = plane.oriented_toward(cam_centre)
        if i > 0 and (
            inliers.sum() < cfg.min_plane_fraction * pts.shape[0]
            or abs(float(plane.normal @ table.normal)) < cfg.parallel_cos
        ):
            break
        if table is None:
            table = plane
        above[remaining[inliers]] = False
        remaining = remaining[~inliers]
    assert table is not None
    above &= table.signed_distance(pts) > cfg.plane_threshold_m
    obj, obj_pix = pts[above], pix[above]
    obj_opt = transform_points(np.linalg.inv(base_from_optical), obj)
    clock.lap("planes")
    clusters: list[Cluster] = []
    if obj.shape[0] > 0:
        centres, voxel_of = voxel_downsample(obj, cfg.voxel_m)
        labels = euclidean_clusters(
            centres, cfg.cluster_tolerance_m, cfg.min_cluster_points, tree=cKDTree(centres)
        )
        if cfg.merge_footprints:
            labels = merge_by_footprint(centres, labels, table, cfg.footprint_cell_m)
        point_label = labels[voxel_of]
        order = np.argsort(point_label, kind="stable")
        bounds = np.searchsorted(point_label[order], np.arange(labels.max() + 2))
        for k in range(labels.max() + 1):
            idx = order[bounds[k] : bounds[k + 1]]
            clusters.append(Cluster(obj[idx], obj_opt[idx], obj_pix[idx]))
    clock.lap("clusters")
    return Segmentation(table, tuple(clusters), int(keep.size), int(pts.shape[0]))


class _Clock:
    """Stage timer writing milliseconds of this thread's CPU time into a dict (or
    nothing): on a shared machine the elapsed time also counts the other processes."""

    def __init__(self, out: dict[str, float] | None):
        self.out = out
        self.t = time.thread_time()

    def lap(self, name: str) -> None:
        now = time.thread_time()
        if self.out is not None:
            self.out[name] = self.out.get(name, 0.0) + (now - self.t) * 1e3
        self.t = now


__all__ = [
    "Cluster",
    "Segmentation",
    "SegmentationConfig",
    "WorkVolume",
    "merge_by_footprint",
    "segment_scene",
]
