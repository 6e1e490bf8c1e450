"""Run the thesis's four-point camera calibration in simulation and print its error.

    python -m jaco_env.perception.calibrate --seed 0
    python -m jaco_env.perception.calibrate --seed 3 --out calibration.json

The arm shows the red marker to ``scene_camera`` in the four calibration poses; each
camera point is the mean of five clicks with 1 px noise on noisy D435 depth frames;
the robot point is the marker's position by forward kinematics. Both fits (Kabsch
least squares and the thesis's frame construction) are scored against the true
camera pose: displacement at the points' centroid and at the objects of a
``JacoReach-v0`` scene with five objects (same seed), and the rotation error.
"""

from __future__ import annotations

import argparse
import os
import sys

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np

import jaco_env  # noqa: F401  (registers the environments)
from jaco_env.perception.calibration import ClickModel, calibrate
from jaco_env.perception.camera import D435Camera
from jaco_env.robot import load_model


def object_points(seed: int, n_objects: int = 5) -> np.ndarray:
    """Grasp positions (n, 3) of a ``JacoReach-v0`` scene (m, base frame)."""
    env = gym.make("JacoReach-v0", n_objects=n_objects)
    try:
        env.reset(seed=seed)
        base = env.unwrapped
        return np.array([base.grasp_pose(name)[:3] for name in base.objects])
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    """Command line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the clicks and noise")
    parser.add_argument("--width", type=int, default=640, help="image width (px)")
    parser.add_argument("--height", type=int, default=480, help="image height (px)")
    parser.add_argument("--clicks", type=int, default=5, help="clicks averaged per point")
    parser.add_argument("--pixel-noise", type=float, default=1.0, help="click noise (px)")
    parser.add_argument("--no-noise", action="store_true", help="ideal depth camera")
    parser.add_argument("--out", default=None, help="write the Kabsch calibration here")
    args = parser.parse_args(argv)

    model = load_model()
    camera = D435Camera(
        model, width=args.width, height=args.height, noise=not args.no_noise, rgb=False
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    truth = camera.camera_pose(data)
    clicks = ClickModel(clicks=args.clicks, pixel_noise_px=args.pixel_noise)
    fits = calibrate(model, np.random.default_rng(args.seed), camera, clicks=clicks)
    camera.close()
    objects = object_points(args.seed)
    print(
        f"calibration, seed {args.seed}, {args.width} x {args.height}, {args.clicks} clicks "
        f"of {args.pixel_noise} px, {'ideal' if args.no_noise else 'noisy'} depth"
    )
    print(
        f"{'method':<20}{'centroid mm':>12}{'objects mm':>12}{'max mm':>9}{'deg':>7}"
        f"{'residual mm':>13}"
    )
    for name, fit in fits.items():
        centroid = fit.errors(truth, fit.robot_points_m.mean(axis=0))
        at_objects = fit.errors(truth, objects)
        print(
            f"{name:<20}{centroid['mean_mm']:>12.2f}{at_objects['mean_mm']:>12.2f}"
            f"{at_objects['max_mm']:>9.2f}{centroid['rotation_deg']:>7.2f}"
            f"{fit.residual_rms_m() * 1e3:>13.2f}"
        )
    if args.out:
        fits["kabsch"].save(args.out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
