"""The grip-hold benchmark: does what the pick-up expert lifted stay in the hand while
the arm holds still, and through a carry?

Method: for each object kind and seed, ``JacoPickUp-v0`` with the goal forced to that
kind (``reset(options={"goal_object": kind})``; ``--n-objects`` on the table, 1 by
default so that the carry has nothing to hit; a time limit past the whole run) and
:class:`policies.grasping.PickUpExpert` until the env's ``is_success`` (lifted 0.10 m
and held 1 s: *the lift*; none within ``--lift-timeout-s``: not lifted). Then, without
the expert:

1. **hold**: the six joint velocities 0 (the arm still) and the finger command of the
   expert's hold phase (``--grip expert``: closing at its ``finger_velocity_radps``) or
   none (``--grip idle``: the worm-gear hand keeps the grip, as when a joystick user
   leaves mode 3), for ``--hold-s`` of simulated time;
2. **carry**: the EE moved ``--carry-m`` sideways (horizontal, across the approach
   direction, i.e. along the hand's squeeze) and back at ``--carry-speed`` m/s
   (trapezoidal speed profile with ``--carry-accel`` m/s^2), orientation held
   (resolved rate on MuJoCo's site Jacobian), then ``--settle-s`` still, with the same
   finger command. The side is one whose far pose the IK reaches, the one with more
   room from the other objects where there are some (their touches are counted).

*Held*: the env's ``is_grasped`` (the thumb and another finger touch the object) at
every step of the hold; the first step without it is the fall. *Slip*: the
displacement (mm) of the object's body origin in the EE frame from the start of the
hold to its end (to the fall for a dropped object); its *rate* is that over the time
held (mm/s); the *approach* component is signed, + out of the hand. *Fell in carry*:
``is_grasped`` lost during the carry or the settle after it; *carry slip*: the
displacement in the EE frame over the carry and the settle.

    python -m benchmarks.grip_hold [--episodes 20] [--seed 5000] [--hold-s 60] [--out DIR]

Outputs: ``summary.json`` (method, configuration, machine, per-kind figures and one row
per episode) and ``report.md`` in ``--out`` (``benchmarks.grip_report``); the table is
printed.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import jaco_env  # noqa: F401  (registers the environments)
from benchmarks import _args
from benchmarks._backends import cli_backend
from benchmarks._machine import machine_info, machine_line
from benchmarks.grip_report import (
    all_kept,
    method_line,
    report_markdown,
    summarise_kind,
    table_rows,
)
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.kinematics import damped_least_squares, rotation_error
from policies.assist.grasping import PickUpExpert

ENV_ID = "JacoPickUp-v0"


@dataclass(frozen=True)
class GripConfig:
    """What one grip-hold episode does after the lift."""

    hold_s: float = 60.0
    """Simulated time the arm holds still after the lift (s)."""
    grip: Literal["expert", "idle"] = "expert"
    """Finger command of the hold and the carry: the expert's closing one, or none."""
    carry_m: float = 0.3
    """Sideways distance of the carry, out and back (m); 0: no carry."""
    carry_speed_mps: float = 0.2
    """EE cruise speed of the carry (m/s)."""
    carry_accel_mps2: float = 0.5
    """EE acceleration of the carry's speed profile (m/s^2)."""
    settle_s: float = 2.0
    """Still time after the carry (s)."""
    lift_timeout_s: float = 30.0
    """Time the expert has to lift the object (s)."""
    n_objects: int = 1
    """Objects on the table (1-5), the goal among them."""


@dataclass(frozen=True)
class Args:
    """Command-line arguments of the grip-hold benchmark."""

    episodes: int = 20
    """Episodes per object kind (seeds ``seed`` .. ``seed + episodes - 1``)."""
    seed: int = 5000
    """First seed (the physics was tuned on seeds 0-19)."""
    hold_s: float = 60.0
    """Simulated time the arm holds still after the lift (s)."""
    grip: Literal["expert", "idle"] = "expert"
    """Finger command while holding: the expert's closing one, or none (the hand's)."""
    carry_m: float = 0.3
    """Sideways carry distance, out and back (m); 0 skips the carry."""
    carry_speed: float = 0.2
    """EE cruise speed of the carry (m/s)."""
    carry_accel: float = 0.5
    """EE acceleration of the carry (m/s^2)."""
    settle_s: float = 2.0
    """Still time after the carry (s)."""
    lift_timeout_s: float = 30.0
    """Time the expert has to lift the object (s)."""
    n_objects: int = 1
    """Objects on the table (1-5), the goal among them; with more, the carry takes the
    side with more room and touches of the others are counted."""
    kinds: tuple[str, ...] = ()
    """Object kinds (default: all of ``OBJECT_NAMES``)."""
    workers: int = 1
    """Worker processes (0: one per CPU)."""
    out: str = "results/grip_hold"
    """Output directory."""

    def config(self) -> GripConfig:
        return GripConfig(
            hold_s=self.hold_s,
            grip=self.grip,
            carry_m=self.carry_m,
            carry_speed_mps=self.carry_speed,
            carry_accel_mps2=self.carry_accel,
            settle_s=self.settle_s,
            lift_timeout_s=self.lift_timeout_s,
            n_objects=self.n_objects,
        )


@dataclass(frozen=True)
class Job:
    """One episode: goal ``kind`` on the scene of ``seed``."""

    kind: str
    seed: int
    config: GripConfig


# -- the carry's reference ---------------------------------------------------------------
def trapezoid(distance: float, speed: float, accel: float, t: float) -> tuple[float, float]:
    """Position and speed at time ``t`` of a rest-to-rest move over ``distance`` with
    cruise ``speed`` and ``accel`` (a triangle when the distance is short)."""
    t_acc = speed / accel
    if accel * t_acc**2 > distance:  # never reaches the cruise speed
        t_acc = math.sqrt(distance / accel)
        speed = accel * t_acc
    t_cruise = (distance - accel * t_acc**2) / speed
    total = 2 * t_acc + t_cruise
    t = min(max(t, 0.0), total)
    if t < t_acc:
        return 0.5 * accel * t * t, accel * t
    if t < t_acc + t_cruise:
        return 0.5 * accel * t_acc**2 + speed * (t - t_acc), speed
    r = total - t
    return distance - 0.5 * accel * r * r, accel * r


def move_duration(distance: float, speed: float, accel: float) -> float:
    """Duration (s) of :func:`trapezoid`'s move."""
    t_acc = speed / accel
    if accel * t_acc**2 > distance:
        return 2 * math.sqrt(distance / accel)
    return 2 * t_acc + (distance - accel * t_acc**2) / speed


def resolved_rate(robot, pos, quat, vel, kp: float = 4.0) -> np.ndarray:
    """Joint velocities (6,) that move the EE at ``vel`` toward ``pos`` and hold
    ``quat`` (damped least squares on MuJoCo's site Jacobian)."""
    v = np.asarray(vel, dtype=float) + kp * (np.asarray(pos, dtype=float) - robot.ee_pos)
    w = kp * rotation_error(np.asarray(quat, dtype=float), robot.ee_quat)
    jac = robot.ee_jacobian()
    return damped_least_squares(jac, np.concatenate([v, w]), 0.01)


# -- one episode -------------------------------------------------------------------------
def object_in_hand(env, kind: str) -> np.ndarray:
    """Position (3,) of object ``kind``'s body in the EE frame (m)."""
    base = env.unwrapped
    rot = base.robot.ee_rot
    return rot.T @ (base.scene.object_position(kind) - base.robot.ee_pos)


#: Gap (m) the carry keeps, where it can, between what moves and the other objects.
CARRY_MARGIN_M = 0.01


def horizontal_radius(model, name: str) -> float:
    """Radius (m) of the vertical cylinder that holds object ``name`` upright."""
    g = model.geom(name)
    size = g.size
    return float(math.hypot(size[0], size[1]) if g.type[0] == 6 else size[0])  # 6: box


def carry_clearance(env, kind: str, offset: np.ndarray) -> float:
    """Smallest horizontal gap (m) between the other placed objects (upright
    cylinders) and what the carry moves (the arm's collision geoms and object ``kind``,
    as their bounding spheres, translated by up to ``offset`` (3,)) where their heights
    overlap; inf where nothing comes near."""
    base = env.unwrapped
    m, d, scene = base.model, base.data, base.scene
    held = scene.body_id[kind]
    moving = np.flatnonzero(((m.geom_contype & 1) > 0) | (m.geom_bodyid == held))
    gap = math.inf
    step = np.asarray(offset[:2], dtype=float)
    for other in base.objects:
        if other == kind:
            continue
        c = scene.object_position(other)
        top = c[2] + scene._half_height[other] + (0.05 if other == "bottle" else 0.0)  # neck
        r_other = horizontal_radius(m, other)
        for g in moving:
            x, rb = d.geom_xpos[g], float(m.geom_rbound[g])
            if x[2] - rb > top:
                continue
            u = float(np.dot(c[:2] - x[:2], step) / max(float(np.dot(step, step)), 1e-12))
            nearest = x[:2] + min(1.0, max(0.0, u)) * step
            gap = min(gap, float(np.linalg.norm(c[:2] - nearest)) - rb - r_other)
    return gap


def touches_others(base, kind: str) -> bool:
    """The arm or object ``kind`` touches another placed object (a carry's collision)."""
    m, d = base.model, base.data
    others = {base.scene.body_id[n] for n in base.objects if n != kind}
    for i in range(d.ncon):
        b1, b2 = (int(m.geom_bodyid[g]) for g in d.contact.geom[i])
        for x, y in ((b1, b2), (b2, b1)):
            if x in others and y not in others and y != 0:  # 0: the world (table top)
                return True
    return False


def make_env(config: GripConfig):
    """``JacoPickUp-v0`` with a time limit past the whole run (lift, hold, carry)."""
    probe_dt = 0.05  # the env's default control period; checked below
    carry = 2 * move_duration(config.carry_m, config.carry_speed_mps, config.carry_accel_mps2)
    total_s = config.lift_timeout_s + config.hold_s + carry * (config.carry_m > 0)
    steps = math.ceil((total_s + config.settle_s + 5.0) / probe_dt)
    env = gym.make(ENV_ID, n_objects=config.n_objects, max_episode_steps=steps)
    if abs(env.unwrapped.dt - probe_dt) > 1e-12:  # pragma: no cover - env default changed
        raise RuntimeError(f"{ENV_ID} runs at dt={env.unwrapped.dt}, expected {probe_dt}")
    return env


def grip_episode(env, expert: PickUpExpert, kind: str, seed: int, config: GripConfig) -> dict:
    """Lift object ``kind`` with ``expert``, hold it, carry it; the metrics row."""
    base = env.unwrapped
    expert.expert.set_camera_position(base.camera_position_m)
    obs, info = env.reset(seed=seed, options={"goal_object": kind})
    dt = base.dt
    row: dict[str, Any] = {"kind": kind, "seed": seed, "grip": config.grip}
    start, lifted = True, False
    for _ in range(round(config.lift_timeout_s / dt)):
        action, _ = expert.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        if info["is_success"]:
            lifted = True
            break
        if terminated or truncated:  # pragma: no cover - the limit is past the lift timeout
            break
    row["lifted"] = lifted
    row["lift_time_s"] = info["time_s"] if lifted else math.nan
    nan_fields = ("fell_at_s", "slip_mm", "slip_rate_mm_s", "slip_approach_mm")
    row.update(dict.fromkeys(nan_fields, math.nan))
    row.update(held=False, held_s=0.0, carried=False, fell_during_carry=False)
    row.update(carry_slip_mm=math.nan, carry_peak_speed_mps=math.nan, carry_direction=0)
    row.update(carry_clearance_m=math.nan, carry_hit=False)
    if not lifted:
        return row

    finger = expert.config.finger_velocity_radps if config.grip == "expert" else 0.0
    still = np.zeros(7)
    still[6] = finger
    p0 = object_in_hand(env, kind)
    t0 = info["time_s"]
    held = True
    for _ in range(round(config.hold_s / dt)):
        obs, _, terminated, truncated, info = env.step(still)
        if not info["is_grasped"]:
            held = False
            break
        if truncated:  # pragma: no cover - the limit is past the hold
            raise RuntimeError("the time limit stopped the hold")
    dp = object_in_hand(env, kind) - p0
    held_s = info["time_s"] - t0
    slip = 1e3 * float(np.linalg.norm(dp))
    row.update(held=held, held_s=held_s, slip_mm=slip, slip_approach_mm=1e3 * float(dp[2]))
    row["slip_rate_mm_s"] = slip / held_s if held_s > 0 else math.nan
    row["fell_at_s"] = math.nan if held else held_s
    if not held or config.carry_m <= 0:
        return row

    robot = base.robot
    pos0, quat0 = robot.ee_pos, robot.ee_quat
    side = robot.ee_rot[:, 0].copy()  # across the approach direction: the squeeze axis
    side[2] = 0.0
    side /= np.linalg.norm(side)
    direction, clearance = 0, -math.inf
    for sign in (1, -1):  # the reachable side with the most room
        far = pos0 + sign * config.carry_m * side
        room = carry_clearance(env, kind, sign * config.carry_m * side)
        if (
            room > clearance
            and base.solve_ik(np.concatenate([far, quat0]), q0=robot.qpos) is not None
        ):
            direction, clearance = sign, room
    row["carry_direction"], row["carry_clearance_m"] = direction, clearance
    if direction == 0:
        return row
    side = direction * side
    leg = move_duration(config.carry_m, config.carry_speed_mps, config.carry_accel_mps2)
    p_start = object_in_hand(env, kind)
    peak, fell, hit = 0.0, False, False
    n_move = math.ceil(2 * leg / dt)
    n_settle = round(config.settle_s / dt)
    for k in range(n_move + n_settle):
        t = (k + 1) * dt
        if t <= leg:
            s, v = trapezoid(config.carry_m, config.carry_speed_mps, config.carry_accel_mps2, t)
        else:
            s, v = trapezoid(
                config.carry_m, config.carry_speed_mps, config.carry_accel_mps2, t - leg
            )
            s, v = config.carry_m - s, -v
        dq = resolved_rate(robot, pos0 + s * side, quat0, v * side)
        obs, _, terminated, truncated, info = env.step(np.append(dq, finger))
        peak = max(peak, float(info["ee_speed_mps"]))
        hit = hit or touches_others(base, kind)
        if not info["is_grasped"]:
            fell = True
            break
    row.update(carried=True, fell_during_carry=fell, carry_peak_speed_mps=peak, carry_hit=hit)
    row["carry_slip_mm"] = 1e3 * float(np.linalg.norm(object_in_hand(env, kind) - p_start))
    return row


# -- the runs (module level: workers unpickle them) -------------------------------------------
_CACHE: dict[Any, Any] = {}


def run_grip_job(job: Job) -> dict:
    """Run one episode in this process (env and expert cached per configuration)."""
    if job.config not in _CACHE:
        env = make_env(job.config)
        _CACHE[job.config] = (env, PickUpExpert(env.unwrapped.dt))
    env, expert = _CACHE[job.config]
    t0 = time.perf_counter()
    row = grip_episode(env, expert, job.kind, job.seed, job.config)
    row["wall_s"] = time.perf_counter() - t0
    return row


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark and write its outputs; returns the ``summary.json`` document."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _args.parse_args(Args, argv)
    kinds = args.kinds or OBJECT_NAMES
    bad = [k for k in kinds if k not in OBJECT_NAMES]
    if bad:
        raise SystemExit(f"unknown object kind {bad[0]!r}; known: {', '.join(OBJECT_NAMES)}")
    if args.episodes < 1 or args.hold_s < 0 or args.carry_m < 0:
        raise SystemExit("--episodes must be >= 1, --hold-s and --carry-m >= 0")
    if not 1 <= args.n_objects <= len(OBJECT_NAMES):
        raise SystemExit(f"--n-objects must be in 1..{len(OBJECT_NAMES)}")
    if args.carry_speed <= 0 or args.carry_accel <= 0:
        raise SystemExit("--carry-speed and --carry-accel must be > 0")
    config = args.config()
    jobs = [Job(k, args.seed + i, config) for k in kinds for i in range(args.episodes)]
    backend = cli_backend("local", args.workers)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"grip hold: {len(kinds)} kinds x {args.episodes} episodes (seeds {args.seed}.."
        f"{args.seed + args.episodes - 1}), hold {args.hold_s:g} s, grip {args.grip}, carry "
        f"{args.carry_m:g} m at {args.carry_speed:g} m/s on {machine_line()}, {backend}"
    )
    t0 = time.perf_counter()
    rows: dict[int, dict] = {}
    with backend:
        for i, row in tqdm(backend.map_unordered(run_grip_job, jobs), total=len(jobs)):
            rows[i] = row
        workers = backend.workers
    wall = time.perf_counter() - t0
    ordered = [rows[i] for i in sorted(rows)]
    per_kind = {k: summarise_kind([r for r in ordered if r["kind"] == k]) for k in kinds}
    all_held = sum(all_kept(v) for v in per_kind.values())
    doc = {
        "method": {"env_id": ENV_ID, "policy": "PickUpExpert", "doc": __doc__},
        "config": asdict(config),
        "machine": machine_info(),
        "meta": {
            "command": " ".join(["python -m benchmarks.grip_hold", *argv]),
            "machine": machine_line(),
            "episodes": args.episodes,
            "seeds": f"{args.seed}..{args.seed + args.episodes - 1}",
            "kinds": list(kinds),
            "workers": workers,
            "wall_s": wall,
            "all_held_kinds": int(all_held),
        },
        "per_kind": per_kind,
        "episodes": ordered,
    }
    (out / "summary.json").write_text(json.dumps(doc, indent=1, default=float))
    (out / "report.md").write_text(report_markdown(doc))
    print(method_line(doc))
    print(f"Machine: {machine_line()}")
    print("\n".join(table_rows(per_kind)))
    print(
        f"wrote {out}/summary.json, report.md ({all_held}/{len(kinds)} kinds kept in every "
        f"episode, hold and carry) in {wall:.0f} s"
    )
    return doc


if __name__ == "__main__":
    main()
