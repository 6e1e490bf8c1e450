"""NMPC expert timing and closed-loop reaching figures.

Times the RTI step (preparation, feedback, total as called from Python) for
N in {10, 20, 40}, both model variants, constraints on and off and both QP back ends
(``riccati``, the default, and ``condensed``), times it with the objects of
``JacoReach-v0`` as obstacles, then runs the autonomous reaching experiment in
``JacoReach-v0`` (thesis and tuned weights) and the position-mode pushes (latency and
orientation hold; thesis and tuned weights). Pin it to one core for timings
(``taskset -c 0``); the load average is printed with the table.

    python -m benchmarks.nmpc_timing            # full run
    python -m benchmarks.nmpc_timing --quick    # N = 10 only, 10 reaching seeds
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks._machine import machine_info, machine_line
from jaco_env.robot import STATE_LAYOUT
from policies.nmpc import NMPCConfig, NMPCExpert

METHOD = (
    "Gauss-Newton RTI, multiple shooting, RK4; small CasADi-generated stage functions "
    "(dynamics + sensitivities, GN blocks, constraints) compiled with hand-written C "
    "(gcc -O2 -march=native, O3 for the loops, disk cache; ctypes calls); EE speed rows "
    "on stage 0 only (speed_rows_stages=1). QP back ends: 'riccati' (default; sparse "
    "multiple-shooting QP, Riccati recursion with the fixed joint-velocity bounds "
    "eliminated, damped primal-dual active set with a primal active-set fallback, soft "
    "rows by augmented-Lagrangian/L1 pieces, active sets warm-started between calls; "
    "policies/nmpc/riccati.py) and 'condensed' (C condensing, policies/nmpc/condensed.py, + "
    "hot-started dense qpOASES with full LI tests, fresh instance after reset or a "
    "failed hot start; 'constraints off' keeps one inactive dummy row so qpOASES can "
    "hot-start)"
)
QP_SOLVERS = ("riccati", "condensed")
HOME = np.array([4.8046852, 2.92482, 1.002, 4.2031852, 1.4458, 1.3233])


@dataclass
class Args:
    """Command-line arguments."""

    quick: bool = False
    """Only N = 10 and 10 reaching seeds."""
    steps: int = 2000
    """Timed RTI steps per configuration."""
    seeds: int = 50
    """Reaching episodes per weight preset."""
    out: str = "nmpc_timing.json"
    """JSON output path."""


def _stats(x_s: list[float]) -> dict[str, float]:
    a = np.asarray(x_s) * 1e3
    return {
        "median_ms": float(np.median(a)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }


def time_config(
    model: str, horizon: int, constraints: bool, steps: int, qp_solver: str = "riccati"
) -> dict:
    """Closed-loop-like timing: the joints follow the commands (kinematic update)."""
    cfg = NMPCConfig(
        model=model,
        horizon=horizon,
        qp_solver=qp_solver,
        default_mode="autonomous_fast",
        joint_position_bounds=constraints,
        ee_speed_bound=constraints,
        ee_angular_speed_bound=constraints,
        ground_bound=constraints,
        occlusion_bound=constraints,
    )
    t0 = time.perf_counter()
    expert = NMPCExpert(cfg)
    construct_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    prep, fb, total, iters, not_converged = [], [], [], [], 0
    q = HOME.copy()
    target = np.array([0.25, -0.5, 0.15, 0.0, 1.0, 0.0, 0.0])
    for k in range(steps):
        if k % 200 == 0:  # new target every 10 s, as in a sequence of reaches
            q = HOME.copy()
            target[0:3] = rng.uniform([-0.2, -0.6, 0.08], [0.35, -0.35, 0.35])
            expert.reset()
        t = time.perf_counter()
        u = expert.solve(q, target)
        dt = time.perf_counter() - t
        q = q + 0.05 * u
        if k % 200 == 0:
            continue  # cold starts (3 iterations) are not RTI steps
        rec = expert.last_record
        prep.append(rec.preparation_s)
        fb.append(rec.feedback_s)
        total.append(dt)
        if expert.backend.name == "riccati":  # active-set passes (cheap to read)
            iters.append(expert.backend.iterations())
            not_converged += rec.qp_status != 0
    return {
        "model": model,
        "N": horizon,
        "constraints": constraints,
        "qp_solver": expert.qp_solver,
        "qp_passes": (
            {
                "mean": float(np.mean(iters)),
                "p99": float(np.percentile(iters, 99)),
                "max": int(max(iters)),
                "pass_limit_steps": not_converged,
            }
            if iters
            else None
        ),
        "nz": expert.nz,
        "rows": expert.nr,
        "compiled": expert.build_info["compiled"],
        "construct_s": construct_s,
        "first_build_s": expert.build_info["build_s"],
        "preparation": _stats(prep),
        "feedback": _stats(fb),
        "total": _stats(total),
    }


def time_scene(seeds: range = range(8), qp_solver: str = "riccati") -> dict:
    """The expert's step with the objects in: ``solve`` as ``predict`` calls it in
    closed-loop ``JacoReach-v0`` episodes (the observation's objects as obstacles,
    the goal object admitted through the grasp funnel; default settings, N = 10),
    cold starts left out as in :func:`time_config`."""
    import gymnasium as gym

    import jaco_env  # noqa: F401 - registers the environments

    expert = NMPCExpert(NMPCConfig(qp_solver=qp_solver))
    env = gym.make("JacoReach-v0")
    prep, fb, total, obstacles = [], [], [], []
    solve = expert.solve

    def timed(*args, **kwargs):
        t = time.perf_counter()
        u = solve(*args, **kwargs)
        total.append(time.perf_counter() - t)
        rec = expert.last_record
        prep.append(rec.preparation_s)
        fb.append(rec.feedback_s)
        obstacles.append(int((expert.obstacles[:, 4] > 0.0).sum()))
        return u

    expert.solve = timed
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        expert.reset()
        start, done = len(total), False
        while not done:
            action, _ = expert.predict(obs)
            obs, _, term, trunc, _ = env.step(action)
            done = term or trunc
        del prep[start], fb[start], total[start], obstacles[start]  # the cold start
    env.close()
    return {
        "env_id": "JacoReach-v0",
        "seeds": [seeds.start, seeds.stop - 1],
        "qp_solver": expert.qp_solver,
        "steps": len(total),
        "obstacles_mean": float(np.mean(obstacles)),
        "preparation": _stats(prep),
        "feedback": _stats(fb),
        "total": _stats(total),
    }


def reach(
    mode: str, model: str, seeds: int, limit_s: float = 15.0, qp_solver: str = "riccati"
) -> dict:
    """Autonomous reaching from (noisy) home to seeded grasp poses in JacoReach-v0."""
    import gymnasium as gym

    import jaco_env  # noqa: F401 - registers the environments

    expert = NMPCExpert(NMPCConfig(model=model, default_mode=mode, qp_solver=qp_solver))
    env = gym.make("JacoReach-v0")
    times, violations = [], 0
    for seed in range(seeds):
        obs, _ = env.reset(seed=seed)
        expert.reset()
        hit = None
        for _ in range(int(limit_s / env.unwrapped.control_dt)):
            action, _ = expert.predict(obs)
            obs, _, _, _, info = env.step(action)
            ang_speed = float(np.linalg.norm(obs["observation"][STATE_LAYOUT["ee_twist"]][3:6]))
            violations += int(
                info["violation_ground"]
                or info["violation_joint_limits"]
                or info["ee_speed_mps"] > 1.02 * expert.config.ee_speed_max_mps
                or ang_speed > 1.02 * expert.config.ee_angular_speed_max_radps
            )
            if info["is_success"]:
                hit = info["time_s"]
                break
        times.append(np.inf if hit is None else hit)
    t = np.asarray(times)
    return {
        "mode": mode,
        "model": model,
        "qp_solver": qp_solver,
        "seeds": seeds,
        "success": int(np.isfinite(t).sum()),
        "median_time_s": float(np.median(t)),
        "max_time_s": float(t.max()),
        "violation_steps": violations,
    }


#: Start poses of the position-mode pushes (home and two well-conditioned poses).
PUSH_POSES = {
    "home": HOME,
    "p2": np.array([4.905, 3.41, 1.208, 3.901, 1.544, 1.715]),
    "p3": np.array([4.356, 3.333, 1.079, 3.747, 1.722, 1.145]),
}


def position_pushes(mode: str, speed: float = 0.08, steps: int = 20) -> dict:
    """Joystick mode 1 pushes (``predict`` on ``user_command``, latched pose) along
    +-x, +-y, +-z of the base from each ``PUSH_POSES`` entry, on MuJoCo at 20 Hz:
    latency to 90 % of the speed and the largest orientation change in 1 s."""
    import mujoco

    from jaco_env import kinematics as kin
    from jaco_env.robot import JacoRobot, load_model
    from jaco_env.users.joystick import COMMAND_DIM, COMMAND_LAYOUT

    expert = NMPCExpert(NMPCConfig(joystick_modes=(mode, "orientation", "fingers")))
    model = load_model()
    data = mujoco.MjData(model)
    robot = JacoRobot(model, data)
    cases = []
    for pose, q0 in PUSH_POSES.items():
        for axis in range(3):
            for sign in (1.0, -1.0):
                lin = np.zeros(3)
                lin[axis] = sign * speed
                cmd = np.zeros(COMMAND_DIM)
                cmd[COMMAND_LAYOUT["twist"]] = [*lin, 0.0, 0.0, 0.0]
                cmd[COMMAND_LAYOUT["mode_one_hot"].start] = 1.0
                robot.set_state(q0)
                expert.reset()
                quat0 = robot.ee_quat
                along, ang = [], []
                for _ in range(steps):
                    obs = {"observation": robot.state_vector(), "user_command": cmd}
                    action, _ = expert.predict(obs)
                    robot.command(action[:6])
                    mujoco.mj_step(model, data, nstep=10)
                    along.append(float(robot.ee_twist[:3] @ lin) / speed)
                    ang.append(kin.quat_angle(quat0, robot.ee_quat))
                a = np.asarray(along) / speed  # (v . lin) / speed^2: fraction of the push
                hit = np.flatnonzero(a >= 0.9)
                cases.append(
                    {
                        "case": f"{pose} {'+' if sign > 0 else '-'}{'xyz'[axis]}",
                        "latency_s": float((hit[0] + 1) * 0.05) if hit.size else float("inf"),
                        "speed_end_frac": float(a[-5:].mean()),
                        "orientation_max_deg": float(np.degrees(max(ang))),
                    }
                )
    lat = np.array([c["latency_s"] for c in cases])
    ang = np.array([c["orientation_max_deg"] for c in cases])
    worst = max(cases, key=lambda c: c["orientation_max_deg"])
    return {
        "mode": mode,
        "speed_mps": speed,
        "push_s": steps * 0.05,
        "latency_max_s": float(lat.max()),
        "latency_median_s": float(np.median(lat)),
        "orientation_max_deg": float(ang.max()),
        "worst_case": worst["case"],
        "cases_within_150ms_2deg": int(np.sum((lat <= 0.15 + 1e-9) & (ang < 2.0))),
        "cases": cases,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only N = 10, 10 reaching seeds")
    parser.add_argument("--steps", type=int, default=Args.steps, help="timed steps per config")
    parser.add_argument("--seeds", type=int, default=Args.seeds, help="reaching seeds")
    parser.add_argument("--out", default=Args.out, help="JSON output path")
    ns = parser.parse_args(argv)
    horizons = (10,) if ns.quick else (10, 20, 40)
    seeds = min(ns.seeds, 10) if ns.quick else ns.seeds
    print(f"method: {METHOD}")
    print(f"machine: {machine_line()}")
    load0 = os.getloadavg()
    print(f"load average at start: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    rows = []
    header = (
        f"{'solver':<10}{'model':<10}{'N':>4} {'cons':<5}{'prep med/p99/max ms':>22}"
        f"{'feedback med/p99/max':>24}{'total med/p99/max':>22}"
    )
    print(header)

    def f(s):
        return f"{s['median_ms']:.3f}/{s['p99_ms']:.3f}/{s['max_ms']:.3f}"

    for solver in QP_SOLVERS:
        for model in ("jacobian", "kinematic"):
            for horizon in horizons:
                for cons in (True, False):
                    r = time_config(model, horizon, cons, ns.steps, solver)
                    rows.append(r)
                    passes = r["qp_passes"]
                    extra = (
                        f"   passes mean {passes['mean']:.2f} p99 {passes['p99']:.0f} "
                        f"max {passes['max']}, pass limit {passes['pass_limit_steps']}"
                        if passes
                        else ""
                    )
                    print(
                        f"{solver:<10}{model:<10}{horizon:>4} {'on' if cons else 'off':<5}"
                        f"{f(r['preparation']):>22}{f(r['feedback']):>24}{f(r['total']):>22}"
                        f"   (build {r['first_build_s']:.1f} s, construct "
                        f"{r['construct_s']:.2f} s){extra}"
                    )
    for solver in QP_SOLVERS:
        for model in ("jacobian", "kinematic"):
            for cons in (True, False):
                med = {
                    r["N"]: r["total"]["median_ms"]
                    for r in rows
                    if r["model"] == model and r["constraints"] == cons and r["qp_solver"] == solver
                }
                if 10 in med and 20 in med:
                    ratios = f"N=20 / N=10 = {med[20] / med[10]:.2f} (goal <= 2)"
                    if 40 in med:
                        ratios += f", N=40 / N=10 = {med[40] / med[10]:.2f}"
                    print(
                        f"{solver:<10}{model:<10} constraints {'on' if cons else 'off':<3}: "
                        f"total median {ratios}"
                    )
    scene = time_scene(range(4) if ns.quick else range(8))
    print(
        f"\nwith the objects in (JacoReach-v0 seeds {scene['seeds'][0]}-{scene['seeds'][1]}, "
        f"{scene['steps']} steps, {scene['obstacles_mean']:.1f} obstacles on average): "
        f"riccati jacobian N=10 prep {f(scene['preparation'])} feedback "
        f"{f(scene['feedback'])} total {f(scene['total'])} ms (goal: median < 0.3 ms)"
    )
    reaching = []
    print(f"\nreaching in JacoReach-v0, {seeds} seeds, 15 s limit")
    for model, mode, solver in (
        ("jacobian", "autonomous", "riccati"),
        ("jacobian", "autonomous_fast", "riccati"),
        ("kinematic", "autonomous_fast", "riccati"),
        ("jacobian", "autonomous_fast", "condensed"),
    ):
        r = reach(mode, model, seeds, qp_solver=solver)
        reaching.append(r)
        print(
            f"{solver:<10}{model:<10} {mode:<16} success {r['success']}/{r['seeds']}  "
            f"median {r['median_time_s']:.2f} s  max {r['max_time_s']:.2f} s  "
            f"violation steps {r['violation_steps']}"
        )
    pushes = []
    print("\nposition mode, 0.08 m/s pushes along +-x/y/z for 1 s from 3 poses (18 cases)")
    for mode in ("position", "position_fast"):
        r = position_pushes(mode)
        pushes.append(r)
        print(
            f"{mode:<16} latency to 90 %: median {r['latency_median_s'] * 1e3:.0f} ms, "
            f"max {r['latency_max_s'] * 1e3:.0f} ms (goal <= 150)  orientation max "
            f"{r['orientation_max_deg']:.2f} deg ({r['worst_case']}; goal < 2)  "
            f"cases meeting both {r['cases_within_150ms_2deg']}/{len(r['cases'])}"
        )
    load1 = os.getloadavg()
    print(f"load average at end: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    result = {
        "method": METHOD,
        "machine": machine_info(),
        "load_average": {"start": list(load0), "end": list(load1)},
        "timing": rows,
        "with_objects": scene,
        "reaching": reaching,
        "position_pushes": pushes,
    }
    Path(ns.out).write_text(json.dumps(result, indent=2))
    print(f"wrote {ns.out}")
    return result


if __name__ == "__main__":
    main()
