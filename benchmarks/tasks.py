"""The daily-living tasks benchmark: each task's autonomous NMPC expert and the
teleoperation baseline over seeded episodes, with the task's targets and whether each
is met.

Tasks today: ``place`` (``JacoPlace-v0``, :class:`policies.assist.placing.PlaceExpert`),
``drink`` (``JacoDrink-v0``, :class:`policies.assist.drinking.DrinkExpert`; its
assistance is not built yet, so its assistance targets are listed as not measured) and
``drawer`` (``JacoDrawer-v0``, :class:`policies.assist.drawer.DrawerExpert`; no joystick
framing yet, so its teleoperation and assistance targets are listed as not measured).
Per episode (reset seed ``seed + i``): success at the episode's end (the task's rule,
``info["is_success"]``), the step it first held, the goal object's kind, whether any
object was knocked over, whether the goal object was dropped, and the steps with a
constraint violated (ground, joint limits, EE speed: the env's safety flags). Each
task's targets (the issue's numbers) are judged on the point estimate, beside a 95 %
bootstrap interval over the episodes (``--resamples``):

- autonomous success >= 0.95;
- nothing knocked over in >= 98 % of the episodes;
- 0 steps with a constraint violated (the drink's near-face speed and contact with
  the person among them, and judged on their own too, beside its largest carry tilt,
  under 15 deg);
- teleoperation succeeds in >= 70 % of the episodes: the ``goal_directed`` user on
  ``JacoTeleop-v0`` with ``task=NAME`` and the registry's ``teleop`` (the NMPC tracking
  the user's twist), the same reset seeds, the task env's episode limit.

- the assistance (:mod:`benchmarks.tasks_assist`): every user of ``USER_MODELS`` on
  ``JacoSharedAutonomy-v0`` with the task (the goal hidden among three), under the
  teleoperation baselines and every arbitration with the task's assistance, the same
  reset seeds: each user's best arbitration >= 0.90 success, >= 40 % faster and >= 50 %
  less effort than the stronger baseline, wrong object <= 0.05; no assisted episode
  with a violation, no arbitration knocking an object over in more than 2 % (the
  pick-up benchmark's targets). A task without its own assistance lists these as not
  measured, with the reason, never as met.

    python -m benchmarks.tasks                       # every task, 50 episodes per cell
    python -m benchmarks.tasks --task place --quick  # 5 episodes, two users
    python -m benchmarks.tasks --backend ray         # one Ray task per episode

Outputs in ``--out``: ``summary.json`` (machine, seeds, per-task figures, the targets),
``report.md``, ``episodes.csv`` and ``success_by_kind.png``.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from benchmarks._args import parse_args
from benchmarks._backends import make_backend
from benchmarks._machine import machine_line
from benchmarks.tasks_assist import (
    ASSIST_POLICIES,
    assist_jobs,
    assist_report,
    assist_summary,
    rollout,
    run_assist_episode,
)
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.users import USER_MODELS

#: The tasks: env id, and why the assistance targets are not measured yet (None: they
#: are, :mod:`benchmarks.tasks_assist`).
TASKS: dict[str, dict[str, Any]] = {
    "place": {
        "env_id": "JacoPlace-v0",
        "assistance": None,
    },
    "drink": {
        "env_id": "JacoDrink-v0",
        "assistance": "the drink task's assistance is not built yet (issue 23)",
    },
    "drawer": {
        "env_id": "JacoDrawer-v0",
        "assistance": "the drawer task's assistance is not built yet (issue 23)",
        "teleop": "the drawer task has no joystick framing yet (no task='drawer' of the "
        "joystick envs, issue 23)",
    },
}
#: The teleoperation baseline: the registry's policy and the user of the target.
TELEOP_POLICY, TELEOP_USER = "teleop", "goal_directed"
#: The assistance target of every task (issue 23), listed as not measured until built.
ASSIST_TARGET = (
    "best assistance per user: success >= 0.90, time >= 40 % and effort >= 50 % below "
    "the stronger teleoperation, wrong object <= 0.05"
)


@dataclass(frozen=True)
class Args:
    task: Literal["all", "place", "drink", "drawer"] = "all"
    """The task to run (all: every task)."""
    assist: bool = True
    """Run the assistance half (every user x policy on the joystick env)."""
    users: tuple[str, ...] = ()
    """User models of the assistance half (default: all of ``USER_MODELS``)."""
    policies: tuple[str, ...] = ()
    """Policies of the assistance half (default: the teleoperation baselines and every
    arbitration, ``benchmarks.tasks_assist.ASSIST_POLICIES``)."""
    episodes: int = 50
    """Episodes per task."""
    seed: int = 200_000
    """First reset seed (episode i: seed + i)."""
    quick: bool = False
    """5 episodes per task (a smoke run)."""
    max_steps: int | None = None
    """Episode limit (default: the env's)."""
    workers: int = 0
    """Processes of the local backend (0: in this process)."""
    backend: Literal["local", "ray"] = "local"
    """Where the episodes run."""
    address: str | None = None
    """Ray cluster address (default: a local instance of --workers CPUs)."""
    resamples: int = 2000
    """Bootstrap resamples of the intervals."""
    out: str = "results/tasks"
    """Output directory."""


def _expert(task: str, control_dt: float):
    if task == "place":
        from policies.assist.placing import PlaceExpert

        return PlaceExpert(control_dt)
    if task == "drink":
        from policies.assist.drinking import DrinkExpert

        return DrinkExpert(control_dt)
    if task == "drawer":
        from policies.assist.drawer import DrawerExpert

        return DrawerExpert(control_dt)
    raise ValueError(f"unknown task {task!r}")  # pragma: no cover - TASKS is the list


def run_episode(job: dict) -> dict:
    """One episode (a backend job): the row of ``episodes.csv``. ``job["mode"]`` is
    ``autonomous`` (the task env and its expert) or ``teleop`` (the joystick env with
    the task, the user and the registry's teleoperation)."""
    import gymnasium as gym

    import jaco_env  # noqa: F401  (registers the environments)

    task, seed, mode = job["task"], int(job["seed"]), job["mode"]
    if mode == "assist":
        return run_assist_episode(job)
    env_id = TASKS[task]["env_id"]
    steps_max = job["max_steps"] or gym.spec(env_id).max_episode_steps
    if mode == "autonomous":
        env = gym.make(env_id, max_episode_steps=steps_max)
        policy = _expert(task, env.unwrapped.control_dt)
    else:
        from policies.registry import POLICIES

        env = gym.make("JacoTeleop-v0", task=task, user=job["user"], max_episode_steps=steps_max)
        policy = POLICIES[TELEOP_POLICY].make(env.unwrapped.control_dt, task=task)
    run = rollout(env, policy, seed)
    info, first = run["info"], run["first_success_step"]
    env.close()
    dt = env.unwrapped.control_dt
    return {
        "task": task,
        "mode": mode,
        "user": job.get("user") or "",
        "policy": "expert" if mode == "autonomous" else TELEOP_POLICY,
        "seed": seed,
        "kind": info.get("target_object", info.get("goal_object")),
        "success": bool(info["is_success"]),
        "wrong_goal": bool(info.get("is_wrong_goal", False)),
        "first_success_s": float("nan") if first is None else first * dt,
        "steps": run["steps"],
        "user_effort_s": float(info.get("user_effort_s", float("nan"))),
        "placement_error_m": float(info.get("placement_error_m", float("nan"))),
        "knocked_over": run["knocked_over"],
        "dropped": bool(info.get("object_dropped", False)),
        "violation_steps": run["violation_steps"],
        **{f"{k[len('violation_') :]}_steps": v for k, v in run["task_violation_steps"].items()},
        "carry_tilt_max_deg": math.degrees(float(info.get("carry_tilt_max_rad", float("nan")))),
        "max_pull_force_n": float(info.get("max_pull_force_n", float("nan"))),
        "pull_force_exceeded": bool(info.get("pull_force_exceeded", False)),
        "wall_s": run["wall_s"],
    }


def _interval(x: np.ndarray, resamples: int, seed: int = 0) -> list[float]:
    """95 % percentile bootstrap interval of the mean of ``x`` over episodes."""
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    return [float(v) for v in np.percentile(means, [2.5, 97.5])]


def _rate(rows: list[dict], key: str, resamples: int) -> tuple[float, list[float]]:
    x = np.array([r[key] for r in rows], dtype=float)
    return float(x.mean()), _interval(x, resamples)


def task_summary(task: str, rows: list[dict], resamples: int) -> dict:
    """A task's figures and targets from its episode rows."""
    auto = [r for r in rows if r["mode"] == "autonomous"]
    teleop = [r for r in rows if r["mode"] == "teleop"]
    success, success_ci = _rate(auto, "success", resamples)
    clean = [{"clean": not r["knocked_over"]} for r in auto]
    clean_rate, clean_ci = _rate(clean, "clean", resamples)
    violations = int(sum(r["violation_steps"] for r in auto))
    others = sorted({str(r["kind"]) for r in auto} - set(OBJECT_NAMES))  # the drawer's handle
    kinds = {
        k: float(np.mean([r["success"] for r in auto if r["kind"] == k]))
        for k in (*OBJECT_NAMES, *others)
        if any(r["kind"] == k for r in auto)
    }
    targets = [
        {
            "target": "autonomous success >= 0.95",
            "value": success,
            "ci": success_ci,
            "met": success >= 0.95,
        },
        {
            "target": "nothing knocked over in >= 98 % of the episodes",
            "value": clean_rate,
            "ci": clean_ci,
            "met": clean_rate >= 0.98,
        },
        {"target": "0 constraint violation steps", "value": violations, "met": violations == 0},
    ]
    if task == "drink":
        targets += _drink_targets(auto)
    if task == "drawer":
        over = int(sum(r["pull_force_exceeded"] for r in auto))
        targets.append(
            {"target": "pull force bound (40 N) never exceeded", "value": over, "met": over == 0}
        )
    out = {
        "env_id": TASKS[task]["env_id"],
        "episodes": len(auto),
        "seeds": [auto[0]["seed"], auto[-1]["seed"]],
        "success_rate": success,
        "success_by_kind": kinds,
        "median_time_to_success_s": _median_time(auto),
        "dropped": int(sum(r["dropped"] for r in auto)),
        "knocked_over_episodes": int(sum(r["knocked_over"] for r in auto)),
        "violation_steps": violations,
        "failures": [r["seed"] for r in auto if not r["success"]],
    }
    if TASKS[task].get("teleop") is not None:
        targets.append(
            {
                "target": f"teleoperation ({TELEOP_USER}) success >= 0.70",
                "value": None,
                "met": None,
                "not_measured": TASKS[task]["teleop"],
            }
        )
    if teleop:
        rate, ci = _rate(teleop, "success", resamples)
        targets.append(
            {
                "target": f"teleoperation ({TELEOP_USER}) success >= 0.70",
                "value": rate,
                "ci": ci,
                "met": rate >= 0.70,
            }
        )
        out["teleop"] = {
            "user": TELEOP_USER,
            "policy": TELEOP_POLICY,
            "episodes": len(teleop),
            "success_rate": rate,
            "wrong_goal_rate": float(np.mean([r["wrong_goal"] for r in teleop])),
            "median_time_to_success_s": _median_time(teleop),
            "mean_effort_s": float(np.mean([r["user_effort_s"] for r in teleop])),
            "knocked_over_episodes": int(sum(r["knocked_over"] for r in teleop)),
            "violation_steps": int(sum(r["violation_steps"] for r in teleop)),
        }
    reason = TASKS[task]["assistance"]
    assisted = [r for r in rows if r["mode"] == "assist"]
    if reason is None and assisted:
        out["assist"] = assist_summary(assisted, resamples)
        targets += out["assist"]["targets"]
    else:
        reason = reason or "the assistance half did not run (--no-assist)"
        targets.append(
            {"target": ASSIST_TARGET, "value": None, "met": None, "not_measured": reason}
        )
    return {**out, "targets": targets}


def _drink_targets(rows: list[dict]) -> list[dict]:
    """The drink's own safety targets over the expert's episodes: the near-face speed
    and the contact with the person in every step, the tilt in every carry."""
    fast = int(sum(r["face_speed_steps"] for r in rows))
    touch = int(sum(r["head_contact_steps"] for r in rows))
    tilt = max(r["carry_tilt_max_deg"] for r in rows)
    return [
        {
            "target": "0 steps with the EE faster than 0.1 m/s within 15 cm of the face",
            "value": fast,
            "met": fast == 0,
        },
        {"target": "0 steps with the arm touching the person", "value": touch, "met": touch == 0},
        {
            "target": "carry tilt < 15 deg in every episode (largest)",
            "value": tilt,
            "met": tilt < 15.0,
        },
    ]


def _median_time(rows: list[dict]) -> float:
    times = np.array([r["first_success_s"] for r in rows if r["success"]])
    return float(np.median(times)) if times.size else float("nan")


def report(summary: dict) -> str:
    """``report.md`` of a summary."""
    lines = [
        "# Daily-living tasks: the autonomous experts and teleoperation",
        "",
        f"- Machine: {summary['machine']}.",
        f"- Command: `{summary['command']}`",
        f"- Wall time: {summary['wall_s']:.0f} s on the {summary['backend']} backend.",
        "",
    ]
    for task, s in summary["tasks"].items():
        lines += [
            f"## {task} (`{s['env_id']}`), seeds {s['seeds'][0]}-{s['seeds'][1]}",
            "",
            f"Success {s['success_rate']:.3f} over {s['episodes']} episodes; median time "
            f"to success {s['median_time_to_success_s']:.1f} s; dropped {s['dropped']}; "
            f"episodes with an object knocked over {s['knocked_over_episodes']}; "
            f"violation steps {s['violation_steps']}; failed seeds {s['failures'] or 'none'}.",
            "",
            "| kind | success |",
            "|---|---|",
            *(f"| {k} | {v:.2f} |" for k, v in s["success_by_kind"].items()),
            "",
        ]
        if "teleop" in s:
            t = s["teleop"]
            lines += [
                f"Teleoperation (`{t['policy']}`, user `{t['user']}`, the same seeds): "
                f"success {t['success_rate']:.3f}, wrong goal {t['wrong_goal_rate']:.3f}, "
                f"median time to success {t['median_time_to_success_s']:.1f} s, mean "
                f"effort {t['mean_effort_s']:.1f} s, knocked over "
                f"{t['knocked_over_episodes']}, violation steps {t['violation_steps']}.",
                "",
            ]
        if "assist" in s:
            lines += assist_report(s["assist"])
        lines += [
            "| target | value [95 % CI] | met |",
            "|---|---|---|",
        ]
        for t in s["targets"]:
            if t.get("not_measured"):
                lines.append(f"| {t['target']} | not measured: {t['not_measured']} | - |")
                continue
            value = t["value"]
            text = f"{value:.3f}" if isinstance(value, float) else str(value)
            if "ci" in t:
                text += f" [{t['ci'][0]:.3f}, {t['ci'][1]:.3f}]"
            met = "yes" if t["met"] else "no"
            if t["met"] is None:
                met = t.get("why", "not comparable")
            lines.append(f"| {t['target']} | {text} | {met} |")
        lines.append("")
    return "\n".join(lines)


def _plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    width = 0.8 / max(len(summary["tasks"]), 1)
    for j, (task, s) in enumerate(summary["tasks"].items()):
        kinds = list(s["success_by_kind"])
        x = np.arange(len(kinds)) + j * width
        ax.bar(x, [s["success_by_kind"][k] for k in kinds], width, label=task)
        ax.set_xticks(np.arange(len(kinds)) + 0.4 - width / 2, kinds)
    ax.axhline(0.95, color="k", lw=0.8, ls="--", label="target 0.95")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("autonomous success")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(Args, argv)
    episodes = 5 if args.quick else args.episodes
    if episodes < 1:
        raise SystemExit("--episodes must be at least 1")
    tasks = list(TASKS) if args.task == "all" else [args.task]
    users = args.users or (("goal_directed", "laggy+noisy") if args.quick else tuple(USER_MODELS))
    bad = [u for u in users if u not in USER_MODELS]
    if bad:
        raise SystemExit(f"unknown user model {bad[0]!r}; known: {', '.join(USER_MODELS)}")
    policies = args.policies or ASSIST_POLICIES
    bad = [p for p in policies if p not in ASSIST_POLICIES]
    if bad:
        raise SystemExit(f"unknown policy {bad[0]!r}; known: {', '.join(ASSIST_POLICIES)}")
    jobs = [
        {"task": t, "mode": mode, "user": user, "seed": args.seed + i, "max_steps": args.max_steps}
        for t in tasks
        for mode, user in (("autonomous", None), ("teleop", TELEOP_USER))
        if mode == "autonomous" or TASKS[t].get("teleop") is None
        for i in range(episodes)
    ]
    if args.assist:
        import gymnasium as gym

        import jaco_env  # noqa: F401  (registers the environments)

        measured = [t for t in tasks if TASKS[t]["assistance"] is None]
        limits = {
            t: args.max_steps or gym.spec(TASKS[t]["env_id"]).max_episode_steps for t in measured
        }
        jobs += assist_jobs(measured, users, policies, args.seed, episodes, limits)
    t0 = time.perf_counter()
    rows: dict[int, dict] = {}
    with make_backend(args.backend, args.workers, args.address) as backend:
        stream = backend.map_unordered(run_episode, jobs)
        for i, row in tqdm(stream, total=len(jobs), desc="tasks", mininterval=0.5):
            rows[i] = row
    ordered = [rows[i] for i in sorted(rows)]
    summary = {
        "command": "python -m benchmarks.tasks " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": machine_line(),
        "args": asdict(args),
        "backend": args.backend,
        "wall_s": time.perf_counter() - t0,
        "tasks": {
            t: task_summary(t, [r for r in ordered if r["task"] == t], args.resamples)
            for t in tasks
        },
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "episodes.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in ordered for k in r)))
        writer.writeheader()
        writer.writerows(ordered)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    text = report(summary)
    (out / "report.md").write_text(text)
    _plot(summary, out / "success_by_kind.png")
    print(text)
    return summary


if __name__ == "__main__":
    main()
