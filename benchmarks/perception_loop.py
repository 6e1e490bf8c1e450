"""Closed loop of the perception benchmark: the NMPC reaching perceived goals.

``JacoReach-v0`` with ``goal_source="camera"`` (the simulated D435 and the refined
grasp through a Kabsch calibration) and the NMPC expert, its line of sight from the
calibrated camera (``NMPCExpert.set_camera_position(env.unwrapped.camera_position_m)``);
each episode is paired with the same NMPC on the ground-truth goal of the same seed,
and both are judged against ``info["true_goal_pose"]``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks.perception_report import value_stats
from jaco_env.perception import CameraCalibration, grasp_errors
from jaco_env.robot import STATE_LAYOUT
from policies.nmpc import NMPCConfig, NMPCExpert

#: A closed-loop episode succeeds when it ends this close to the true grasp point (m).
CLOSED_LOOP_RADIUS_M = 0.02
#: Largest difference (s) to the ground-truth run's time to that radius.
CLOSED_LOOP_TIME_S = 1.0


def reach(expert: NMPCExpert, env: gym.Env, seed: int) -> dict:
    """One NMPC reach of ``desired_goal`` over the whole episode, judged against
    ``info["true_goal_pose"]``: the final errors and the first time the EE is within
    ``CLOSED_LOOP_RADIUS_M`` of the true grasp point (s, None if never)."""
    expert.set_camera_position(env.unwrapped.camera_position_m)
    obs, info = env.reset(seed=seed)
    truth = info["true_goal_pose"]
    seen_m, _ = grasp_errors(obs["desired_goal"], truth)
    ee, start, reached_s = STATE_LAYOUT["ee_pos"], True, None
    while True:
        action, _ = expert.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        error_m = float(np.linalg.norm(obs["observation"][ee] - truth[:3]))
        if reached_s is None and error_m < CLOSED_LOOP_RADIUS_M:
            reached_s = info["time_s"]
        if terminated or truncated:
            break
    return {
        "final_mm": error_m * 1e3,
        "final_deg": float(np.degrees(info["orientation_error_rad"])),
        "is_success": bool(info["is_success"]),
        "reached_s": reached_s,
        "goal_seen_mm": seen_m * 1e3,
        "goal_found": bool(info["goal_found"]),
    }


def run_closed_loop(
    calibrations: list[CameraCalibration], seeds: list[int], steps: int = 300
) -> list[dict]:
    """Paired episodes, one per seed: the NMPC on the perceived goal (camera, seed i
    with calibration i % len(calibrations)) and on the true goal; ``steps`` per episode."""
    expert = NMPCExpert(NMPCConfig())
    limit = {"max_episode_steps": steps}
    truth_env = gym.make("JacoReach-v0", **limit)
    true_camera = truth_env.unwrapped.camera_position_m
    rows = []
    bar = tqdm(total=len(seeds), desc="closed loop")
    for c in range(len(calibrations)):
        env = gym.make("JacoReach-v0", goal_source="camera", calibration=calibrations[c], **limit)
        camera_mm = float(np.linalg.norm(env.unwrapped.camera_position_m - true_camera)) * 1e3
        for i in range(c, len(seeds), len(calibrations)):
            row = {"episode": i, "seed": seeds[i], "calibration": c, "camera_mm": camera_mm}
            for source, run_env in (("truth", truth_env), ("camera", env)):
                row.update(
                    {f"{source}_{k}": v for k, v in reach(expert, run_env, seeds[i]).items()}
                )
            rows.append(row)
            bar.update()
        env.close()
    truth_env.close()
    bar.close()
    return sorted(rows, key=lambda r: r["episode"])


def summarise_closed_loop(rows: list[dict]) -> dict:
    """Summary of the paired closed-loop episodes (:func:`run_closed_loop`):
    success = ending within ``CLOSED_LOOP_RADIUS_M`` of the true grasp; ``dt_s`` = the
    camera run's time to that radius minus the ground-truth run's (both reached)."""
    radius_mm = CLOSED_LOOP_RADIUS_M * 1e3
    dt = [
        r["camera_reached_s"] - r["truth_reached_s"]
        for r in rows
        if r["camera_reached_s"] is not None and r["truth_reached_s"] is not None
    ]
    within = [
        r["camera_reached_s"] is not None
        and r["truth_reached_s"] is not None
        and abs(r["camera_reached_s"] - r["truth_reached_s"]) <= CLOSED_LOOP_TIME_S
        for r in rows
    ]
    out = {"episodes": len(rows), "calibrations": len({r["calibration"] for r in rows})}
    for src in ("camera", "truth"):
        out[src] = {
            "success": float(np.mean([r[f"{src}_final_mm"] < radius_mm for r in rows])),
            "env_is_success": float(np.mean([r[f"{src}_is_success"] for r in rows])),
            "final_mm": value_stats(r[f"{src}_final_mm"] for r in rows),
            "final_deg": value_stats(r[f"{src}_final_deg"] for r in rows),
            "reached_s": value_stats(r[f"{src}_reached_s"] for r in rows),
        }
    out["goal_seen_mm"] = value_stats(r["camera_goal_seen_mm"] for r in rows)
    out["goal_found"] = float(np.mean([r["camera_goal_found"] for r in rows]))
    out["camera_position_mm"] = value_stats(r["camera_mm"] for r in rows)
    out["dt_s"] = value_stats(dt)
    out["abs_dt_s"] = value_stats(abs(d) for d in dt)
    out["within_time"] = float(np.mean(within))
    return out


__all__ = [
    "CLOSED_LOOP_RADIUS_M",
    "CLOSED_LOOP_TIME_S",
    "reach",
    "run_closed_loop",
    "summarise_closed_loop",
]
