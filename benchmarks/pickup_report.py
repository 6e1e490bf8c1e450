"""Targets, report and figure of the pick-up benchmark (``benchmarks.pickup`` runs the
episodes): the autonomous and per-user targets, the knock-over target on the pooled
safety figures, ``report.md`` and ``pickup.png``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from benchmarks.reaching_report import format_stat
from benchmarks.target_ci import RESAMPLES, SeedResampler, attach, bootstrap_figures, format_ci
from jaco_env.envs.scene import OBJECT_NAMES
from policies.trace import VIOLATIONS

ENV_ID = "JacoSharedAutonomy-v0"
AUTO_ENV_ID = "JacoPickUp-v0"
TELEOP_BASELINES = ("teleop", "thesis_teleop")
ARBITRATIONS = ("fixed", "ramp", "predict_then_act", "hindsight", "cost_blend")
#: Targets (issue 12): the autonomous expert per object kind; teleoperation with
#: ``goal_directed``; each user's best arbitration against the stronger teleoperation;
#: (issue 21) objects knocked over in at most 2 % of the episodes of the autonomous
#: expert and of every arbitration, all users pooled.
TARGETS = {
    "auto_success_min": 0.95,
    "auto_no_knock_min": 0.95,
    "auto_median_lift_s_max": 8.0,
    "teleop_success_min": 0.80,
    "assist_success_min": 0.90,
    "assist_time_cut_min": 0.40,
    "assist_effort_cut_min": 0.50,
    "wrong_max": 0.05,
    "knock_max": 0.02,
}


#: Columns of the pooled safety table: row key -> header.
SAFETY_COLUMNS = {
    "any_knocked_over": "knocked over (% of episodes)",
    "knocked_over": "objects knocked over (mean)",
    "any_violation": "episodes with a violation (%)",
    "filter_intervention_share": "filter changed the action (% of steps)",
}


# -- targets ----------------------------------------------------------------------------
def _check(target: str, value: float, threshold: float, met: bool | None, why: str = "") -> dict:
    """A target; ``met`` None: not comparable (``why`` says why), counted apart."""
    out = {"target": target, "value": value, "threshold": threshold}
    out["met"] = None if met is None else bool(met)
    if why:
        out["why"] = why
    return out


def count_met(checks: list[dict]) -> tuple[int, int, int]:
    """``(met, judged, not comparable)`` of a list of targets."""
    judged = [c for c in checks if c["met"] is not None]
    return sum(c["met"] for c in judged), len(judged), len(checks) - len(judged)


def auto_targets(rows: list[dict]) -> tuple[dict, list[dict]]:
    """Per object kind: success, no knock-over share, median time to success."""
    per_kind, checks = {}, []
    for kind in OBJECT_NAMES:
        sel = [r for r in rows if r["goal_object"] == kind]
        if not sel:
            continue
        success = float(np.mean([r["success"] for r in sel]))
        no_knock = 1.0 - float(np.mean([r["any_knocked_over"] for r in sel]))
        times = [r["time_to_success_s"] for r in sel if r["success"]]
        median = float(np.median(times)) if times else math.nan
        drops = float(np.mean([r["dropped"] for r in sel]))
        per_kind[kind] = {
            "episodes": len(sel),
            "success": success,
            "no_knock_over": no_knock,
            "median_time_to_success_s": median,
            "dropped": drops,
        }
        t = TARGETS
        checks += [
            _check(f"{kind}: success >= 95 %", success, t["auto_success_min"], success >= 0.95),
            _check(f"{kind}: nothing knocked over >= 95 %", no_knock, 0.95, no_knock >= 0.95),
            _check(f"{kind}: median time to lift <= 8 s", median, 8.0, median <= 8.0),
        ]
    return per_kind, checks


def _mean(summary, policy, user, key) -> float:
    return summary.get(policy, {}).get(user, {}).get(key, {}).get("mean", math.nan)


def baseline(summary: dict, user: str) -> str | None:
    """The stronger teleoperation baseline of ``user``: higher success, then faster."""
    have = [b for b in TELEOP_BASELINES if user in summary.get(b, {})]
    if not have:
        return None
    return max(
        have,
        key=lambda b: (
            _mean(summary, b, user, "success"),
            -_nan_to(_mean(summary, b, user, "time_to_success_s"), math.inf),
        ),
    )


def _nan_to(x: float, v: float) -> float:
    return v if math.isnan(x) else x


def user_targets(summary: dict, users, policies) -> tuple[dict, list[dict]]:
    """Teleoperation with goal_directed, and each user's best arbitration."""
    checks, best = [], {}
    t = TARGETS
    if "goal_directed" in summary.get("teleop", {}):
        s = _mean(summary, "teleop", "goal_directed", "success")
        checks.append(_check("goal_directed teleop: success >= 80 %", s, 0.8, s >= 0.8))
    for user in users:
        base = baseline(summary, user)
        cands = [p for p in policies if p in ARBITRATIONS and user in summary.get(p, {})]
        if base is None or not cands:
            continue
        b_time = _mean(summary, base, user, "time_to_success_s")
        b_eff = _mean(summary, base, user, "user_effort_s")

        def score(p, user=user, b_time=b_time, b_eff=b_eff):
            s = _mean(summary, p, user, "success")
            w = _mean(summary, p, user, "wrong_goal")
            tc = 1 - _mean(summary, p, user, "time_to_success_s") / b_time
            ec = 1 - _mean(summary, p, user, "user_effort_s") / b_eff
            met = [s >= t["assist_success_min"], w <= t["wrong_max"]]
            met += [tc >= t["assist_time_cut_min"], ec >= t["assist_effort_cut_min"]]
            return sum(met), s, _nan_to(tc, -math.inf)

        p = max(cands, key=score)
        best[user] = {"best": p, "baseline": base}
        s, w = _mean(summary, p, user, "success"), _mean(summary, p, user, "wrong_goal")
        tc = 1 - _mean(summary, p, user, "time_to_success_s") / b_time
        ec = 1 - _mean(summary, p, user, "user_effort_s") / b_eff
        checks += [
            _check(f"{user} {p}: success >= 90 %", s, 0.9, s >= 0.9),
            _check(
                f"{user} {p}: time to success >= 40 % shorter than {base}",
                tc,
                0.4,
                None if math.isnan(b_time) else tc >= 0.4,
                f"not comparable: {base} has no successful episode" if math.isnan(b_time) else "",
            ),
            _check(f"{user} {p}: user effort >= 50 % lower than {base}", ec, 0.5, ec >= 0.5),
            _check(f"{user} {p}: wrong object lifted <= 5 %", w, 0.05, w <= 0.05),
        ]
    return best, checks


def knock_targets(pooled: dict[str, dict]) -> list[dict]:
    """Objects knocked over in at most ``knock_max`` of the episodes of the autonomous
    expert and of every assisted policy (all users pooled)."""
    limit = TARGETS["knock_max"]
    checks = []
    for name, stats in pooled.items():
        if name.startswith("autonomous (") or name in ARBITRATIONS:
            v = stats["any_knocked_over"]["mean"]
            checks.append(_check(f"{name}: knocked over <= 2 % (all users)", v, limit, v <= limit))
    return checks


def target_intervals(
    auto_rows: list[dict],
    rows: list[dict],
    checks: list[dict],
    best: dict,
    resamples: int = RESAMPLES,
) -> None:
    """Write the 95 % seed-bootstrap interval of every target figure into ``checks``
    (``ci_lo``, ``ci_hi``; :mod:`benchmarks.target_ci`). The joystick part resamples
    its seeds (every policy and user ran on them, so cells stay paired), each user's
    best arbitration and baseline staying the point estimate's; the autonomous part
    resamples its seeds within each goal kind."""
    intervals: dict = {}
    if auto_rows:
        auto = SeedResampler(auto_rows, ("goal_object",), (), strata="goal_object")

        def auto_figures(counts):
            drawn = auto.drawn_rows(counts)
            knock = float(np.mean([r["any_knocked_over"] for r in drawn]))
            out = {c["target"]: c["value"] for c in auto_targets(drawn)[1]}
            out[f"autonomous ({AUTO_ENV_ID}): knocked over <= 2 % (all users)"] = knock
            return out

        intervals.update(bootstrap_figures(auto, auto_figures, resamples))
    if rows:
        metrics = ("success", "wrong_goal", "time_to_success_s", "user_effort_s")
        joy = SeedResampler(rows, ("policy", "user"), (*metrics, "any_knocked_over"))
        policies = list(dict.fromkeys(r["policy"] for r in rows))

        def figures(counts):
            out = {}
            if ("teleop", "goal_directed") in joy.cells:
                cells = joy.summary(counts, [("teleop", "goal_directed")])
                out.update({c["target"]: c["value"] for c in user_targets(cells, (), ())[1]})
            for user, pick in best.items():
                cells = joy.summary(counts, [(pick["best"], user), (pick["baseline"], user)])
                _, found = user_targets(cells, [user], [pick["best"]])
                out.update({c["target"]: c["value"] for c in found})
            for p in policies:
                knocked = [
                    joy.cell_values(cell, counts)["any_knocked_over"]
                    for cell in joy.cells
                    if cell[0] == p
                ]
                out[f"{p}: knocked over <= 2 % (all users)"] = float(np.concatenate(knocked).mean())
            return out

        intervals.update(bootstrap_figures(joy, figures, resamples))
    attach(checks, intervals, lambda c: c["target"])


def _safety_section(pooled: dict[str, dict]) -> list[str]:
    lines = ["## Knocked over, violations and the safety filter per policy (all users)", ""]
    lines += ["| policy | episodes | " + " | ".join(SAFETY_COLUMNS.values()) + " |"]
    lines += ["|---" * (len(SAFETY_COLUMNS) + 2) + "|"]
    for name, stats in pooled.items():
        cells = [
            format_stat(stats[k], 100.0 if "%" in h else 1.0) for k, h in SAFETY_COLUMNS.items()
        ]
        lines.append(f"| {name} | {stats['episodes']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Knocked over: a placed object other than the one grasped moved more than "
        "KNOCK_MOVE_M or tilted more than KNOCK_TILT_RAD (jaco_env.envs.pickup). "
        "Violations: ground, joint boxes, EE speed. Filter: - without --safety-filter. "
        "Cells: mean [95 % CI].",
        "",
    ]
    return lines


# -- report ----------------------------------------------------------------------------
def report_markdown(doc: dict) -> str:
    m = doc["meta"]
    lines = [
        "# Pick-up benchmark: autonomous vs teleoperated vs assisted grasp and lift",
        "",
        f"Command: `{m['command']}`  ",
        f"Machine: {m['machine']}  ",
        f"Joystick part: {ENV_ID} task=pickup, 3 candidates, hidden goal, "
        f"{m['episodes']} episodes per policy x user (seeds {m['seeds']}), {m['limit_s']:.0f} s "
        f"limit; autonomous part: {AUTO_ENV_ID}, {m['auto_per_kind']} episodes per goal kind "
        f"(seeds from {m['auto_seed']}); {m['workers']} workers, wall time {m['wall_s']:.0f} s.",
        "",
    ]
    checks = doc["targets"]
    n_met, n_judged, n_open = count_met(checks)
    tail = f" ({n_open} not comparable, below)" if n_open else ""
    lines += [f"**{n_met} of {n_judged} targets met**{tail}.", "", "## Targets", ""]
    lines += [
        "Each target is judged on its point estimate; the 95 % CI resamples the seeds "
        "(the joystick part's cells stay paired, the policy and baseline stay those "
        "chosen; the autonomous part within each goal kind).",
        "",
        "| target | value | 95 % CI | threshold | met |",
        "|---|---|---|---|---|",
    ]
    for c in checks:
        met = "yes" if c["met"] else "**no**"
        if c["met"] is None:
            met = c.get("why", "not comparable")
        lines.append(
            f"| {c['target']} | {c['value']:.3f} | {format_ci(c)} | {c['threshold']} | {met} |"
        )
    lines += ["", "## Autonomous (NMPC pick-up expert)", ""]
    lines += ["| goal | episodes | success | nothing knocked over | median time to lift (s) |"]
    lines += ["|---|---|---|---|---|"]
    for kind, k in doc["autonomous"].items():
        lines.append(
            f"| {kind} | {k['episodes']} | {k['success']:.2f} | {k['no_knock_over']:.2f} | "
            f"{k['median_time_to_success_s']:.2f} |"
        )
    if doc.get("safety"):
        lines += ["", *_safety_section(doc["safety"])]
    lines += ["", "## Joystick users: success / time to success (s) / user effort (s)", ""]
    summary = doc["summary"]
    users = m["users"]
    lines += ["| policy | " + " | ".join(users) + " |", "|---|" + "---|" * len(users)]
    for p in m["policies"]:
        cells = []
        for u in users:
            s = summary.get(p, {}).get(u)
            if not s:
                cells.append("")
                continue
            cells.append(
                f"{s['success']['mean']:.2f} / {s['time_to_success_s']['mean']:.1f} / "
                f"{s['user_effort_s']['mean']:.1f}"
            )
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    lines += ["", "Time to success: mean over successful episodes only.", ""]
    lines += ["## Wrong object, drops, knocked over, mode switches (means)", ""]
    lines += [
        "| policy | user | wrong | dropped | any knocked over | mode switches | grasp at (s) |"
    ]
    lines += ["|---|---|---|---|---|---|---|"]
    for p in m["policies"]:
        for u in users:
            s = summary.get(p, {}).get(u)
            if s:
                lines.append(
                    f"| {p} | {u} | {s['wrong_goal']['mean']:.2f} | {s['dropped']['mean']:.2f} | "
                    f"{s['any_knocked_over']['mean']:.2f} | {s['mode_switches']['mean']:.1f} | "
                    f"{s['grasp_time_s']['mean']:.1f} |"
                )
    return "\n".join(lines) + "\n"


def plot(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summary, m = doc["summary"], doc["meta"]
    users, pols = m["users"], m["policies"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    width = 0.8 / max(len(pols), 1)
    x = np.arange(len(users))
    for k, (key, label) in enumerate(
        (
            ("success", "success"),
            ("time_to_success_s", "time to success (s)"),
            ("user_effort_s", "user effort (s)"),
        )
    ):
        ax = axes[k]
        for i, p in enumerate(pols):
            vals = [summary.get(p, {}).get(u, {}).get(key, {}).get("mean", np.nan) for u in users]
            ax.bar(x + i * width, vals, width, label=p)
        ax.set_xticks(x + 0.4 - width / 2, users, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.suptitle("Pick-up (JacoSharedAutonomy-v0, task='pickup'): per policy and user")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = [
    "ARBITRATIONS",
    "AUTO_ENV_ID",
    "ENV_ID",
    "SAFETY_COLUMNS",
    "TARGETS",
    "TELEOP_BASELINES",
    "VIOLATIONS",
    "auto_targets",
    "baseline",
    "count_met",
    "knock_targets",
    "plot",
    "report_markdown",
    "target_intervals",
    "user_targets",
]
