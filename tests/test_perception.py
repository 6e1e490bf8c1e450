"""Tests of jaco_env.perception: camera, point cloud, segmentation, grasps, calibration."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import jaco_env
from jaco_env.perception import (
    CameraCalibration,
    ClickModel,
    D435Camera,
    DepthNoise,
    Intrinsics,
    apply_depth_noise,
    calibrate,
    env_goal,
    frame_construction,
    grasp_errors,
    kabsch,
    perceive_grasps,
)
from jaco_env.perception.calibration import MARKER_SITE
from jaco_env.perception.camera import MARKER_SITE_GROUP
from jaco_env.perception.cloud import (
    Plane,
    depth_to_points,
    euclidean_clusters,
    normals_at,
    ransac_plane,
    statistical_outlier_mask,
    voxel_downsample,
)
from jaco_env.perception.grasp import FLIP_ABOUT_CLOSING, quat_to_mat
from jaco_env.perception.pipeline import clear_edges
from jaco_env.perception.refined import refined_grasp
from jaco_env.perception.segmentation import merge_by_footprint
from jaco_env.perception.zapata import zapata_impata_grasp

INTR = Intrinsics.from_fovy(640, 480, 42.0)


@pytest.fixture(scope="module")
def camera(model):
    cam = D435Camera(model)
    yield cam
    cam.close()


@pytest.fixture(scope="module")
def scene():
    """A seeded JacoReach-v0 scene with three objects (the env is the ground truth)."""
    env = gym.make("JacoReach-v0", n_objects=3)
    env.reset(seed=7)
    yield env.unwrapped
    env.close()


def _random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _cylinder_view(centre, radius, height, viewpoint, spacing=0.002, noise=0.0, rng=None):
    """Points of an upright cylinder's wall and top that a camera at ``viewpoint`` sees."""
    theta = np.arange(0, 2 * np.pi, spacing / radius)
    h = np.arange(spacing, height, spacing)
    tt, hh = np.meshgrid(theta, h)
    wall = np.stack([centre[0] + radius * np.cos(tt), centre[1] + radius * np.sin(tt), hh], -1)
    wall = wall.reshape(-1, 3)
    normal = np.stack([np.cos(tt), np.sin(tt), 0 * tt], -1).reshape(-1, 3)
    wall = wall[np.einsum("ij,ij->i", normal, viewpoint - wall) > 0]
    g = np.arange(-radius, radius, spacing)
    gx, gy = np.meshgrid(g, g)
    inside = gx**2 + gy**2 < radius**2
    top = np.stack([centre[0] + gx[inside], centre[1] + gy[inside], 0 * gx[inside] + height], -1)
    pts = np.vstack([wall, top])
    if noise:
        ray = pts - viewpoint
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        pts = pts + noise * rng.standard_normal(len(pts))[:, None] * ray
    return pts


# -- camera ------------------------------------------------------------------------
def test_intrinsics_follow_mujoco_fovy():
    assert INTR.fx == INTR.fy == pytest.approx(240.0 / math.tan(math.radians(21.0)))
    assert (INTR.cx, INTR.cy) == (319.5, 239.5)
    p = INTR.deproject([0, 639, 100], [0, 479, 300], [1.0, 2.0, 0.5])
    np.testing.assert_allclose(INTR.project(p), [[0, 0], [639, 479], [100, 300]], atol=1e-9)


def test_noise_sigma_matches_intel_formula():
    """sigma_z = z^2 subpixel / (f B) at 848 px: about 0.9, 3.8, 8.5 mm at 0.5, 1, 1.5 m
    (87-90 deg); the sigma is a standard deviation, not squared again."""
    figures = np.array([0.9e-3, 3.8e-3, 8.5e-3])
    z = np.array([0.5, 1.0, 1.5])
    np.testing.assert_allclose(DepthNoise(depth_hfov_deg=90.0).sigma_m(z), figures, rtol=0.05)
    default = DepthNoise().sigma_m(z)  # 87 deg, the D435's nominal field of view
    assert np.all(default <= figures * 1.05) and np.all(default >= figures * 0.9)
    depth = np.full((480, 640), 1.0, dtype=np.float32)
    noisy = apply_depth_noise(depth, INTR, DepthNoise(), np.random.default_rng(0))
    sigma = DepthNoise().sigma_m(1.0)
    assert np.std(noisy[noisy > 0]) == pytest.approx(
        math.hypot(sigma, 1e-3 / math.sqrt(12)), rel=0.03
    )
    assert np.all(np.abs(np.round(noisy * 1000) - noisy * 1000) < 1e-3)  # 1 mm quantisation


def test_noise_invalidates_range_shadow_and_edges():
    depth = np.full((480, 640), 1.2, dtype=np.float32)
    depth[200:280, 300:340] = 0.6  # a foreground block
    depth[:10] = 0.1  # too near
    noise = DepthNoise(subpixel=0.0)
    out = apply_depth_noise(depth, INTR, noise, np.random.default_rng(0))
    assert np.all(out[:10] == 0)
    shadow = INTR.fx * noise.baseline_m * (1 / 0.6 - 1 / 1.2)  # px, left of the block
    row = out[240]
    lost = np.flatnonzero(row[:300] == 0)
    assert lost.min() >= 300 - shadow - 2 and lost.size == pytest.approx(shadow, abs=2)
    assert row[338] > 0 and row[339] == 0 and row[340] == 0 and row[341] > 0  # the edge pair
    assert row[300] == 0 and row[301] > 0  # the block's own left edge pixel


def test_camera_frames_and_ideal_depth(model, camera):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    frame = camera.render_ideal(data)
    assert frame.depth_m.shape == (480, 640) and frame.rgb.shape == (480, 640, 3)
    assert frame.depth_m.dtype == np.float32 and not frame.noisy
    assert np.any(frame.depth_m == 0)  # the sky: no return, far plane masked
    assert frame.depth_m.max() < 20.0
    pts, pix = depth_to_points(frame.depth_m, frame.intrinsics, transform=frame.camera_pose)
    g = model.geom("table")
    inner = np.all(np.abs(pts[:, :2] - g.pos[:2]) < g.size[:2] - 0.02, axis=1)
    top = (frame.labels.ravel()[pix] == model.body("world").id) & inner & (pts[:, 2] > -0.1)
    assert top.sum() > 10_000 and np.abs(pts[top, 2]).max() < 1e-4  # the top is at z = 0
    noisy = camera.capture(data, np.random.default_rng(1))
    again = camera.capture(data, np.random.default_rng(1))
    np.testing.assert_array_equal(noisy.depth_m, again.depth_m)
    with pytest.raises(ValueError, match="rng"):
        camera.capture(data)
    with pytest.raises(ValueError, match="offscreen"):
        D435Camera(model, width=1920, height=1080)


def test_plane_at_known_depth_gives_that_depth():
    xml = """<mujoco><visual><global offwidth="640" offheight="480"/></visual><worldbody>
      <geom type="plane" size="5 5 0.1"/>
      <camera name="down" pos="0.3 -0.2 0.8" fovy="42"/></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    cam = D435Camera(m, camera="down", noise=False, rgb=False, labels=False)
    try:
        frame = cam.render_ideal(d)
    finally:
        cam.close()
    np.testing.assert_allclose(frame.depth_m, 0.8, atol=1e-4)  # distance from the camera plane
    pts, _ = depth_to_points(frame.depth_m, frame.intrinsics, transform=frame.camera_pose)
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-4)
    corner = pts[0]  # pixel (0, 0): top left, x left and y up of the camera in the world
    assert corner[0] < 0.3 and corner[1] > -0.2


# -- point cloud ---------------------------------------------------------------------
def test_depth_to_points_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        depth_to_points(np.ones((10, 10)), INTR)
    with pytest.raises(ValueError, match="no valid pixel"):
        depth_to_points(np.full((480, 640), np.nan), INTR)
    with pytest.raises(ValueError, match="at least"):
        voxel_downsample(np.zeros((0, 3)), 0.01)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        ransac_plane(np.zeros((5, 2)), np.random.default_rng(0))


def test_ransac_finds_the_plane_among_outliers():
    rng = np.random.default_rng(0)
    n = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    basis = np.linalg.svd(n[None])[2][1:]
    plane = rng.uniform(-0.5, 0.5, (3000, 2)) @ basis + 0.003 * rng.standard_normal((3000, 1)) * n
    outliers = rng.uniform(-0.5, 0.5, (1500, 3))
    pts = np.vstack([plane + 0.2 * n, outliers])
    fit, inliers = ransac_plane(pts, rng)
    assert abs(abs(fit.normal @ n) - 1.0) < 1e-4
    assert abs(abs(fit.offset) - 0.2) < 2e-3
    assert inliers[:3000].mean() > 0.99
    again, _ = ransac_plane(pts, np.random.default_rng(0))
    fit2, _ = ransac_plane(pts, np.random.default_rng(0))
    np.testing.assert_array_equal(again.normal, fit2.normal)


def test_clustering_voxels_outliers_and_normals():
    rng = np.random.default_rng(1)
    blobs = [
        c + 0.004 * rng.standard_normal((400, 3)) for c in ([0, 0, 0], [0.2, 0, 0], [0, 0.3, 0])
    ]
    pts = np.vstack([*blobs, np.array([[1.0, 1.0, 1.0]])])
    labels = euclidean_clusters(pts, 0.01, min_size=30)
    assert labels.max() == 2 and labels[-1] == -1
    assert all(len(set(labels[i * 400 : (i + 1) * 400])) == 1 for i in range(3))
    centres, inv = voxel_downsample(np.array([[0.001, 0, 0], [0.003, 0, 0], [0.011, 0, 0]]), 0.01)
    np.testing.assert_allclose(centres[inv[0]], [0.002, 0, 0])
    assert len(centres) == 2
    keep = statistical_outlier_mask(pts)
    assert not keep[-1] and keep[:1200].mean() > 0.8
    grid = np.stack(np.meshgrid(np.arange(0, 0.1, 0.004), np.arange(0, 0.1, 0.004)), -1)
    flat = np.column_stack([grid.reshape(-1, 2), np.full(grid.size // 2, 0.5)])
    normals, curvature = normals_at(flat, flat[:5])
    np.testing.assert_allclose(np.abs(normals[:, 2]), 1.0, atol=1e-9)
    assert np.all(normals[:, 2] < 0)  # turned toward the camera at the origin
    np.testing.assert_allclose(curvature, 0.0, atol=1e-9)


def test_footprint_merge_joins_split_objects():
    rng = np.random.default_rng(2)
    low = np.column_stack([rng.uniform(0, 0.05, (200, 2)), rng.uniform(0.02, 0.08, 200)])
    high = np.column_stack([rng.uniform(0.01, 0.04, (50, 2)), rng.uniform(0.12, 0.14, 50)])
    far = low + np.array([0.3, 0.0, 0.0])
    labels = np.r_[np.zeros(200), np.ones(50), np.full(200, 2)].astype(int)
    merged = merge_by_footprint(np.vstack([low, high, far]), labels, Plane(np.eye(3)[2], 0.0), 0.01)
    assert merged[0] == merged[200] and merged[0] != merged[-1]


def test_clear_edges_sees_an_occluder():
    depth = np.full((100, 200), 1.5)
    depth[20:80, 100:140] = 1.0  # the object
    depth[10:90, 80:104] = 0.8  # a nearer object covering its left edge
    obj = np.flatnonzero((depth == 1.0).ravel())
    assert clear_edges(depth, obj, 1.0, 2) == (False, True)  # image left = low lateral
    assert clear_edges(depth, obj, -1.0, 2) == (True, False)
    depth[10:90, 80:104] = 1.5
    assert clear_edges(depth, obj, 1.0, 2) == (True, True)


# -- grasps -------------------------------------------------------------------------
def test_refined_grasp_of_a_cylinder_lands_on_its_axis():
    rng = np.random.default_rng(3)
    view = np.array([0.75, 0.15, 0.6])
    centre = np.array([0.1, -0.6, 0.0])
    pts = _cylinder_view(centre, 0.033, 0.12, view, noise=0.002, rng=rng)
    table = Plane(np.array([0.0, 0.0, 1.0]), 0.0)
    est, fit = refined_grasp(pts, table, viewpoint=view)
    assert fit.shape == "cylinder"
    assert np.linalg.norm(est.position[:2] - centre[:2]) < 1.5e-3
    assert est.position[2] == pytest.approx(0.06, abs=2e-3)
    assert fit.half_extents_m[0] == pytest.approx(0.033, abs=2e-3)
    np.testing.assert_allclose(
        np.linalg.norm(est.contacts[:, :2] - centre[:2], axis=1), 0.033, atol=3e-3
    )
    goal = env_goal(est.position, est.rotation)
    hand = quat_to_mat(goal[3:])
    radial = centre[:2] / np.linalg.norm(centre[:2])
    assert hand[2, 1] == pytest.approx(1.0, abs=1e-6)  # hand y up
    assert hand[:2, 2] @ radial == pytest.approx(1.0, abs=1e-3)  # approach away from the arm


def test_faithful_grasp_of_a_cylinder():
    """The method of Zapata-Impata et al. in the optical frame: its contacts straddle the
    axis across the view, its closing line is horizontal, its y is the axis."""
    view = np.array([0.0, 0.0, 0.0])
    centre = np.array([0.0, 0.0, 0.8])
    # an upright cylinder seen from the side, optical frame: the axis is -y (up)
    rng = np.random.default_rng(4)
    local = _cylinder_view(np.zeros(3), 0.04, 0.15, np.array([0.0, -0.8, 0.3]), rng=rng)
    pts = centre + local[:, [0, 2, 1]] * [1, -1, 1] + [0, 0.05, 0]
    est = zapata_impata_grasp(pts, table_normal=np.array([0.0, -1.0, 0.0]), viewpoint=view)
    z = est.rotation[:, 2]
    # the closing line across the view and within the ranking's tolerance of horizontal
    assert abs(z[1]) < 0.3 and abs(z[0]) > 0.9
    # PCA of the visible half finds the axis, up, tilted toward the camera by the top
    assert est.axis @ np.array([0.0, -1.0, 0.0]) > math.cos(math.radians(15))
    assert est.rotation[:, 1] @ est.axis > 0.95  # y' = the axis square to the closing line
    assert np.linalg.det(est.rotation) == pytest.approx(1.0)
    assert abs(est.position[0] - centre[0]) < 0.005 and est.width_m == pytest.approx(0.08, abs=0.01)


def test_goal_convention_matches_the_environments(scene):
    """A grasp built from the true geometry gives exactly the environments' goal."""
    for name in scene.objects:
        true = scene.grasp_pose(name)
        centre = scene.data.mocap_pos[scene.model.body(name).mocapid[0]]
        up = np.array([0.0, 0.0, 1.0])
        radial = np.array([centre[0], centre[1], 0.0]) / np.hypot(centre[0], centre[1])
        closing = np.cross(radial, up)
        for rot in (np.stack([radial, up, closing], 1), np.stack([-radial, -up, closing], 1)):
            goal = env_goal(centre, rot)
            pos, ori = grasp_errors(goal, true)
            assert pos < 1e-9 and ori < 1e-6
    flipped = true.copy()
    flipped[3:] = jaco_env.kinematics.mat_to_quat(quat_to_mat(true[3:]) @ FLIP_ABOUT_CLOSING)
    assert grasp_errors(flipped, true)[1] < 1e-6  # the symmetric grasp is no error


# -- calibration ----------------------------------------------------------------------
def test_calibration_recovers_a_known_transform():
    rng = np.random.default_rng(5)
    truth = np.eye(4)
    truth[:3, :3], truth[:3, 3] = _random_rotation(rng), rng.uniform(-1, 1, 3)
    cam = np.array([[0.3, 0.1, 0.9], [-0.2, 0.05, 1.1], [0.05, 0.2, 1.3], [0.0, -0.2, 1.0]])
    robot = cam @ truth[:3, :3].T + truth[:3, 3]
    for fit in (kabsch, frame_construction):
        np.testing.assert_allclose(fit(cam, robot), truth, atol=1e-12)
    cal = CameraCalibration.from_points(cam, robot)
    assert cal.residual_rms_m() < 1e-12


def test_calibration_rejects_degenerate_points(tmp_path):
    line = np.array([[0, 0, 1.0], [0.1, 0, 1.0], [0.2, 0, 1.0], [0.3, 0, 1.0]])
    with pytest.raises(ValueError, match="collinear"):
        kabsch(line, line)
    with pytest.raises(ValueError, match="same shape"):
        kabsch(line, line[:3])
    flat = np.array([[0, 0, 1.0], [0.1, 0, 1.0], [0, 0.1, 1.0], [0.1, 0.1, 1.0]])
    kabsch(flat, flat)  # four coplanar points still fix a rotation
    with pytest.raises(ValueError, match="outside"):
        frame_construction(flat, flat)
    with pytest.raises(ValueError, match="method"):
        CameraCalibration.from_points(flat, flat, method="svd")
    tetra = flat + np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0.1]])
    cal = CameraCalibration.from_points(tetra, tetra + 0.5, method="frame_construction")
    cal.save(tmp_path / "cal.json")
    back = CameraCalibration.load(tmp_path / "cal.json")
    np.testing.assert_array_equal(back.base_from_link, cal.base_from_link)
    np.testing.assert_array_equal(back.camera_points_m, cal.camera_points_m)


def test_simulated_calibration_without_noise_is_exact(model):
    camera = D435Camera(model, noise=False, rgb=False, labels=False)
    try:
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        truth = camera.camera_pose(data)
        fits = calibrate(
            model, np.random.default_rng(0), camera, clicks=ClickModel(pixel_noise_px=0)
        )
    finally:
        camera.close()
    for fit in fits.values():
        err = fit.errors(truth, fit.robot_points_m)
        assert err["max_mm"] < 1.0 and err["rotation_deg"] < 0.1
    site = model.site(MARKER_SITE)
    assert site.group[0] == MARKER_SITE_GROUP
    assert mujoco.MjvOption().sitegroup[MARKER_SITE_GROUP] == 0  # hidden in other renders


# -- the whole chain -------------------------------------------------------------------
def test_perceive_grasps_end_to_end(model, camera, scene):
    rng = np.random.default_rng(11)
    frame = camera.capture(scene.data, rng)
    calibration = CameraCalibration.from_optical_pose(frame.camera_pose)
    result = perceive_grasps(frame, calibration, rng=np.random.default_rng(0))
    found = result.by_name()
    assert set(found) == set(scene.objects) and len(result.objects) == len(scene.objects)
    for name in scene.objects:
        pos, ori = grasp_errors(found[name].goal, scene.grasp_pose(name))
        assert pos < 0.012 and ori < math.radians(3)
    again = perceive_grasps(frame, calibration, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(result.goals(), again.goals())
    faithful = perceive_grasps(frame, calibration, "zapata_impata", np.random.default_rng(0))
    assert set(faithful.by_name()) == set(scene.objects)
    assert result.timings_ms["total"] > 0 and result.goals().shape == (3, 7)
    with pytest.raises(ValueError, match="method"):
        perceive_grasps(frame, calibration, "geograsp")


def test_closed_loop_summary_and_targets():
    from benchmarks.perception_loop import summarise_closed_loop
    from benchmarks.perception_report import closed_loop_targets

    def row(i, final_mm, camera_s, truth_s):
        out = {"episode": i, "seed": i, "calibration": i % 2, "camera_mm": 3.0}
        for src, s in (("camera", camera_s), ("truth", truth_s)):
            out.update(
                {
                    f"{src}_final_mm": final_mm if src == "camera" else 1.0,
                    f"{src}_final_deg": 0.3,
                    f"{src}_is_success": final_mm < 10.0,
                    f"{src}_reached_s": s,
                    f"{src}_goal_seen_mm": 2.0,
                    f"{src}_goal_found": True,
                }
            )
        return out

    rows = [
        row(0, 2.0, 3.0, 3.0),
        row(1, 2.5, 3.1, 3.0),
        row(2, 25.0, None, 3.2),
        row(3, 3.0, 5.0, 3.0),
    ]
    loop = summarise_closed_loop(rows)
    assert loop["camera"]["success"] == 0.75 and loop["truth"]["success"] == 1.0
    assert loop["within_time"] == 0.5  # one never reached 2 cm, one 2 s late
    assert loop["abs_dt_s"]["max"] == pytest.approx(2.0) and loop["calibrations"] == 2
    assert [t["met"] for t in closed_loop_targets(loop)] == [False, False]
    assert all(t["met"] for t in closed_loop_targets(summarise_closed_loop(rows[:2])))
