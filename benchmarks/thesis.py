"""Reproduce the thesis's chapter 5 side by side: its two experiments in its
configuration (``NMPCConfig.thesis()``), every figure it reports beside ours.

Experiment 5.1: the arm at the Kinova home pose (no noise), one bottle in front of it
and in the camera's view, the NMPC reaches the bottle's grasp autonomously with the
thesis ``autonomous`` weights; one-respect variants of it show what decides the time
to 1 cm. Experiment 5.2: a scripted user drives the thesis teleoperation scheme
(``policies.assist.sides.ThesisTeleopPolicy``) in mode 1, pushing at the table first (the
ground constraint's "notch"). Then the latency from a command step to 90 % of the new
EE velocity at several control rates, and the feedback-step time on one core.

    python -m benchmarks.thesis                    # -> results/thesis/
    python -m benchmarks.thesis --out /tmp/th --no-figures

Writes ``thesis_table.md`` and ``thesis_table.json`` (one table: thesis, ours,
deviation, reason; the JSON also holds every run's figures) and the figures
``fig5_*.png`` and ``latency.png``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from benchmarks import plots
from benchmarks._args import parse_args
from benchmarks._machine import cpu_model, machine_info, machine_line
from benchmarks.thesis_latency import command_step_latency
from benchmarks.thesis_scenario import (
    SETTLED_RADPS,
    Scene,
    ThesisUser,
    autonomous_reach,
    reach_figures,
    teleoperated_reach,
)
from benchmarks.thesis_table import finite_or_none, reach_verdict, table_markdown, table_rows
from jaco_env.kinematics import quat_angle
from policies.nmpc import NMPCConfig
from policies.nmpc.config import DEFAULT_APPROACH


@dataclass(frozen=True)
class Args:
    """Command-line arguments of the thesis reproduction."""

    out: str = "results/thesis"
    """Output directory: the table (thesis_table.md), the numbers (thesis_table.json) and,
    with --figures, the figures."""
    duration_s: float = 30.0
    """Length of each reach (s)."""
    tolerance_m: float = 0.01
    """Position error that counts as reached (m): the thesis's 1 cm."""
    target_s: float = 12.0
    """Time by which the thesis preset should reach the tolerance and stay (s)."""
    rates_hz: tuple[float, ...] = (10.0, 20.0, 50.0, 100.0)
    """Control rates of the latency measurement (Hz)."""
    latency_speed_mps: float = 0.1
    """Commanded linear speed after the latency steps (m/s)."""
    cpu: int = 1
    """Core to pin the process to for the timings (as taskset -c 1); -1: no pinning."""
    figures: bool = True
    """Write the figures."""


#: One-respect variants of the autonomous reach: name -> (the respect, config
#: overrides on top of ``NMPCConfig.thesis()``, scene, what the variant tests).
VARIANTS = {
    "funnel": (
        "the default pre-grasp funnel (0.12 m back along the approach axis)",
        {"approach": DEFAULT_APPROACH},
        Scene(),
        "the funnel's target slides in only as the lateral error shrinks, which the "
        "weak thesis weights do slowly",
    ),
    "horizon_2s": (
        "horizon N = 20 (2 s) instead of N = 10 (1 s)",
        {"horizon": 20},
        Scene(),
        "a longer horizon weighs more future position error against the same velocity "
        "cost: a larger gain with the same weights",
    ),
    "no_joint_friction": (
        "scene: the arm joints without the MJCF's Coulomb friction",
        {},
        Scene(joint_friction=False),
        "the velocity servos (proportional, kv = 500) cannot overcome the joints' "
        "friction for the small commands of the final approach",
    ),
    "bottle_not_obstacle": (
        "scene: the bottle does not collide",
        {},
        Scene(bottle_collides=False),
        "tests whether contact with the bottle stops the hand",
    ),
    "occlusion_to_reference": (
        "line of sight to the tracking reference, not the bottle",
        {"occlusion_target": "reference"},
        Scene(),
        "tests whether the occlusion constraint shapes the reach",
    ),
    "control_20hz": (
        "20 Hz control (shooting interval 0.1 s kept)",
        {"control_dt_s": 0.05},
        Scene(),
        "tests the thesis's hope (sec. 5.3) that a higher rate speeds up the final approach",
    ),
}


def _pin(cpu: int) -> str:
    """Pin the process to ``cpu`` (as ``taskset -c``); returns what was done."""
    if cpu < 0 or not hasattr(os, "sched_setaffinity"):
        return "not pinned"
    if cpu not in os.sched_getaffinity(0):
        return f"not pinned (core {cpu} unavailable)"
    os.sched_setaffinity(0, {cpu})
    return f"pinned to core {cpu}"


def _orientation_time_constant(run) -> float:
    """Time constant (s) of the orientation error's decay over the second half of a
    run, from its two ends (NaN if it does not decay)."""
    tr, goal = run.trace, run.goal
    n = len(tr.ee_quat)
    a, b = n // 2, n - 1
    ea, eb = (float(quat_angle(goal[3:7], tr.ee_quat[i])) for i in (a, b))
    if not (eb > 0 and ea > eb):
        return math.nan
    return (b - a) * tr.dt_s / math.log(ea / eb)


def run_all(args: Args) -> tuple[dict, dict]:
    """Every experiment. Returns ``(results, runs)``: the numbers (JSON-ready but for
    NaN) and the runs of the two thesis experiments (for the figures)."""
    cfg = NMPCConfig.thesis()
    reach = autonomous_reach(cfg, args.duration_s)
    user = ThesisUser()
    teleop = teleoperated_reach(cfg, args.duration_s, user=user)
    tr = teleop.trace
    ori = np.degrees(quat_angle(teleop.goal[3:7], tr.ee_quat))
    turned = ori[:-1] - ori[1:]  # per step, > 0: toward the grasp
    t = np.arange(tr.steps) * tr.dt_s
    push = t < user.push_s
    saturated = np.any(np.abs(tr.action[:, :6]) >= 0.999 * teleop.joint_vel_high[None], axis=1)
    results = {
        "config": {k: repr(v) for k, v in asdict(cfg).items()},
        "target": {"tolerance_m": args.tolerance_m, "time_s": args.target_s},
        "settled_radps": SETTLED_RADPS,
        "joint_bounds": np.round(reach.joint_vel_high, 3).tolist(),
        "qp_solver": "riccati" if cfg.qp_solver in ("auto", "riccati") else cfg.qp_solver,
        "cpu": cpu_model(),
        "reach": {
            "figures": reach_figures(reach, args.tolerance_m),
            "start_orientation_deg": math.degrees(
                float(quat_angle(reach.goal[3:7], reach.trace.ee_quat[0]))
            ),
            "orientation_time_constant_s": _orientation_time_constant(reach),
            "goal": reach.goal.tolist(),
        },
        "teleop": {
            "figures": reach_figures(teleop, args.tolerance_m),
            "mode2_s": float(np.count_nonzero(tr.user_mode == 2) * tr.dt_s),
            "push_turn_deg": float(turned[push].sum()),
            "mode1_turn_deg": float(turned[~push & (tr.user_mode == 1)].sum()),
            "orientation_after_push_deg": float(ori[np.count_nonzero(push)]),
            "push_speed_mps": user.speed_mps,
            "push_saturated_share": float(np.mean(saturated[push])),
        },
        "variants": {},
        "latency": [],
    }
    for name, (respect, overrides, scene, why) in VARIANTS.items():
        run = autonomous_reach(NMPCConfig.thesis(**overrides), args.duration_s, scene)
        results["variants"][name] = {
            "respect": respect,
            "why": why,
            "figures": reach_figures(run, args.tolerance_m),
        }
    for hz in args.rates_hz:
        lat = command_step_latency(
            NMPCConfig.thesis(control_dt_s=1.0 / hz), speed_mps=args.latency_speed_mps
        )
        results["latency"].append(lat)
    return results, {"autonomous": reach, "teleop": teleop}


def write_figures(out: Path, runs: dict, results: dict) -> list[Path]:
    """Figures 5-1 to 5-8 of the two runs and the latency against the control rate."""
    auto, tele = runs["autonomous"].trace, runs["teleop"].trace
    h_min = runs["teleop"].config.ee_height_min_m
    jobs = [
        (plots.fig_trajectory, "fig5_1_trajectory.png", auto, "Fig 5-1 autonomous reaching"),
        (plots.fig_ee_error, "fig5_2_ee_error.png", auto, "Fig 5-2 EE error, autonomous"),
        (plots.fig_joints, "fig5_3_joints.png", auto, "Fig 5-3 joints, autonomous"),
        (plots.fig_ee_velocity, "fig5_4_ee_velocity.png", auto, "Fig 5-4 EE velocity"),
        (plots.fig_trajectory, "fig5_5a_trajectory_teleop.png", tele, "Fig 5-5a teleoperation"),
        (plots.fig_ee_velocity, "fig5_6_ee_velocity_teleop.png", tele, "Fig 5-6 reference vs EE"),
        (plots.fig_joints, "fig5_7_joints_teleop.png", tele, "Fig 5-7 joints, teleoperation"),
    ]
    written = []
    for fn, name, trace, title in jobs:
        fn(trace, out / name, title)
        written.append(out / name)
    plots.fig_ee_height(tele, out / "fig5_5b_height_teleop.png", "Fig 5-5b EE height", h_min)
    plots.fig_step_time({"autonomous": auto, "teleop": tele}, out / "fig5_8_step_time.png")
    lat = results["latency"]
    plots.fig_latency(
        [r["control_hz"] for r in lat],
        [r["mean_s"] for r in lat],
        [r["max_s"] for r in lat],
        out / "latency.png",
        band_s=(0.2, 0.25),
    )
    return [
        *written,
        *(out / n for n in ("fig5_5b_height_teleop.png", "fig5_8_step_time.png", "latency.png")),
    ]


def _clean(x):
    """``x`` with NaN and infinities as None (strict JSON)."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return finite_or_none(x)


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(Args, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pinned = _pin(args.cpu)
    t0 = time.perf_counter()
    results, runs = run_all(args)
    rows = table_rows(results)
    results["verdict"] = reach_verdict(results)
    wall_s = time.perf_counter() - t0
    command = "python -m benchmarks.thesis " + " ".join(argv if argv is not None else sys.argv[1:])
    header = (
        "# The thesis's chapter 5, side by side\n\n"
        f"Command: `{command.strip()}`  \nMachine: {machine_line()} ({pinned})  \n"
        f"Wall time {wall_s:.0f} s. Thesis values are constants with their source; every "
        "other number comes from this run.\n\n"
    )
    md = header + table_markdown(rows)
    print(md)
    (out / "thesis_table.md").write_text(md)
    payload = {
        "command": command.strip(),
        "machine": machine_info(),
        "pinned": pinned,
        "wall_s": wall_s,
        "rows": rows,
        "results": results,
    }
    (out / "thesis_table.json").write_text(json.dumps(_clean(payload), indent=2) + "\n")
    if args.figures:
        for path in write_figures(out, runs, results):
            print(f"wrote {path}")
    print(f"wrote {out / 'thesis_table.md'} and {out / 'thesis_table.json'}")
    return payload


if __name__ == "__main__":
    main()
