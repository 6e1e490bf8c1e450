"""A refinement of the Zapata-Impata grasp for objects standing on the table.

The faithful method cuts the cloud at the centroid of the *visible* points: the camera
sees the top and the front of an object, so that centroid sits above the object's
middle and in front of its axis, and the contacts are points of the near surface. The
refinement fits the object itself instead: an upright solid (a capped vertical cylinder
or a yawed box, whichever explains the points better) standing on the RANSAC table
plane, by robust Gauss-Newton on the points' distances to its surface (Cauchy
weights, so stray points do not pull it; a narrower part on top, a bottle's neck, is
left out). Each point belongs to the top or the wall by where its camera ray crosses
the top, since depth noise moves points along their rays; the silhouette's edges,
which a depth camera measures best, anchor the width. The fit gives the axis (the
table normal), the footprint centre, the size and the height; the grasp is at half
the height on the axis, the closing line horizontal and across the approach.

The approach is the direction from the arm's axis to the object, the environments'
convention: for an upright convex object a side grasp may come from any side, and the
arm reaches most naturally straight out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from jaco_env.perception.cloud import Plane, check_points
from jaco_env.perception.zapata import GraspEstimate


@dataclass(frozen=True)
class RefinedConfig:
    """Parameters of the primitive fit."""

    iterations: int = 8
    """Gauss-Newton iterations per shape, at most."""
    tolerance_m: float = 5e-5
    """Gauss-Newton stops when no parameter moves more than this (m or rad)."""
    max_points: int = 200
    """The fit uses at most this many points (an even subsample of the cloud)."""
    min_scale_m: float = 0.003
    """Floor of the Cauchy scale (m); the scale is 2.5 robust sigmas of the residuals."""
    init_height_quantile: float = 0.8
    """Initial height: this quantile of the points' heights above the table."""
    neck_ratio: float = 0.6
    """Points higher than the top by two Cauchy scales and within this fraction of the
    radius belong to a narrower part on top (a bottle's neck) and are ignored."""
    silhouette_quantile: float = 0.01
    """Quantile of the lateral extremes of the silhouette (robust to stray points)."""
    silhouette_weight: float = 0.5
    """Weight of each unoccluded silhouette edge as a pseudo-observation of the
    shape's lateral extent, relative to all the points together."""
    size_cap_ratio: float = 1.15
    """Radius and box half sizes are held under this multiple of the silhouette's
    half width."""
    box_harmonic_m: float = 0.002
    """A box is fitted when the cylinder's wall residuals carry a four-fold harmonic
    (corners out, faces in) of at least this amplitude (m)."""


@dataclass(frozen=True)
class PrimitiveFit:
    """An upright solid fitted to an object's cloud, in the frame of the table."""

    shape: str
    """``"cylinder"`` or ``"box"``."""
    centre: np.ndarray
    """(3,) centre of the footprint on the table plane (m, base frame)."""
    axis: np.ndarray
    """(3,) unit axis (the table normal, up)."""
    height_m: float
    """Height above the table (m)."""
    half_extents_m: np.ndarray
    """(2,) footprint half sizes (m); the radius twice for a cylinder."""
    yaw_rad: float
    """Yaw of the box's first half size about the axis (rad, in the table frame)."""
    cost: float
    """Mean Cauchy cost of the points (dimensionless)."""
    table_frame: np.ndarray
    """(4, 4) table frame -> base: z the table normal, origin on the table."""

    def half_width_along(self, direction: np.ndarray) -> float:
        """Distance (m) from the axis to the surface along a horizontal unit direction
        (base frame)."""
        d = self.table_frame[:3, :3].T @ direction
        if self.shape == "cylinder":
            return float(self.half_extents_m[0])
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        with np.errstate(divide="ignore"):
            t = self.half_extents_m / np.abs(local)
        return float(np.min(t))


def _rays(p: np.ndarray, origin: np.ndarray | None):
    """The rays from the camera ``origin`` (table frame) through the points, as the
    origin and the xy slope per unit of height (n, 2), or None without a camera."""
    if origin is None:
        return None
    return origin, (p[:, :2] - origin[:2]) / np.minimum(p[:, 2] - origin[2], -1e-9)[:, None]


def _top_crossing(rays, height: float) -> np.ndarray:
    """Where the rays cross the plane of the top, h = ``height``: (n, 2) in the xy."""
    origin, slope = rays
    return origin[:2] + (height - origin[2]) * slope


def _nearest_surface(dr, dh):
    """Signed distance of a solid from its radial (dr) and vertical (dh) distances,
    and d/d(dr), d/d(dh): the nearest of the wall and the top."""
    corner = (dr > 0) & (dh > 0)
    norm = np.where(corner, np.hypot(dr, dh), 1.0)
    side = ~corner & (dr >= dh)
    d = np.where(corner, norm, np.where(side, dr, dh))
    g_r = np.where(corner, dr / norm, side.astype(float))
    return d, g_r, np.where(corner, dh / norm, (~corner & ~side).astype(float))


def _on_surface(dr, dh, on_top):
    """Distance to the surface each point belongs to, and d/d(dr), d/d(dh).

    With rays, a point belongs to the top when its ray crosses the top inside the
    footprint, else to the wall: depth noise moves a point along its ray and never
    changes its surface, so the residuals stay unbiased at the rim. Without rays it
    is the nearest surface."""
    if on_top is None:
        return _nearest_surface(dr, dh)
    wall = (~on_top).astype(float)
    return np.where(on_top, dh, dr), wall, 1.0 - wall


def _sdf_cylinder(p, th, rays=None):
    """Distance of points (n, 3) to a capped upright cylinder th = (cx, cy, r, H), its
    Jacobian (n, 4), and the points' radial distance in radii."""
    dx, dy = p[:, 0] - th[0], p[:, 1] - th[1]
    rho = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-9)
    on_top = None
    if rays is not None:
        x = _top_crossing(rays, th[3])
        tx, ty = x[:, 0] - th[0], x[:, 1] - th[1]
        on_top = tx * tx + ty * ty <= th[2] * th[2]
    d, g_r, g_h = _on_surface(rho - th[2], p[:, 2] - th[3], on_top)
    jac = np.empty((p.shape[0], 4))
    jac[:, 0] = -g_r * dx / rho
    jac[:, 1] = -g_r * dy / rho
    jac[:, 2] = -g_r
    jac[:, 3] = -g_h
    return d, jac, rho / max(abs(th[2]), 1e-6)


def _sdf_box(p, th, rays=None):
    """Distance to an upright box th = (cx, cy, yaw, a, b, H) and its Jacobian (n, 6),
    and the points' footprint coordinate in half sizes (max norm)."""
    c, s = np.cos(th[2]), np.sin(th[2])
    a, b = max(abs(th[3]), 1e-6), max(abs(th[4]), 1e-6)
    dx, dy = p[:, 0] - th[0], p[:, 1] - th[1]
    qx, qy = c * dx + s * dy, -s * dx + c * dy
    ex, ey = np.abs(qx) - th[3], np.abs(qy) - th[4]
    ox, oy = np.maximum(ex, 0.0), np.maximum(ey, 0.0)
    out = np.hypot(ox, oy)
    inside = out <= 0
    safe = np.where(inside, 1.0, out)
    gx = np.where(inside, (ex >= ey).astype(float), ox / safe)
    gy = np.where(inside, (ex < ey).astype(float), oy / safe)
    dr = np.where(inside, np.maximum(ex, ey), out)
    ga, gb = -gx, -gy  # d(dr)/d(a, b)
    gx, gy = gx * np.sign(qx), gy * np.sign(qy)
    on_top = None
    if rays is not None:
        x = _top_crossing(rays, th[5]) - th[:2]
        on_top = (np.abs(c * x[:, 0] + s * x[:, 1]) <= a) & (
            np.abs(-s * x[:, 0] + c * x[:, 1]) <= b
        )
    d, g_r, g_h = _on_surface(dr, p[:, 2] - th[5], on_top)
    jac = np.empty((p.shape[0], 6))
    jac[:, 0] = -g_r * (gx * c - gy * s)  # through d(qx, qy)/d(cx, cy)
    jac[:, 1] = -g_r * (gx * s + gy * c)
    jac[:, 2] = g_r * (gx * qy - gy * qx)
    jac[:, 3] = g_r * ga
    jac[:, 4] = g_r * gb
    jac[:, 5] = -g_h
    return d, jac, np.maximum(np.abs(qx) / a, np.abs(qy) / b)


@dataclass(frozen=True)
class _Silhouette:
    """What the silhouette says about a fit: the lateral coordinates of its edges (the
    unoccluded ones) are pseudo-observations, each as heavy as ``weight`` x all the
    points; sizes are capped by the width it shows."""

    lateral: np.ndarray
    """(2,) unit lateral direction in the table's xy."""
    edges_m: np.ndarray
    """(2,) lateral coordinates of the left and right edges (m)."""
    clear: np.ndarray
    """(2,) bool, which edges are real (not cut short by an occluder)."""
    weight: float
    """Relative weight of each pseudo-observation."""
    cap_m: float
    """Upper bound of the radius or half sizes (m)."""

    def residuals(self, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pseudo-residuals and their Jacobian (k, n) for a cylinder (n = 4) or a box
        (n = 6): the edges the shape shows across the sight (centre -+ half width)."""
        dw = np.zeros(th.size)
        if th.size == 4:
            dw[2], width = 1.0, th[2]
        else:  # a yawed box shows a |cos psi| + b |sin psi|
            psi = th[2] - np.arctan2(self.lateral[1], self.lateral[0])
            c, s = np.cos(psi), np.sin(psi)
            width = th[3] * abs(c) + th[4] * abs(s)
            dw[2:5] = [-th[3] * s * np.sign(c) + th[4] * c * np.sign(s), abs(c), abs(s)]
        dm = np.zeros(th.size)
        dm[:2] = self.lateral
        middle = dm @ th
        e = np.array([middle - width, middle + width]) - self.edges_m
        g = np.stack([dm - dw, dm + dw])
        return e[self.clear], g[self.clear]


def _gauss_newton(sdf, p, th, cfg, sil: _Silhouette | None, rays):
    """Robust (Cauchy, IRLS) Gauss-Newton on the points' distances to the surface,
    points of a narrower part on top left out, with the silhouette's pseudo-observations
    and size cap. Returns the parameters, the last Cauchy scale (m), residuals (m) and
    weights."""
    height = th.size - 1
    sizes = [2] if th.size == 4 else [3, 4]
    eye = np.eye(th.size)
    for _ in range(cfg.iterations):
        d, jac, inner = sdf(p, th, rays)
        scale = max(cfg.min_scale_m, 2.5 * 1.4826 * float(np.median(np.abs(d))))
        w = 1.0 / (1.0 + (d / scale) ** 2)
        w[(p[:, 2] > th[height] + 2.0 * scale) & (inner < cfg.neck_ratio)] = 0.0
        jw = jac * w[:, None]
        a, b = jw.T @ jac + 1e-9 * eye, -(jw.T @ d)
        total = float(w.sum())
        if sil is not None:
            e, g = sil.residuals(th)
            a += sil.weight * total * (g.T @ g)
            b -= sil.weight * total * (g.T @ e)
            for i in sizes:  # the cap: a pseudo-residual as heavy as all the points
                excess = abs(th[i]) - sil.cap_m
                if excess > 0:
                    a[i, i] += total
                    b[i] -= total * excess * np.sign(th[i])
        step = np.linalg.solve(a, b)
        th = th + step
        if np.max(np.abs(step)) < cfg.tolerance_m:
            break
    d, _, _ = sdf(p, th, rays)
    return th, scale, d, w


def _cost(d: np.ndarray, w: np.ndarray, scale: float) -> float:
    """Mean Cauchy cost of the counted points' residuals at ``scale``."""
    counted = w > 0
    return float(np.mean(np.log1p((d[counted] / scale) ** 2))) if counted.any() else np.inf


def _four_fold(p: np.ndarray, th: np.ndarray, d: np.ndarray, w: np.ndarray):
    """Amplitude (m) and phase (rad) of the cos(4 phi) harmonic of a cylinder fit's wall
    residuals: a square footprint leaves its corners out and its faces in."""
    wall = (w > 0) & (p[:, 2] < th[3] - 0.01)
    if np.count_nonzero(wall) < 10:
        return 0.0, 0.0
    phi = np.arctan2(p[wall, 1] - th[1], p[wall, 0] - th[0])
    z = np.mean(d[wall] * np.exp(4j * phi))
    return 2.0 * float(abs(z)), float(np.angle(z)) / 4.0


def _silhouette(p: np.ndarray, view_xy: np.ndarray, quantile: float, pad_m: float):
    """The object's silhouette across the line of sight: the lateral unit direction
    (2,) and the lateral coordinates (2,) of its edges (m), from robust extremes of the
    points' lateral coordinates (uniformly spread across the silhouette, hence the
    correction), widened by ``pad_m`` each side. Lateral positions are what a depth
    camera measures best: its noise runs along the rays."""
    sight = p[:, :2].mean(axis=0) - view_xy
    lateral = np.array([-sight[1], sight[0]]) / max(np.linalg.norm(sight), 1e-12)
    lo, hi = np.quantile(p[:, :2] @ lateral, [quantile, 1.0 - quantile])
    grow = (hi - lo) * quantile / (1.0 - 2.0 * quantile) + pad_m
    return lateral, np.array([lo - grow, hi + grow])


def fit_upright_primitive(
    points: np.ndarray,
    table: Plane,
    viewpoint: np.ndarray | None = None,
    edge_loss_m: float = 0.0,
    clear_edges: tuple[bool, bool] | bool = True,
    config: RefinedConfig | None = None,
) -> PrimitiveFit:
    """Fit a capped vertical cylinder (and, when its residuals show corners, an upright
    box) to an object's points (n, 3) (base frame, m) standing on ``table``; return
    the better one. ``viewpoint`` (the camera centre, base frame) lets the rays decide
    which surface a point lies on and the silhouette anchor the size (a flat face seen
    square-on would otherwise fit any radius); ``edge_loss_m`` is the width (m) the
    camera loses at each side of a silhouette (its invalid edge pixels);
    ``clear_edges`` says which of the silhouette's left and right edges are real (an
    occluder cuts one short; the size cap is then loosened)."""
    cfg = config or RefinedConfig()
    pts = check_points(points, "object cloud", min_points=10)
    frame = table.frame()
    p = (pts - frame[:3, 3]) @ frame[:3, :3]
    origin = None
    if viewpoint is not None:
        origin = (np.asarray(viewpoint, dtype=float) - frame[:3, 3]) @ frame[:3, :3]
        lateral, edges = _silhouette(p, origin[:2], cfg.silhouette_quantile, edge_loss_m)
    if p.shape[0] > cfg.max_points:
        p = p[np.linspace(0, p.shape[0] - 1, cfg.max_points).astype(int)]
    rays = _rays(p, origin)
    h0 = float(np.quantile(p[:, 2], cfg.init_height_quantile))
    c0 = p[p[:, 2] > h0 - 0.01, :2].mean(axis=0)
    r0 = float(np.median(np.hypot(p[:, 0] - c0[0], p[:, 1] - c0[1])))
    sil = None
    if origin is not None:
        clear = np.broadcast_to(np.asarray(clear_edges, dtype=bool), (2,))
        half_width = float(edges[1] - edges[0]) / 2.0
        if clear.all():
            r0 = half_width
        cap = cfg.size_cap_ratio * half_width * (1.0 if clear.all() else 2.0)
        sil = _Silhouette(lateral, edges, clear, cfg.silhouette_weight, cap)
    cyl, scale, d, w = _gauss_newton(_sdf_cylinder, p, np.array([*c0, r0, h0]), cfg, sil, rays)
    shape, th, cost = "cylinder", cyl, _cost(d, w, scale)
    amplitude, corner = _four_fold(p, cyl, d, w)
    if amplitude > cfg.box_harmonic_m:
        half = max(abs(cyl[2]) / np.sqrt(2.0), 0.005)
        box0 = np.array([cyl[0], cyl[1], corner - np.pi / 4, half, half, cyl[3]])
        box, box_scale, box_d, box_w = _gauss_newton(_sdf_box, p, box0, cfg, sil, rays)
        common = min(scale, box_scale)  # the two costs at one scale, to be comparable
        if _cost(box_d, box_w, common) < _cost(d, w, common):
            shape, th, cost = "box", box, _cost(box_d, box_w, box_scale)
    if shape == "cylinder":
        centre, half, yaw, height = th[:2], np.array([abs(th[2])] * 2), 0.0, th[3]
    else:
        centre, half, yaw, height = th[:2], np.abs(th[3:5]), float(th[2]), th[5]
    return PrimitiveFit(
        shape=shape,
        centre=frame[:3, :3] @ np.array([centre[0], centre[1], 0.0]) + frame[:3, 3],
        axis=frame[:3, 2].copy(),
        height_m=float(height),
        half_extents_m=half,
        yaw_rad=float(yaw),
        cost=cost,
        table_frame=frame,
    )


def refined_grasp(
    points: ArrayLike,
    table: Plane,
    viewpoint: np.ndarray | None = None,
    edge_loss_m: float = 0.0,
    clear_edges: tuple[bool, bool] | bool = True,
    arm_axis_point: np.ndarray | None = None,
    config: RefinedConfig | None = None,
) -> tuple[GraspEstimate, PrimitiveFit]:
    """Grasp of an upright object from a primitive fit (base frame).

    The grasp point is on the fitted axis at half the height; the approach is
    horizontal from ``arm_axis_point`` (the arm's base) toward the axis; the contacts
    are where the closing line meets the fitted surface. The rotation is in the
    method's frame after the thesis's turn (x' = approach, y' = axis, z' = closing).
    """
    fit = fit_upright_primitive(points, table, viewpoint, edge_loss_m, clear_edges, config)
    up = fit.axis
    position = fit.centre + 0.5 * fit.height_m * up
    radial = position - (np.zeros(3) if arm_axis_point is None else np.asarray(arm_axis_point))
    radial -= (radial @ up) * up
    if np.linalg.norm(radial) < 1e-9:
        radial = fit.table_frame[:3, 0].copy()
    radial /= np.linalg.norm(radial)
    closing = np.cross(radial, up)
    half = fit.half_width_along(closing)
    contacts = np.stack([position + half * closing, position - half * closing])
    return (
        GraspEstimate(
            position=position,
            rotation=np.stack([radial, up, closing], axis=1),
            contacts=contacts,
            centroid=np.asarray(points, dtype=float).mean(axis=0),
            axis=up.copy(),
            width_m=2.0 * half,
            rank=-fit.cost,
            n_points=int(np.asarray(points).shape[0]),
        ),
        fit,
    )


__all__ = ["PrimitiveFit", "RefinedConfig", "fit_upright_primitive", "refined_grasp"]
