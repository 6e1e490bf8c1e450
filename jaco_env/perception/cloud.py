"""Point-cloud operations in NumPy/SciPy: deprojection, voxel grid, statistical outlier
removal, normals and curvature, RANSAC planes and Euclidean clustering.

These are the PCL filters the grasp method of Zapata-Impata et al. (2019) is built on,
vectorised: neighbourhoods come from ``scipy.spatial.cKDTree``, connected components
from ``scipy.sparse.csgraph``; no loop runs over points.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from jaco_env.perception.camera import Intrinsics


def check_points(points, name: str = "points", min_points: int = 1) -> np.ndarray:
    """``points`` as a float64 (n, 3) array; ValueError naming the problem otherwise."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {p.shape}")
    if p.shape[0] < min_points:
        raise ValueError(f"{name} needs at least {min_points} point(s), got {p.shape[0]}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return p


def depth_to_points(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    stride: int = 1,
    transform: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3), m, of the valid pixels of a depth image.

    Args:
        depth_m: (H, W) depth along the optical axis (m); 0, negative, NaN and
            infinite values are invalid and dropped.
        intrinsics: the image's intrinsics.
        stride: keep every ``stride``-th row and column (a decimation filter).
        transform: (4, 4) optical frame -> output frame; None for the optical frame.

    Returns:
        The points and their flat pixel indices ``v * W + u`` (n,).
    """
    d = np.asarray(depth_m)
    if d.ndim != 2 or d.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image must have shape ({intrinsics.height}, {intrinsics.width}), got {d.shape}"
        )
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    sub = d[::stride, ::stride]
    with np.errstate(invalid="ignore"):
        flat = np.flatnonzero((sub > 0) & (sub < np.inf))
    if flat.size == 0:
        raise ValueError("depth image has no valid pixel (all zero, negative or NaN)")
    z = sub.ravel()[flat].astype(float)
    rows, cols = np.divmod(flat, sub.shape[1])
    v, u = rows * stride, cols * stride
    xr = (np.arange(0, d.shape[1], stride) - intrinsics.cx) / intrinsics.fx
    yr = (np.arange(0, d.shape[0], stride) - intrinsics.cy) / intrinsics.fy
    xr, yr = xr[cols], yr[rows]
    if transform is None:
        pts = np.stack([xr * z, yr * z, z], axis=1)
    else:  # each output axis as z * (ray . row) + t, without the optical points
        r, t = transform[:3, :3], transform[:3, 3]
        pts = np.stack([z * (r[i, 0] * xr + r[i, 1] * yr + r[i, 2]) + t[i] for i in range(3)], 1)
    return pts, v * intrinsics.width + u


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) rigid transform to points (n, 3)."""
    return points @ transform[:3, :3].T + transform[:3, 3]


def voxel_downsample(points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """PCL's VoxelGrid: one point per occupied voxel of edge ``voxel_m`` (m), the
    centroid of the points in it.

    Returns:
        The centroids (m, 3) and, for each input point, the index of its voxel (n,).
    """
    p = check_points(points)
    if voxel_m <= 0:
        raise ValueError(f"voxel size must be positive, got {voxel_m}")
    keys = np.floor(p / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack([np.bincount(inverse, p[:, i], counts.size) for i in range(3)], axis=1)
    return sums / counts[:, None], inverse


def statistical_outlier_mask(
    points: np.ndarray, neighbours: int = 50, std_ratio: float = 1.0, tree: cKDTree | None = None
) -> np.ndarray:
    """PCL's StatisticalOutlierRemoval: keep a point when its mean distance to its
    ``neighbours`` nearest points is within ``std_ratio`` standard deviations of the
    cloud's mean of that quantity. Returns the keep mask (n,)."""
    p = check_points(points)
    k = min(neighbours, p.shape[0] - 1)
    if k < 1:
        return np.ones(p.shape[0], dtype=bool)
    tree = tree or cKDTree(p)
    dist, _ = tree.query(p, k=k + 1)
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def normals_at(
    points: np.ndarray,
    queries: np.ndarray,
    radius_m: float = 0.03,
    tree: cKDTree | None = None,
    viewpoint: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """PCL's NormalEstimation at ``queries`` from the ``points`` within ``radius_m``.

    The normal is the eigenvector of the smallest eigenvalue of the neighbourhood's
    covariance, turned toward ``viewpoint`` (default the origin, the camera); the
    curvature is that eigenvalue over the sum of the three. A query with fewer than 3
    neighbours gets a NaN normal and curvature.

    Returns:
        Normals (m, 3) and curvatures (m,).
    """
    p = check_points(points)
    q = check_points(queries, "queries")
    tree = tree or cKDTree(p)
    pairs = cKDTree(q).sparse_distance_matrix(tree, radius_m, output_type="coo_matrix")
    rows, cols = pairs.row, pairs.col
    m = q.shape[0]
    count = np.bincount(rows, minlength=m).astype(float)
    nb = p[cols] - q[rows]  # centred on the query for numerical accuracy
    mean = np.stack([np.bincount(rows, nb[:, i], m) for i in range(3)], axis=1)
    outer = np.stack(
        [np.bincount(rows, nb[:, i] * nb[:, j], m) for i in range(3) for j in range(3)], axis=1
    ).reshape(m, 3, 3)
    ok = count >= 3
    safe = np.maximum(count, 1.0)
    mean /= safe[:, None]
    cov = outer / safe[:, None, None] - mean[:, :, None] * mean[:, None, :]
    cov[~ok] = np.eye(3)
    evals, evecs = np.linalg.eigh(cov)
    normals = evecs[:, :, 0]
    view = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=float)
    flip = np.einsum("ij,ij->i", normals, view - q) < 0
    normals[flip] *= -1.0
    total = evals.sum(axis=1)
    curvature = np.where(total > 0, evals[:, 0] / np.where(total > 0, total, 1.0), 0.0)
    normals[~ok] = np.nan
    curvature[~ok] = np.nan
    return normals, curvature


@dataclass(frozen=True)
class Plane:
    """The plane n . x + offset = 0 with unit normal n."""

    normal: np.ndarray
    offset: float

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (m) of points (n, 3) to the plane, positive along the normal."""
        return points @ self.normal + self.offset

    def frame(self) -> np.ndarray:
        """(4, 4) frame on the plane: z = the normal, x = the base x projected on the
        plane (or y if x is normal to it), origin = the foot of the base origin."""
        z = self.normal / np.linalg.norm(self.normal)
        x = np.eye(3)[0] if abs(z[0]) < 0.9 else np.eye(3)[1]
        x = x - (x @ z) * z
        x /= np.linalg.norm(x)
        t = np.eye(4)
        t[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
        t[:3, 3] = -self.offset * z
        return t

    def oriented_toward(self, point: np.ndarray) -> Plane:
        """The same plane with its normal pointing to the side of ``point``."""
        if float(np.dot(self.normal, point) + self.offset) < 0:
            return Plane(-self.normal, -self.offset)
        return self


def fit_plane(points: np.ndarray) -> Plane:
    """Least-squares plane through points (n >= 3, not collinear)."""
    p = check_points(points, min_points=3)
    c = p.mean(axis=0)
    q = p - c
    evals, evecs = np.linalg.eigh(q.T @ q)
    if evals[1] <= 1e-12 * max(evals[2], 1e-300):
        raise ValueError("cannot fit a plane: the points are collinear")
    n = evecs[:, 0]
    return Plane(n, float(-n @ c))


def ransac_plane(
    points: np.ndarray,
    rng: np.random.Generator,
    iterations: int = 50,
    threshold_m: float = 0.02,
    max_scored: int = 2000,
    max_refit: int = 5000,
) -> tuple[Plane, np.ndarray]:
    """Seeded RANSAC for the dominant plane (PCL's SACMODEL_PLANE), then a
    least-squares refit on its inliers.

    Hypotheses are scored on a random subset of at most ``max_scored`` points (all
    hypotheses at once, one matrix product); the refit uses at most ``max_refit`` of
    the inliers and the final inliers are counted on the whole cloud. Returns the plane
    and the inlier mask (n,).
    """
    p = check_points(points, min_points=3)
    n = p.shape[0]
    scored = p if n <= max_scored else p[rng.integers(0, n, max_scored)]
    tri = p[rng.integers(0, n, size=(iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 1e-12
    if not good.any():
        raise ValueError("RANSAC found no plane: every sample was degenerate (collinear)")
    normals = normals[good] / norm[good, None]
    offsets = -np.einsum("ij,ij->i", normals, tri[good, 0])
    counts = (np.abs(scored @ normals.T + offsets) < threshold_m).sum(axis=0)
    best = int(np.argmax(counts))
    plane = Plane(normals[best], float(offsets[best]))
    inliers = np.flatnonzero(np.abs(plane.signed_distance(p)) < threshold_m)
    if inliers.size >= 3:
        refit = inliers[:: max(1, inliers.size // max_refit)]  # an even subsample
        with contextlib.suppress(ValueError):  # collinear inliers: keep the hypothesis
            plane = fit_plane(p[refit])
    inliers = np.abs(plane.signed_distance(p)) < threshold_m
    return plane, inliers


def euclidean_clusters(
    points: np.ndarray,
    tolerance_m: float = 0.01,
    min_size: int = 30,
    max_size: int | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """PCL's EuclideanClusterExtraction: connected components of the graph linking
    points closer than ``tolerance_m``.

    Returns:
        Labels (n,): 0, 1, ... by decreasing cluster size, -1 for points of clusters
        smaller than ``min_size`` (or larger than ``max_size``).
    """
    p = check_points(points, min_points=0)
    n = p.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    tree = tree or cKDTree(p)
    pairs = tree.query_pairs(tolerance_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), (n, n))
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    keep = sizes >= min_size
    if max_size is not None:
        keep &= sizes <= max_size
    order = np.argsort(-sizes, kind="stable")
    order = order[keep[order]]
    relabel = np.full(sizes.size, -1, dtype=np.int64)
    relabel[order] = np.arange(order.size)
    return relabel[comp]


__all__ = [
    "Plane",
    "check_points",
    "depth_to_points",
    "euclidean_clusters",
    "fit_plane",
    "normals_at",
    "ransac_plane",
    "statistical_outlier_mask",
    "transform_points",
    "voxel_downsample",
]
