"""A simulated Intel RealSense D435 on a MuJoCo camera: RGB, aligned depth with the
stereo noise model, intrinsics, and (for scoring only) the true pose and segmentation.

Frames follow the RealSense/ROS conventions: the *optical* frame has x right, y down,
z forward (along the view); ``camera_link`` has x forward, y left, z up, with the same
origin. A MuJoCo camera looks along its -z with x right and y up, so the optical frame
is the MuJoCo camera frame turned by ``diag(1, -1, -1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

#: Rotation of the optical frame in ``camera_link`` (columns: optical x, y, z).
LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: Optical frame from the MuJoCo camera frame (x right, y up, looking along -z).
_MJ_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])
#: Site group of the calibration marker: hidden unless a capture asks for it.
MARKER_SITE_GROUP = 5


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image (px); pixel (u, v) = (column, row)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fovy(cls, width: int, height: int, fovy_deg: float) -> Intrinsics:
        """Square pixels, vertical field of view ``fovy_deg`` (MuJoCo's camera model):
        fx = fy = (H / 2) / tan(fovy / 2), principal point at the image centre."""
        f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
        return cls(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """The 3 x 3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2) = (u, v) of optical-frame points (n, 3), m."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return np.stack(
            [self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1
        )

    def deproject(self, u, v, depth_m) -> np.ndarray:
        """Optical-frame points (n, 3), m, of pixels (u, v) with depth ``depth_m`` (m,
        along the optical axis): X = ((u - cx) d / fx, (v - cy) d / fy, d)."""
        u, v, d = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (u, v, depth_m)))
        return np.stack([(u - self.cx) * d / self.fx, (v - self.cy) * d / self.fy, d], axis=-1)


@dataclass(frozen=True)
class DepthNoise:
    """Depth error model of the D435's active stereo (Intel's RMS-error formula).

    sigma_z = z^2 * subpixel / (f_px * B) is the standard deviation of the Gaussian depth
    error; f_px = (W / 2) / tan(HFOV / 2) is the depth imager's focal length, whatever
    the resolution of the colour-aligned image the depth is delivered in.
    """

    subpixel: float = 0.08
    """Stereo matching sub-pixel accuracy (px RMS); Intel quotes about 0.08."""
    baseline_m: float = 0.050
    """Stereo baseline (m); the right imager sits at +x of the depth origin."""
    depth_width_px: int = 848
    """Width of the depth imager's stream (px); 848 x 480 is Intel's recommended mode."""
    depth_hfov_deg: float = 87.0
    """Horizontal field of view of the depth imager (deg), 87 +- 3 for the D435."""
    quantisation_m: float = 0.001
    """Depth unit of the z16 stream (m)."""
    min_range_m: float = 0.2
    """Minimum depth (m) at 848 x 480; nearer pixels are invalid (0)."""
    max_range_m: float = 10.0
    """Maximum depth (m); farther pixels are invalid (0)."""
    edge_jump_ratio: float = 0.03
    """A depth step between 4-neighbours larger than this fraction of the depth makes
    both pixels invalid (flying pixels at foreground edges)."""
    stereo_shadow: bool = True
    """Invalidate pixels the right imager cannot see (left of foreground objects)."""

    @property
    def focal_px(self) -> float:
        """Depth imager focal length (px)."""
        return (self.depth_width_px / 2.0) / math.tan(math.radians(self.depth_hfov_deg) / 2.0)

    def sigma_m(self, depth_m):
        """Standard deviation of the depth error (m) at depth ``depth_m`` (m)."""
        z = np.asarray(depth_m, dtype=float)
        return z * z * self.subpixel / (self.focal_px * self.baseline_m)


@dataclass(frozen=True)
class Frame:
    """One capture: images, intrinsics, time, and ground truth for scoring only.

    ``depth_m`` is float32 metres along the optical axis, 0 where invalid. The fields
    ``camera_pose``, ``labels`` and ``label_names`` come from the simulator and must
    never feed an estimate; they are there to score one.
    """

    rgb: np.ndarray | None
    """(H, W, 3) uint8 colour image, or None when not rendered."""
    depth_m: np.ndarray
    """(H, W) float32 depth (m), 0 = invalid."""
    intrinsics: Intrinsics
    """Pinhole intrinsics of both images (depth is aligned to colour)."""
    timestamp_s: float
    """Simulation time of the capture (s)."""
    camera_pose: np.ndarray
    """(4, 4) true pose of the optical frame in the robot base frame (scoring only)."""
    labels: np.ndarray | None = None
    """(H, W) int32 MuJoCo body id seen at each pixel, -1 none, -2 a site (scoring only)."""
    label_names: tuple[str, ...] = field(default=())
    """Body names indexed by ``labels`` (scoring only)."""
    noisy: bool = False
    """Whether the depth went through :class:`DepthNoise`."""


def _shadow_mask(depth: np.ndarray, fb_px_m: float) -> np.ndarray:
    """Pixels of the (left) depth image hidden from the right imager at +x.

    With disparity d = f B / z, pixel u lands at u - d in the right image; it is
    occluded when a pixel to its right lands at or left of it (a nearer surface).
    """
    w = depth.shape[1]
    with np.errstate(divide="ignore"):
        disparity = np.where(depth > 0, fb_px_m / depth, 0.0)
    shifted = np.arange(w, dtype=np.float32)[None, :] - disparity
    shifted[depth <= 0] = np.inf
    run_min = np.minimum.accumulate(shifted[:, ::-1], axis=1)[:, ::-1]
    right_min = np.full_like(shifted, np.inf)
    right_min[:, :-1] = run_min[:, 1:]
    return right_min < shifted - 1e-3


def _edge_mask(depth: np.ndarray, ratio: float) -> np.ndarray:
    """Both pixels of every 4-neighbour pair whose depth step exceeds ``ratio`` x depth."""
    mask = np.zeros(depth.shape, dtype=bool)
    for axis in (0, 1):
        a = depth[:-1, :] if axis == 0 else depth[:, :-1]
        b = depth[1:, :] if axis == 0 else depth[:, 1:]
        jump = np.abs(a - b) > ratio * np.minimum(a, b)
        if axis == 0:
            mask[:-1, :] |= jump
            mask[1:, :] |= jump
        else:
            mask[:, :-1] |= jump
            mask[:, 1:] |= jump
    return mask


def apply_depth_noise(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    noise: DepthNoise,
    rng: np.random.Generator,
) -> np.ndarray:
    """Turn an ideal depth image (m, 0 = no return) into a D435-like one.

    Stereo shadow and edge pixels are found on the ideal geometry, then Gaussian error
    of standard deviation ``noise.sigma_m(z)`` is added, the depth quantised and the
    out-of-range pixels set to 0. Returns a new float32 (H, W) array.
    """
    z = np.asarray(depth_m, dtype=np.float32)
    if z.ndim != 2 or z.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image must have shape ({intrinsics.height}, {intrinsics.width}), got {z.shape}"
        )
    z = np.where(np.isfinite(z) & (z > 0), z, 0.0).astype(np.float32)
    invalid = z <= 0
    if noise.stereo_shadow:
        invalid |= _shadow_mask(z, intrinsics.fx * noise.baseline_m)
    if noise.edge_jump_ratio > 0:
        invalid |= _edge_mask(z, noise.edge_jump_ratio)
    sigma = noise.sigma_m(z).astype(np.float32)
    noisy = z + sigma * rng.standard_normal(z.shape, dtype=np.float32)
    if noise.quantisation_m > 0:
        noisy = np.round(noisy / noise.quantisation_m) * np.float32(noise.quantisation_m)
    invalid |= (noisy < noise.min_range_m) | (noisy > noise.max_range_m)
    noisy[invalid] = 0.0
    return noisy.astype(np.float32)


class D435Camera:
    """A RealSense D435 simulated on a MuJoCo camera of ``model``.

    Args:
        model: the compiled scene.
        camera: name of the MuJoCo camera the D435 sits on.
        width: image width (px); 640 or 848 at 480 rows are the D435's modes. Must fit
            ``<visual><global offwidth offheight>``.
        height: image height (px).
        noise: True for :class:`DepthNoise` defaults, a ``DepthNoise`` to set it, False
            for an ideal camera (exact depth, no invalid pixels but the background).
        rgb: render the colour image.
        labels: render MuJoCo's segmentation (ground truth for scoring).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str = "scene_camera",
        width: int = 640,
        height: int = 480,
        noise: bool | DepthNoise = True,
        rgb: bool = True,
        labels: bool = True,
    ):
        off_w, off_h = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
        if not (0 < width <= off_w and 0 < height <= off_h):
            raise ValueError(
                f"image size {width} x {height} must fit the model's offscreen buffer "
                f"{off_w} x {off_h} (<visual><global offwidth offheight>)"
            )
        self.model = model
        self.camera_id = int(model.camera(camera).id)
        self.camera_name = camera
        self.intrinsics = Intrinsics.from_fovy(width, height, float(model.cam_fovy[self.camera_id]))
        self.noise = DepthNoise() if noise is True else (noise or None)
        self.render_rgb, self.render_labels = bool(rgb), bool(labels)
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._option = mujoco.MjvOption()
        self._marker_option = mujoco.MjvOption()
        self._marker_option.sitegroup[MARKER_SITE_GROUP] = 1
        self._far_m = float(model.vis.map.zfar * model.stat.extent)
        self._label_names = tuple(model.body(i).name for i in range(model.nbody))
        self._base_body = int(model.body("base").id) if _has_body(model, "base") else 0

    def close(self) -> None:
        """Release the renderer's OpenGL context."""
        self._renderer.close()

    def camera_pose(self, data: mujoco.MjData) -> np.ndarray:
        """True (4, 4) pose of the optical frame in the robot base frame (scoring)."""
        world_from_cam = np.eye(4)
        world_from_cam[:3, :3] = data.cam_xmat[self.camera_id].reshape(3, 3) @ _MJ_TO_OPTICAL
        world_from_cam[:3, 3] = data.cam_xpos[self.camera_id]
        world_from_base = np.eye(4)
        world_from_base[:3, :3] = data.xmat[self._base_body].reshape(3, 3)
        world_from_base[:3, 3] = data.xpos[self._base_body]
        return np.linalg.solve(world_from_base, world_from_cam)

    def render_ideal(self, data: mujoco.MjData, show_marker: bool = False) -> Frame:
        """Render one ideal frame: exact depth (far-plane pixels set to 0)."""
        r, opt = self._renderer, (self._marker_option if show_marker else self._option)
        r.update_scene(data, camera=self.camera_id, scene_option=opt)
        rgb = r.render().copy() if self.render_rgb else None
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        depth[~np.isfinite(depth) | (depth >= self._far_m * (1.0 - 1e-4))] = 0.0
        labels = None
        if self.render_labels:
            r.enable_segmentation_rendering()
            seg = r.render()
            r.disable_segmentation_rendering()
            labels = np.full(seg.shape[:2], -1, dtype=np.int32)
            geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            labels[geom] = self.model.geom_bodyid[seg[..., 0][geom]]
            labels[seg[..., 1] == int(mujoco.mjtObj.mjOBJ_SITE)] = -2
        return Frame(
            rgb=rgb,
            depth_m=depth,
            intrinsics=self.intrinsics,
            timestamp_s=float(data.time),
            camera_pose=self.camera_pose(data),
            labels=labels,
            label_names=self._label_names,
        )

    def add_noise(self, frame: Frame, rng: np.random.Generator) -> Frame:
        """A copy of an ideal ``frame`` with this camera's depth noise (no-op if ideal)."""
        if self.noise is None:
            return frame
        depth = apply_depth_noise(frame.depth_m, frame.intrinsics, self.noise, rng)
        return replace(frame, depth_m=depth, noisy=True)

    def capture(
        self, data: mujoco.MjData, rng: np.random.Generator | None = None, show_marker: bool = False
    ) -> Frame:
        """Render and, with noise on, corrupt one frame; ``rng`` seeds the noise
        (required when the camera is noisy)."""
        frame = self.render_ideal(data, show_marker=show_marker)
        if self.noise is None:
            return frame
        if rng is None:
            raise ValueError("a noisy D435Camera needs rng (a numpy Generator) to capture")
        return self.add_noise(frame, rng)


def _has_body(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0


__all__ = [
    "LINK_FROM_OPTICAL",
    "MARKER_SITE_GROUP",
    "D435Camera",
    "DepthNoise",
    "Frame",
    "Intrinsics",
    "apply_depth_noise",
]
