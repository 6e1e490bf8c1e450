"""The grasp of Zapata-Impata, Gil, Pomares and Torres (2019), "Fast geometry-based
computation of grasping points on three-dimensional point clouds" (Int. J. Adv.
Robotic Systems 16(1)), as the thesis used it, vectorised.

Per object cloud: statistical outlier removal; centroid and main axis by PCA; a
cutting plane through the centroid normal to the axis; the extreme points of its slice
as the initial contacts; candidate areas around them; every candidate pair ranked by
r1 (distance to the cutting plane, alignment with it) and r2 (curvature, alignment of
the normals with the closing line); the best pair gives the pose. The method's pose
frame has z along the closing line, x = z x axis, y = z x x, and the thesis then turns
it 180 degrees about z. Everything is in the frame of the input cloud (the camera's
optical frame in the thesis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from jaco_env.perception.cloud import (
    check_points,
    normals_at,
    statistical_outlier_mask,
    voxel_downsample,
)

#: The thesis's final 180-degree turn about the pose's z axis.
ROT_Z_180 = np.diag([-1.0, -1.0, 1.0])


@dataclass(frozen=True)
class ZapataConfig:
    """Constants of the method (values of the authors' GeoGrasp code)."""

    input_voxel_m: float = 0.0
    """Voxel grid the object cloud is reduced to first (m; 0, the method as published,
    keeps every point). The k = 50 outlier search costs about 6 us a point in SciPy
    and dominates the method's time."""
    outlier_neighbours: int = 50
    """Statistical outlier removal: neighbours of the mean distance."""
    outlier_std: float = 1.0
    """Statistical outlier removal: standard deviations kept."""
    normal_radius_m: float = 0.03
    """Neighbourhood radius of normals and curvature (m)."""
    voxel_m: float = 0.015
    """Voxel of the PCA cloud and of the candidate areas (m): half the 30 mm grip tip."""
    slice_m: float = 0.007
    """Half thickness of the cutting plane's slice (m)."""
    top_view_cos: float = 0.9
    """Top view when |cos(table normal, camera z)| exceeds this, else side view."""
    area_radius_m: float = 0.05
    """Radius of the candidate areas (m)..."""
    narrow_area_ratio: float = 0.35
    """...or this fraction of the initial width when twice the radius exceeds it."""
    min_width_ratio: float = 0.98
    """Pairs narrower than this fraction of the initial width are skipped."""
    weight_r1: float = 1.5
    """Weight of r1 (plane distance and alignment) in the rank."""
    weight_r2: float = 1.0
    """Weight of r2 (curvature and normal alignment) in the rank."""
    min_rank: float = 1.0
    """Pairs with r1 or r2 under this are rejected."""


@dataclass(frozen=True)
class GraspEstimate:
    """A two-contact grasp in the frame of the cloud it was computed from."""

    position: np.ndarray
    """(3,) grasp point (m): the midpoint of the contacts."""
    rotation: np.ndarray
    """(3, 3) grasp frame, columns x, y, z; z along the closing line."""
    contacts: np.ndarray
    """(2, 3) the two contact points (m)."""
    centroid: np.ndarray
    """(3,) the cloud's centroid (m)."""
    axis: np.ndarray
    """(3,) the object's main axis (unit), pointing away from the table."""
    width_m: float
    """Distance between the contacts (m)."""
    rank: float
    """Rank of the chosen pair (NaN when the initial pair was kept)."""
    n_points: int
    """Points of the filtered cloud the grasp was computed on."""


def pose_from_contacts(p1: np.ndarray, p2: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The method's frame of a contact pair, then the thesis's 180 deg about z:
    z = (p1 - p2) / |p1 - p2|, x = z x axis, y = z x x (normalised)."""
    z = p1 - p2
    z = z / np.linalg.norm(z)
    x = np.cross(z, axis)
    n = np.linalg.norm(x)
    if n < 1e-9:  # closing line along the axis: any perpendicular will do
        x = np.cross(z, np.eye(3)[int(np.argmin(np.abs(z)))])
        n = np.linalg.norm(x)
    x /= n
    return np.stack([x, np.cross(z, x), z], axis=1) @ ROT_Z_180


def _minmax(values: np.ndarray) -> np.ndarray:
    """Min-max normalisation as GeoGrasp does it (epsilon against a zero span)."""
    lo, hi = values.min(), values.max()
    return (values + 1e-8 - lo) / max(hi - lo, 1e-12)


def zapata_impata_grasp(
    points: np.ndarray,
    table_normal: np.ndarray,
    camera_z: np.ndarray | None = None,
    viewpoint: np.ndarray | None = None,
    config: ZapataConfig | None = None,
) -> GraspEstimate:
    """Grasp of one object's cloud by Zapata-Impata et al. (2019).

    Args:
        points: (n, 3) the object's points (m), the table removed.
        table_normal: (3,) the table's normal in the same frame, pointing up.
        camera_z: (3,) the camera's viewing direction in that frame (default the
            optical z, (0, 0, 1)).
        viewpoint: camera centre in that frame (default the origin), for the normals.
        config: the method's constants.

    Raises:
        ValueError: fewer than 10 points, bad shapes, or an empty cutting slice.
    """
    cfg = config or ZapataConfig()
    cloud = check_points(points, "object cloud", min_points=10)
    up = np.asarray(table_normal, dtype=float)
    up = up / np.linalg.norm(up)
    view = np.array([0.0, 0.0, 1.0]) if camera_z is None else np.asarray(camera_z, dtype=float)
    view = view / np.linalg.norm(view)
    if cfg.input_voxel_m > 0:
        cloud, _ = voxel_downsample(cloud, cfg.input_voxel_m)
    cloud = cloud[statistical_outlier_mask(cloud, cfg.outlier_neighbours, cfg.outlier_std)]
    if cloud.shape[0] < 3:
        raise ValueError("the object cloud has fewer than 3 points after outlier removal")
    tree = cKDTree(cloud)

    vox, _ = voxel_downsample(cloud, cfg.voxel_m)
    centroid = vox.mean(axis=0)
    if vox.shape[0] >= 2:
        _, _, vt = np.linalg.svd(vox - centroid, full_matrices=False)
        axis = vt[0]
    else:
        axis = up.copy()
    if axis @ up < 0:
        axis = -axis

    dist = (cloud - centroid) @ axis
    slice_pts = cloud[np.abs(dist) < cfg.slice_m]
    if slice_pts.shape[0] < 2:
        raise ValueError("the cutting plane's slice holds fewer than 2 points")
    if abs(float(up @ view)) > cfg.top_view_cos:  # top view: along image x or y
        cand = np.eye(3)[:2] - np.outer(np.eye(3)[:2] @ axis, axis)
        across = cand[int(np.argmax(np.linalg.norm(cand, axis=1)))]
    else:  # side view: horizontal and across the object as the camera sees it
        across = np.cross(axis, view)
    across /= np.linalg.norm(across)
    proj = slice_pts @ across
    first, second = slice_pts[int(np.argmin(proj))], slice_pts[int(np.argmax(proj))]
    width0 = float(np.linalg.norm(first - second))

    radius = cfg.area_radius_m
    if 2.0 * radius >= width0:
        radius = cfg.narrow_area_ratio * width0
    areas = []
    for p in (first, second):
        near = cloud[tree.query_ball_point(p, radius)]
        centres, _ = voxel_downsample(near, cfg.voxel_m)
        normals, curv = normals_at(cloud, centres, cfg.normal_radius_m, tree, viewpoint)
        ok = np.isfinite(curv)
        areas.append((centres[ok], normals[ok], curv[ok]))
    (a1, n1, c1), (a2, n2, c2) = areas
    pair = _best_pair(cfg, first, second, centroid, axis, a1, n1, c1, a2, n2, c2)
    if pair is None:
        p1, p2, rank = first, second, float("nan")
    else:
        p1, p2, rank = pair
    return GraspEstimate(
        position=(p1 + p2) / 2.0,
        rotation=pose_from_contacts(p1, p2, axis),
        contacts=np.stack([p1, p2]),
        centroid=centroid,
        axis=axis,
        width_m=float(np.linalg.norm(p1 - p2)),
        rank=rank,
        n_points=int(cloud.shape[0]),
    )


def _best_pair(cfg, first, second, centroid, axis, a1, n1, c1, a2, n2, c2):
    """Rank every pair of the two candidate areas (all at once); None if none passes."""
    if a1.shape[0] == 0 or a2.shape[0] == 0:
        return None
    offset = -float(axis @ centroid)
    width0 = float(np.linalg.norm(first - second))
    dc1 = np.linalg.norm(a1 - centroid, axis=1)
    dc2 = np.linalg.norm(a2 - centroid, axis=1)
    lo1, span1 = dc1.min(), max(dc1.max() - dc1.min(), 1e-12)
    lo2, span2 = dc2.min(), max(dc2.max() - dc2.min(), 1e-12)
    min1 = (np.linalg.norm(first - centroid) + 1e-8 - lo1) / span1
    min2 = (np.linalg.norm(second - centroid) + 1e-8 - lo2) / span2
    ok1 = ((dc1 + 1e-8 - lo1) / span1 >= min1) & (np.linalg.norm(a1 - second, axis=1) >= width0)
    ok2 = ((dc2 + 1e-8 - lo2) / span2 >= 0.98 * min2) & (
        np.linalg.norm(a2 - first, axis=1) >= cfg.min_width_ratio * width0
    )
    d1 = _minmax(np.abs(a1 @ axis + offset))
    d2 = _minmax(np.abs(a2 @ axis + offset))
    k1, k2 = _minmax(c1), _minmax(c2)
    line = a2[None, :, :] - a1[:, None, :]  # (m1, m2, 3)
    length = np.linalg.norm(line, axis=2)
    unit = line / np.maximum(length, 1e-12)[:, :, None]
    a_pl = 1e-8 + np.abs(unit @ axis)
    a_1 = 1e-8 + np.abs(np.einsum("ijk,ik->ij", unit, n1))
    a_2 = 1e-8 + np.abs(np.einsum("ijk,jk->ij", unit, n2))
    r1 = 2.0 - d1[:, None] - d2[None, :] - 10.0 * (a_pl - 0.2)
    r2 = 2.0 - k1[:, None] - k2[None, :] + a_1 + a_2 - np.abs(a_1 - a_2)
    rank = cfg.weight_r1 * r1 + cfg.weight_r2 * r2
    valid = (
        ok1[:, None]
        & ok2[None, :]
        & (length >= cfg.min_width_ratio * width0)
        & (r1 >= cfg.min_rank)
        & (r2 >= cfg.min_rank)
    )
    if not valid.any():
        return None
    rank = np.where(valid, rank, -np.inf)
    i, j = np.unravel_index(int(np.argmax(rank)), rank.shape)
    return a1[i], a2[j], float(rank[i, j])


__all__ = [
    "ROT_Z_180",
    "GraspEstimate",
    "ZapataConfig",
    "pose_from_contacts",
    "zapata_impata_grasp",
]
