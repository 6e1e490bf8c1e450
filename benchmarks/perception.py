"""Perception benchmark: the thesis's camera -> point cloud -> grasp -> robot frame chain.

Over seeded ``JacoReach-v0`` scenes of 1-5 objects, a simulated RealSense D435 on
``scene_camera`` captures each scene; the chain segments it and proposes a grasp per
object with the faithful method of Zapata-Impata et al. (2019) and the refined one,
in three conditions: an ideal camera with the true calibration, the noisy camera with
the true calibration, and the whole chain (noisy camera, the noisy four-point click
calibration). Separately, seeded runs of the calibration measure its error for the
Kabsch fit and the thesis's frame construction. In closed loop, the NMPC reaches the
perceived goal of ``JacoReach-v0`` with ``goal_source="camera"`` (its line of sight
from the calibrated camera), judged against the true grasp, each episode paired with
the same NMPC on the ground-truth goal of the same seed. Writes into ``--out``:
``summary.json``, ``report.md``, ``scenes.csv``, ``closed_loop.csv`` and the thesis's
figures 4-1 and 4-2.

    python -m benchmarks.perception --quick --out /tmp/perception   # about a minute
    taskset -c 1 python -m benchmarks.perception                    # the full run

Tuning used scene seeds 1000-1039 and calibration seeds 1000-1029, the closed loop was
tried on seeds 1000-1009, never the benchmark's defaults (seeds from 0).
"""

from __future__ import annotations

import os
import sys

# One core: the timings are single-threaded. Headless: MuJoCo reads MUJOCO_GL on import.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import csv
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
from tqdm import tqdm

import jaco_env
from benchmarks._args import parse_args
from benchmarks._machine import machine_line
from benchmarks.perception_figures import figure_calibration, figure_grasp
from benchmarks.perception_loop import run_closed_loop, summarise_closed_loop
from benchmarks.perception_report import report_markdown, summarise
from jaco_env.perception import (
    METHODS,
    CameraCalibration,
    D435Camera,
    calibrate,
    collect_points,
    grasp_errors,
    perceive_grasps,
)
from jaco_env.robot import load_model

#: Conditions of the scene runs: (depth noise, calibration).
CONDITIONS = {
    "ideal": (False, "truth"),
    "noisy_depth": (True, "truth"),
    "full_chain": (True, "kabsch"),
}


@dataclass(frozen=True)
class Args:
    """Command-line arguments of the perception benchmark."""

    out: str = "results/perception"
    """Output directory."""
    seed: int = 0
    """First seed: scene i uses seed + i, calibration run j uses seed + j."""
    scenes: int = 100
    """Scenes; scene i holds 1 + i % 5 objects."""
    calibrations: int = 50
    """Seeded runs of the four-point calibration."""
    width: int = 640
    """Image width (px): 640 or 848."""
    height: int = 480
    """Image height (px)."""
    timing_repeats: int = 3
    """Times each frame goes through the chain for the timings (the median is kept)."""
    cpu: int = 1
    """Pin the process to this CPU core for the timings (-1: leave it as started)."""
    closed_loop_episodes: int = 50
    """Closed-loop episodes (seeds seed + i), each also run on the ground-truth goal."""
    closed_loop_calibrations: int = 10
    """The closed-loop episodes take the first this many Kabsch calibrations in turn."""
    closed_loop_steps: int = 300
    """Steps of a closed-loop episode (15 s at 20 Hz); it does not end on success."""
    quick: bool = False
    """Smoke test: 10 scenes, 5 calibrations, one timing repeat, 4 closed-loop episodes."""
    figures: bool = True
    """Draw the thesis's figures 4-1 and 4-2."""


def _scene_rng(seed: int, *stream: int) -> np.random.Generator:
    return np.random.default_rng([seed, *stream])


def run_calibrations(model, camera, args: Args, object_sets: list[np.ndarray]) -> list[dict]:
    """Seeded calibration runs; each scored at the points' centroid and at the objects
    of one benchmark scene."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    truth = camera.camera_pose(data)
    rows = []
    for j in tqdm(range(args.calibrations), desc="calibrations"):
        fits = calibrate(model, _scene_rng(args.seed + j, 1), camera)
        objects = object_sets[j % len(object_sets)]
        for method, fit in fits.items():
            centroid = fit.errors(truth, fit.robot_points_m.mean(axis=0))
            at_objects = fit.errors(truth, objects)
            rows.append(
                {
                    "trial": j,
                    "method": method,
                    "centroid_mm": centroid["mean_mm"],
                    "objects_mm": at_objects["mean_mm"],
                    "objects_max_mm": at_objects["max_mm"],
                    "rotation_deg": centroid["rotation_deg"],
                    "residual_mm": fit.residual_rms_m() * 1e3,
                    "calibration": fit,
                }
            )
    return rows


def _visible_pixels(frame, body_id: int, stride: int) -> int:
    return int(np.count_nonzero(frame.labels[::stride, ::stride] == body_id))


def run_scene(i: int, envs, camera, calibrations, args: Args, stride: int) -> list[dict]:
    """One scene through every condition and method; one row per placed object."""
    n_objects = 1 + i % 5
    env = envs[n_objects]
    env.reset(seed=args.seed + i)
    base = env.unwrapped
    ideal = camera.render_ideal(base.data)
    noisy = camera.add_noise(ideal, _scene_rng(args.seed + i, 2))
    truth_cal = CameraCalibration.from_optical_pose(ideal.camera_pose)
    rows = []
    for condition, (with_noise, cal_name) in CONDITIONS.items():
        frame = noisy if with_noise else ideal
        cal = truth_cal if cal_name == "truth" else calibrations[i % len(calibrations)]
        for method in METHODS:
            times = []
            for _ in range(args.timing_repeats):
                result = perceive_grasps(frame, cal, method, _scene_rng(args.seed + i, 3))
                times.append(result.timings_ms)
            timing = {k: float(np.median([t[k] for t in times])) for k in times[0]}
            found = result.by_name()
            extra = len(result.objects) - len(set(found) & set(base.objects))
            for name in base.objects:
                row = {
                    "scene": i,
                    "seed": args.seed + i,
                    "n_objects": n_objects,
                    "condition": condition,
                    "method": method,
                    "object": name,
                    "found": name in found,
                    "extra_clusters": extra,
                    **{f"ms_{k}": v for k, v in timing.items()},
                }
                if name in found:
                    obj = found[name]
                    pos, ori = grasp_errors(obj.goal, base.grasp_pose(name))
                    visible = _visible_pixels(frame, base.model.body(name).id, stride)
                    row.update(
                        position_mm=pos * 1e3,
                        orientation_deg=float(np.degrees(ori)),
                        purity=obj.purity,
                        coverage=obj.pixels.size / max(visible, 1),
                        shape=obj.shape or "",
                    )
                rows.append(row)
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=sorted({k for r in rows for k in r}))
        writer.writeheader()
        writer.writerows(rows)


def _pin(cpu: int) -> str:
    if cpu < 0 or not hasattr(os, "sched_setaffinity"):
        return "not pinned"
    os.sched_setaffinity(0, {cpu})
    return f"pinned to CPU {cpu}"


def _figure_scene(model, camera, args: Args, calibration: CameraCalibration, out: Path):
    """Figures 4-1 (calibration view and cloud) and 4-2 (one object's grasp)."""
    rng = _scene_rng(args.seed, 4)
    marker_cam, marker_robot = collect_points(model, camera, rng)
    data = mujoco.MjData(model)
    robot = jaco_env.robot.JacoRobot(model, data)
    robot.set_state(jaco_env.perception.CALIBRATION_QPOS[0], finger_qpos=robot.finger_low + 0.05)
    view = camera.add_noise(camera.render_ideal(data, show_marker=True), rng)
    figure_calibration(view, calibration, marker_cam, marker_robot, out / "fig4_1_calibration.png")
    env = gym.make("JacoReach-v0", n_objects=3)
    env.reset(seed=args.seed)
    frame = camera.add_noise(camera.render_ideal(env.unwrapped.data), rng)
    results = {m: perceive_grasps(frame, calibration, m, rng) for m in METHODS}
    name = env.unwrapped.objects[0]
    viewpoint = calibration.base_from_optical[:3, 3]
    figure_grasp(results, name, env.unwrapped.grasp_pose(name), viewpoint, out / "fig4_2_grasp.png")
    env.close()


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark; returns the summary."""
    args = parse_args(Args, argv)
    if args.quick:
        args = replace(args, scenes=10, calibrations=5, timing_repeats=1, closed_loop_episodes=4)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pinned = _pin(args.cpu)
    start = time.time()
    model = load_model()
    camera = D435Camera(model, width=args.width, height=args.height)
    stride = jaco_env.perception.SegmentationConfig().stride
    envs = {k: gym.make("JacoReach-v0", n_objects=k) for k in range(1, 6)}
    object_sets = []
    for i in range(args.scenes):
        env = envs[1 + i % 5]
        env.reset(seed=args.seed + i)
        object_sets.append(
            np.array([env.unwrapped.grasp_pose(n)[:3] for n in env.unwrapped.objects])
        )
    cal_rows = run_calibrations(model, camera, args, object_sets)
    kabsch_fits = [r["calibration"] for r in cal_rows if r["method"] == "kabsch"]
    rows = []
    for i in tqdm(range(args.scenes), desc="scenes"):
        rows.extend(run_scene(i, envs, camera, kabsch_fits, args, stride))
    for env in envs.values():
        env.close()
    loop_rows = run_closed_loop(
        kabsch_fits[: max(1, args.closed_loop_calibrations)],
        [args.seed + i for i in range(args.closed_loop_episodes)],
        args.closed_loop_steps,
    )
    summary = summarise(rows, cal_rows, summarise_closed_loop(loop_rows))
    summary["run"] = {
        "args": asdict(args),
        "machine": machine_line(),
        "timing": f"thread CPU time per frame, render excluded, single-threaded BLAS, {pinned}",
        "seconds": round(time.time() - start, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _write_csv(out / "scenes.csv", rows)
    _write_csv(out / "closed_loop.csv", loop_rows)
    if args.figures:
        _figure_scene(model, camera, args, kabsch_fits[0], out)
    camera.close()
    (out / "report.md").write_text(report_markdown(summary, args.figures))
    print((out / "report.md").read_text().split("\n## ")[1])
    print(
        f"wrote {out}/summary.json, report.md, scenes.csv, closed_loop.csv in "
        f"{summary['run']['seconds']} s"
    )
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
