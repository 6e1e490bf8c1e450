"""Camera-to-robot calibration from four marker points (thesis section 4.2).

A red marker held at the tool point is shown to the camera in four arm poses, three
in one plane and one outside it. For each pose the camera point is the mean of five
clicks on the marker in the point cloud and the robot point is the marker's position
from forward kinematics. The rigid transform camera_link -> robot base follows in
closed form: least squares (Kabsch / Arun / Umeyama, the default) or the frame
construction the thesis's reference uses (a frame built on the points in each space).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from jaco_env.perception.camera import LINK_FROM_OPTICAL, D435Camera
from jaco_env.robot import JacoRobot

#: Name of the marker site (a red sphere at the tool point, ``jaco_j2n6s300.xml``).
MARKER_SITE = "calibration_marker"

#: The four calibration arm poses (rad): the marker at (0.30, -0.40, 0.15),
#: (-0.25, -0.45, 0.15), (0.05, -0.75, 0.15) m, one plane above the table, and at
#: (0.05, -0.55, 0.40) m, outside it; all in full view of ``scene_camera`` (found by IK
#: with the hand horizontal, the marker facing the camera).
CALIBRATION_QPOS = np.array(
    [
        [3.5609, 4.2901, 1.1337, 0.9832, 1.9097, 2.5114],
        [5.7663, 4.2850, 1.4694, 4.0065, 1.8550, 2.2297],
        [4.9108, 4.4077, 1.9248, 3.5071, 1.2174, 2.4027],
        [5.1207, 3.8263, 1.7581, 4.0962, 1.9296, 1.4434],
    ]
)
CALIBRATION_QPOS.setflags(write=False)

METHODS = ("kabsch", "frame_construction")


def _homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def _check_pairs(a, b) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise ValueError(
            f"calibration points must be two (n, 3) arrays of the same shape, got "
            f"{a.shape} and {b.shape}"
        )
    if a.shape[0] < 3:
        raise ValueError(f"calibration needs at least 3 point pairs, got {a.shape[0]}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("calibration points contain NaN or infinite coordinates")
    for name, p in (("camera", a), ("robot", b)):
        s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
        if s[1] < 1e-6 * max(s[0], 1e-3) or s[1] < 1e-6:
            raise ValueError(
                f"degenerate calibration points: the {name} points are collinear or "
                f"coincident (singular values {np.round(s, 6).tolist()} m)"
            )
    return a, b


def kabsch(a, b) -> np.ndarray:
    """Least-squares rigid transform (4, 4) with b ~= R a + t (Arun et al. 1987,
    Umeyama 1991): R = V diag(1, 1, det(V U^T)) U^T from H = sum (a - a_mean)(b -
    b_mean)^T = U S V^T."""
    a, b = _check_pairs(a, b)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return _homogeneous(r, cb - r @ ca)


def _frame_on(points: np.ndarray) -> np.ndarray:
    """Frame (4, 4) built on four points: origin p1, x toward p2, z normal to
    (p1, p2, p3) on the side of p4, y = z x x."""
    p1, p2, p3, p4 = points[:4]
    x = p2 - p1
    x /= np.linalg.norm(x)
    z = np.cross(x, p3 - p1)
    z /= np.linalg.norm(z)
    side = float(np.dot(z, p4 - p1))
    if abs(side) < 1e-3:
        raise ValueError(
            "degenerate calibration points: the fourth point lies in the plane of the "
            f"first three ({side * 1e3:.2f} mm from it); frame construction needs it outside"
        )
    if side < 0:
        z = -z
    return _homogeneous(np.stack([x, np.cross(z, x), z], axis=1), p1)


def frame_construction(a, b) -> np.ndarray:
    """Rigid transform (4, 4) with b ~= R a + t from the same frame built on the first
    four points in each space: T = F_b F_a^-1 (the thesis's calibration)."""
    a, b = _check_pairs(a, b)
    if a.shape[0] < 4:
        raise ValueError(f"frame construction needs 4 point pairs, got {a.shape[0]}")
    return _frame_on(b) @ np.linalg.inv(_frame_on(a))


def rotation_angle_deg(r: np.ndarray) -> float:
    """Angle (deg) of a rotation matrix, robust near 0 and 180 degrees."""
    c = (np.trace(r) - 1.0) / 2.0
    s = np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    return math.degrees(math.atan2(s, c))


@dataclass(frozen=True)
class CameraCalibration:
    """Pose of the camera in the robot base frame, as estimated by a calibration."""

    base_from_link: np.ndarray
    """(4, 4) transform camera_link -> robot base."""
    method: str = "kabsch"
    """How it was obtained: ``"kabsch"``, ``"frame_construction"`` or ``"truth"``."""
    camera_points_m: np.ndarray | None = None
    """(n, 3) calibration points in camera_link (m), if any."""
    robot_points_m: np.ndarray | None = None
    """(n, 3) the same points in the robot base frame (m), if any."""

    @classmethod
    def from_points(cls, camera_points_m, robot_points_m, method: str = "kabsch"):
        """Fit camera_link -> base to point pairs with ``method`` (one of ``METHODS``)."""
        if method not in METHODS:
            raise ValueError(f"calibration method must be one of {METHODS}, got {method!r}")
        fit = kabsch if method == "kabsch" else frame_construction
        a, b = _check_pairs(camera_points_m, robot_points_m)
        return cls(fit(a, b), method, a.copy(), b.copy())

    @classmethod
    def calibrate(
        cls,
        model: mujoco.MjModel,
        rng: np.random.Generator,
        camera: D435Camera | None = None,
        method: str = "kabsch",
        clicks: ClickModel | None = None,
    ) -> CameraCalibration:
        """Run the click procedure (:func:`calibrate`) and keep the ``method`` fit."""
        if method not in METHODS:
            raise ValueError(f"calibration method must be one of {METHODS}, got {method!r}")
        return calibrate(model, rng, camera, clicks=clicks)[method]

    @classmethod
    def from_optical_pose(cls, base_from_optical: np.ndarray, method: str = "truth"):
        """The calibration of a known optical-frame pose (4, 4) (e.g. the truth)."""
        t = np.asarray(base_from_optical, dtype=float)
        if t.shape != (4, 4):
            raise ValueError(f"camera pose must be a (4, 4) matrix, got {t.shape}")
        link_from_optical = _homogeneous(LINK_FROM_OPTICAL, np.zeros(3))
        return cls(t @ np.linalg.inv(link_from_optical), method)

    @property
    def transform(self) -> np.ndarray:
        """(4, 4) camera_link -> robot base (a copy)."""
        return self.base_from_link.copy()

    @property
    def base_from_optical(self) -> np.ndarray:
        """(4, 4) optical frame -> robot base."""
        return self.base_from_link @ _homogeneous(LINK_FROM_OPTICAL, np.zeros(3))

    def residual_rms_m(self) -> float:
        """RMS distance (m) between the mapped camera points and the robot points."""
        if self.camera_points_m is None or self.robot_points_m is None:
            return float("nan")
        t = self.base_from_link
        mapped = self.camera_points_m @ t[:3, :3].T + t[:3, 3]
        return float(np.sqrt(np.mean(np.sum((mapped - self.robot_points_m) ** 2, axis=1))))

    def errors(self, true_base_from_optical: np.ndarray, points_base_m) -> dict[str, float]:
        """Error against the true camera pose: displacement (mm) of ``points_base_m``
        (n, 3) mapped through the estimate instead of the truth (mean and max), and the
        rotation error (deg)."""
        pts = np.atleast_2d(np.asarray(points_base_m, dtype=float))
        delta = self.base_from_optical @ np.linalg.inv(true_base_from_optical)
        moved = pts @ delta[:3, :3].T + delta[:3, 3]
        err = np.linalg.norm(moved - pts, axis=1) * 1e3
        return {
            "mean_mm": float(err.mean()),
            "max_mm": float(err.max()),
            "rotation_deg": rotation_angle_deg(delta[:3, :3]),
        }

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""

        def arr(x):
            return None if x is None else np.asarray(x).tolist()

        return {
            "frame": "camera_link -> robot base",
            "base_from_link": arr(self.base_from_link),
            "method": self.method,
            "camera_points_m": arr(self.camera_points_m),
            "robot_points_m": arr(self.robot_points_m),
        }

    def save(self, path: str | Path) -> None:
        """Write the calibration as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> CameraCalibration:
        """Read a calibration written by :meth:`save`.

        Raises:
            ValueError: the file is not JSON, or not a calibration (a missing, malformed
                or non-finite ``base_from_link``, an unknown method); the message names
                the file.
        """
        try:
            d = json.loads(Path(path).read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: not a calibration file: not JSON ({exc})") from exc
        if not isinstance(d, dict) or "base_from_link" not in d:
            raise ValueError(f"{path}: not a calibration file: no 'base_from_link' entry")
        try:
            t = np.asarray(d["base_from_link"], dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: base_from_link must be 4 x 4 numbers ({exc})") from exc
        if t.shape != (4, 4) or not np.isfinite(t).all():
            raise ValueError(f"{path}: base_from_link must be 4 x 4 finite numbers, got {t}")
        method = d.get("method", "kabsch")
        if method not in METHODS:
            raise ValueError(f"{path}: method must be one of {METHODS}, got {method!r}")

        def opt(k):
            try:
                return None if d.get(k) is None else np.asarray(d[k], dtype=float)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{path}: {k} must be numbers ({exc})") from exc

        return cls(t, method, opt("camera_points_m"), opt("robot_points_m"))


@dataclass(frozen=True)
class ClickModel:
    """How a person picks the marker in the point cloud."""

    clicks: int = 5
    """Clicks averaged per calibration point (the thesis's five)."""
    pixel_noise_px: float = 1.0
    """Standard deviation of a click around the marker's centre (px, each axis)."""
    max_attempts: int = 50
    """Clicks landing on invalid depth are repeated, at most this many times."""


def collect_points(
    model: mujoco.MjModel,
    camera: D435Camera,
    rng: np.random.Generator,
    qpos: np.ndarray = CALIBRATION_QPOS,
    clicks: ClickModel | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the click procedure on a scratch ``MjData`` of ``model``.

    Each pose is rendered once; each click sees a new noisy depth frame, lands on the
    marker's projected centre plus Gaussian pixel noise (rounded to a pixel), and is
    deprojected; the marker's centre lies one radius behind the clicked surface along
    the ray. Returns camera_link points (n, 3) and robot-frame marker positions (n, 3).
    """
    clicks = clicks or ClickModel()
    data = mujoco.MjData(model)
    robot = JacoRobot(model, data)
    site = model.site(MARKER_SITE)
    radius = float(site.size[0])
    intr = camera.intrinsics
    cam_pts, rob_pts = [], []
    for q in np.atleast_2d(qpos):
        robot.set_state(q, finger_qpos=robot.finger_low + 0.05)
        ideal = camera.render_ideal(data, show_marker=True)
        centre = data.site_xpos[site.id].copy()
        centre_opt = np.linalg.solve(ideal.camera_pose, np.append(centre, 1.0))[:3]
        uv = intr.project(centre_opt)[0]
        picked = []
        for _ in range(clicks.max_attempts):
            frame = camera.add_noise(ideal, rng)
            u, v = np.rint(uv + clicks.pixel_noise_px * rng.standard_normal(2)).astype(int)
            if not (0 <= u < intr.width and 0 <= v < intr.height):
                continue
            z = float(frame.depth_m[v, u])
            if z <= 0:
                continue
            p = intr.deproject(u, v, z)
            picked.append(p + radius * p / np.linalg.norm(p))
            if len(picked) == clicks.clicks:
                break
        else:
            raise RuntimeError(
                f"could not click the marker {clicks.clicks} times at pose {np.round(q, 3)}"
            )
        cam_pts.append(LINK_FROM_OPTICAL @ np.mean(picked, axis=0))
        rob_pts.append(centre)
    return np.array(cam_pts), np.array(rob_pts)


def calibrate(
    model: mujoco.MjModel,
    rng: np.random.Generator,
    camera: D435Camera | None = None,
    qpos: np.ndarray = CALIBRATION_QPOS,
    clicks: ClickModel | None = None,
) -> dict[str, CameraCalibration]:
    """The thesis's calibration: collect the four point pairs once and fit them with
    every method. Returns ``{"kabsch": ..., "frame_construction": ...}``."""
    own = camera is None
    camera = camera or D435Camera(model, rgb=False, labels=False)
    try:
        cam_pts, rob_pts = collect_points(model, camera, rng, qpos, clicks)
    finally:
        if own:
            camera.close()
    return {m: CameraCalibration.from_points(cam_pts, rob_pts, m) for m in METHODS}


__all__ = [
    "CALIBRATION_QPOS",
    "MARKER_SITE",
    "METHODS",
    "CameraCalibration",
    "ClickModel",
    "calibrate",
    "collect_points",
    "frame_construction",
    "kabsch",
    "rotation_angle_deg",
]
