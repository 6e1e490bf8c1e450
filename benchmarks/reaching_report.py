"""The report of the reaching benchmark: statistics, targets, best arbitration, Markdown.

Pure functions of the episode rows and their summary, so each can be checked on a
hand-made summary: :func:`summarise` (mean and bootstrap CI per policy x user x
metric), :func:`check_targets` (each target met or missed, and by how much, for the
best arbitration of each user, against the stronger teleoperation baseline of that
user, :func:`teleop_baseline`) and :func:`report_markdown`.
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.metrics import mean_ci
from benchmarks.target_ci import RESAMPLES, SeedResampler, attach, bootstrap_figures, format_ci

#: Columns of the per-user tables: metric -> header; a ``(%)`` column is shown x 100.
TABLE_COLUMNS = {
    "success": "success (%)",
    "wrong_goal": "wrong goal (%)",
    "time_to_goal_s": "time to goal (s)",
    "user_effort_s": "effort (s)",
    "mode_switches": "switches",
    "agreement_cosine": "agree cos",
    "intent_accuracy": "intent acc (%)",
    "path_efficiency": "path eff",
    "occlusion_share": "LOS blocked (%)",
    "violation_steps": "viol. steps",
    "policy_time_mean_ms": "policy step (ms)",
    "solver_time_mean_ms": "NMPC RTI (ms)",
    "feedback_time_mean_ms": "NMPC fb (ms)",
}
#: The metrics the targets read (resampled for their intervals).
CI_METRICS = ("success", "wrong_goal", "time_to_goal_s", "user_effort_s")
#: Row keys that are labels, not metrics.
LABELS = ("policy", "user", "seed")
#: The reference every assisted policy is compared with.
TELEOP = "teleop"
#: The teleoperation baselines: the NMPC tracking the user's twist (``teleop``) and the
#: thesis's scheme (``thesis_teleop``, section 5.2); each user's assisted policies are
#: judged against the stronger of those in the summary (:func:`teleop_baseline`).
TELEOP_BASELINES = (TELEOP, "thesis_teleop")


#: Targets of each user's best arbitration: least success share, largest wrong-goal
#: share, least relative cuts of the mean time to goal and of the mean user effort
#: against teleoperation (55 %, issue 22; 50 % before); and the largest median over
#: users of the autonomous policy's median time to goal (s).
TARGETS = {
    "success_min": 0.95,
    "wrong_goal_max": 0.05,
    "time_gain_min": 0.4,
    "effort_gain_min": 0.55,
    "autonomous_time_max_s": 4.0,
}


def summarise(rows: list[dict]) -> dict:
    """``{policy: {user: {metric: mean_ci}}}`` over the episode rows."""
    out: dict = {}
    keys = [k for k in rows[0] if k not in LABELS]
    for pol in dict.fromkeys(r["policy"] for r in rows):
        out[pol] = {}
        for user in dict.fromkeys(r["user"] for r in rows):
            sel = [r for r in rows if r["policy"] == pol and r["user"] == user]
            if sel:
                out[pol][user] = {k: mean_ci([r[k] for r in sel]) for k in keys}
    return out


def _check(target: str, value: float, threshold: float, met, miss: str) -> dict:
    """One target: ``miss`` says by how much it was missed (empty when met)."""
    met = bool(met)
    return {
        "target": target,
        "value": value,
        "threshold": threshold,
        "met": met,
        "miss": "" if met else miss,
    }


def teleop_baseline(summary: dict, user: str) -> str | None:
    """The stronger of the :data:`TELEOP_BASELINES` in ``summary`` for ``user``: higher
    success, then shorter mean time to goal, then lower user effort (ties: the first
    listed); None when neither is there."""
    cands = [b for b in TELEOP_BASELINES if b in summary and user in summary[b]]
    if not cands:
        return None

    def key(b):
        s = summary[b][user]
        t, e = s["time_to_goal_s"]["mean"], s["user_effort_s"]["mean"]
        return (s["success"]["mean"], -(t if t == t else math.inf), -(e if e == e else math.inf))

    return max(cands, key=key)


def targets_for(summary: dict, user: str, policy: str, limit_s: float) -> list[dict]:
    """The per-user targets of one assisted policy against the stronger teleoperation
    baseline (:func:`teleop_baseline`). When that baseline never succeeds its time to
    goal is censored at the episode limit ``limit_s``, so the time gain is a lower
    bound."""
    base = teleop_baseline(summary, user)
    if base is None:
        raise KeyError(f"no teleoperation baseline ({TELEOP_BASELINES}) for user {user!r}")
    s, t = summary[policy][user], summary[base][user]
    succ, succ_t = s["success"]["mean"], t["success"]["mean"]
    time_b, time_t = s["time_to_goal_s"]["mean"], t["time_to_goal_s"]["mean"]
    if time_t != time_t:  # teleop never reached the goal: censored at the limit
        time_t = limit_s
    eff_b, eff_t = s["user_effort_s"]["mean"], t["user_effort_s"]["mean"]
    wrong = s["wrong_goal"]["mean"]
    time_gain = 1.0 - time_b / time_t if time_t and time_t == time_t else math.nan
    eff_gain = 1.0 - eff_b / eff_t if eff_t else math.nan
    succ_min, wrong_max = TARGETS["success_min"], TARGETS["wrong_goal_max"]
    time_min, eff_min = TARGETS["time_gain_min"], TARGETS["effort_gain_min"]
    checks = [
        _check(
            f"beats {base} on success",
            succ - succ_t,
            0.0,
            succ > succ_t or (succ == succ_t == 1.0),
            f"{100 * (succ_t - succ):.1f} points below {base}",
        ),
        _check(
            f"beats {base} on time to goal",
            time_gain,
            0.0,
            time_gain > 0,
            f"{-100 * time_gain:.1f} % slower",
        ),
        _check(
            f"wrong goal <= {100 * wrong_max:.0f} %",
            wrong,
            wrong_max,
            wrong <= wrong_max,
            f"{100 * (wrong - wrong_max):.1f} points over",
        ),
        _check(
            f"success >= {100 * succ_min:.0f} %",
            succ,
            succ_min,
            succ >= succ_min,
            f"{100 * (succ_min - succ):.1f} points short",
        ),
        _check(
            f"time to goal >= {100 * time_min:.0f} % shorter",
            time_gain,
            time_min,
            time_gain >= time_min,
            f"{100 * (time_min - time_gain):.1f} points short ({100 * time_gain:.1f} %)",
        ),
        _check(
            f"user effort >= {100 * eff_min:.0f} % lower",
            eff_gain,
            eff_min,
            eff_gain >= eff_min,
            f"{100 * (eff_min - eff_gain):.1f} points short ({100 * eff_gain:.1f} %)",
        ),
    ]
    return [{"user": user, "policy": policy, "baseline": base, **c} for c in checks]


def best_arbitration(summary: dict, user: str, candidates, limit_s: float = math.inf) -> str | None:
    """The assisted policy meeting the most targets for ``user``; ties broken by higher
    success, then shorter time to goal. None without a teleoperation baseline or a
    candidate."""
    cands = [c for c in candidates if c in summary and user in summary[c]]
    if not cands or teleop_baseline(summary, user) is None:
        return None

    def key(c):
        s = summary[c][user]
        t = s["time_to_goal_s"]["mean"]
        n_met = sum(row["met"] for row in targets_for(summary, user, c, limit_s))
        return (n_met, s["success"]["mean"], -(t if t == t else 1e9))

    return max(cands, key=key)


def autonomous_median(summary: dict, users) -> float:
    """The autonomous policy's speed figure: the median over users of its median time
    to goal (s; NaN when it never reached a goal)."""
    med = [summary["autonomous"][u]["time_to_goal_s"]["median"] for u in users]
    med = [m for m in med if m == m]
    return float(np.median(med)) if med else math.nan


def target_intervals(
    rows: list[dict], checks: list[dict], users, limit_s: float, resamples: int = RESAMPLES
) -> None:
    """Write the 95 % seed-bootstrap interval of every target figure into ``checks``
    (``ci_lo``, ``ci_hi``; :mod:`benchmarks.target_ci`): each user's best arbitration
    and baseline stay the point estimate's."""
    resampler = SeedResampler(rows, ("policy", "user"), CI_METRICS)
    pairs = {c["user"]: (c["policy"], c["baseline"]) for c in checks if c["user"] != "all"}
    auto_cells = [("autonomous", u) for u in users]
    auto_check = next((c for c in checks if c["user"] == "all"), None)

    def figures(counts):
        out = {}
        if auto_check is not None:
            auto = resampler.summary(counts, auto_cells)
            out[_key(auto_check)] = autonomous_median(auto, list(auto["autonomous"]))
        for user, (policy, base) in pairs.items():
            cells = resampler.summary(counts, [(policy, user), (base, user)])
            if len(cells) < 2:
                continue
            for c in targets_for(cells, user, policy, limit_s):
                out[_key(c)] = c["value"]
        return out

    attach(checks, bootstrap_figures(resampler, figures, resamples), _key)


def _key(check: dict) -> tuple:
    return check["user"], check["policy"], check["target"]


def check_targets(summary: dict, users, candidates, limit_s: float = math.inf) -> list[dict]:
    """Every target as ``{user, policy, target, value, threshold, met, miss}``: the
    autonomous policy's speed over all users, then per user those of the best
    arbitration (:func:`best_arbitration`)."""
    checks: list[dict] = []
    if "autonomous" in summary:
        value = autonomous_median(summary, users)
        limit = TARGETS["autonomous_time_max_s"]
        checks.append(
            {
                "user": "all",
                "policy": "autonomous",
                **_check(
                    f"median time to goal <= {limit:g} s",
                    value,
                    limit,
                    value <= limit,
                    f"{value - limit:.2f} s too slow",
                ),
            }
        )
    for user in users:
        best = best_arbitration(summary, user, candidates, limit_s)
        if best is not None:
            checks.extend(targets_for(summary, user, best, limit_s))
    return checks


def format_stat(stat: dict, scale: float) -> str:
    """``mean [lo, hi]`` of a :func:`~benchmarks.metrics.mean_ci` times ``scale``;
    ``-`` when undefined."""
    m = stat["mean"]
    if m != m:
        return "-"
    lo, hi = stat["lo"] * scale, stat["hi"] * scale
    digits = 0 if scale == 100.0 else (2 if abs(m * scale) < 10 else 1)
    return f"{m * scale:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _pair(t: dict, b: dict, key: str, scale: float = 1.0, digits: int = 1) -> str:
    """``teleop -> best`` of one metric's means."""
    x, y = t[key]["mean"] * scale, b[key]["mean"] * scale
    fx = "-" if x != x else f"{x:.{digits}f}"
    fy = "-" if y != y else f"{y:.{digits}f}"
    return f"{fx} -> {fy}"


def headline_table(summary: dict, checks: list[dict]) -> list[str]:
    """Markdown lines: per user, the teleoperation baseline against the best
    arbitration (the policy the target checks chose for that user). With both
    baselines in the summary, the table names the stronger one per user and shows
    both baselines' success and time to goal."""
    best_of = {c["user"]: c["policy"] for c in checks if c["user"] != "all"}
    present = [b for b in TELEOP_BASELINES if b in summary]
    if not present:
        return []
    both = len(present) > 1
    head = "| user | best | success (%) teleop -> best | time to goal (s) | effort (s) "
    head += "| wrong goal (%) |"
    if both:
        head = "| user | baseline | best | success (%) baseline -> best | time to goal (s) "
        head += (
            "| effort (s) | wrong goal (%) | "
            + " | ".join(f"{b}: success (%), time (s)" for b in present)
            + " |"
        )
    lines = [
        "## Headline: teleoperation vs the best arbitration",
        "",
        head,
        "|---" * (head.count("|") - 1) + "|",
    ]
    users = list(dict.fromkeys(u for b in present for u in summary[b]))
    for user in users:
        best, base = best_of.get(user), teleop_baseline(summary, user)
        if best is None or base is None:
            continue
        t, b = summary[base][user], summary[best][user]
        cells = [user, *([base] if both else []), best]
        cells += [
            _pair(t, b, "success", 100, 0),
            _pair(t, b, "time_to_goal_s"),
            _pair(t, b, "user_effort_s", 1.0, 2),
            _pair(t, b, "wrong_goal", 100, 0),
        ]
        if both:
            for name in present:
                s = summary[name].get(user)
                cells.append("-" if s is None else _baseline_cell(s))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Time to goal: mean over successful episodes only.", ""]
    return lines


def _baseline_cell(stats: dict) -> str:
    """``success %, time s`` of one baseline's means."""
    succ, t = stats["success"]["mean"], stats["time_to_goal_s"]["mean"]
    return f"{100 * succ:.0f}, {'-' if t != t else f'{t:.1f}'}"


def method_text(env) -> str:
    """The method paragraph; the control rate, candidates and success tolerances are
    read from the benchmark's (unwrapped) env."""
    return (
        f"JacoSharedAutonomy-v0, {env.n_goals} candidate objects, hidden goal, control at "
        f"{1.0 / env.control_dt:.0f} Hz; episode ends on the user's goal (success: "
        f"{100 * env.success_position_m:.0f} cm, "
        f"{math.degrees(env.success_orientation_rad):.0f} deg), another candidate "
        "(wrong goal) or the step limit (timeout). Same seeds for every policy (paired "
        "scenes and goals). NMPC: thesis formulation, N = 10, Ts = 0.1 s, one RTI per step; "
        "robot side: 'autonomous_fast' weights toward a pre-grasp funnel; teleoperation: "
        "the user's twist tracked with the 'position_fast' preset in mode 1 (it holds the "
        "orientation within 2 deg; the thesis position weights drift up to 9 deg near the "
        "joint-2 box) and the thesis 'orientation' weights in mode 2, goal-free hold "
        "pose; in a policy blend (alpha < 1) the user's half tracks the user's twist with "
        "no pose hold. Intent: max-ent Bayesian predictor (costs in seconds at joystick "
        "speed, belief clipped at 0.99; beta = 30/s, 8/s for hindsight, tuned on held-out "
        "seeds 1000-1024, never on the benchmark seeds). CIs: 95 % percentile bootstrap of "
        "the mean (2000 resamples); time to goal over successful episodes only. Timing "
        "columns: 'policy step' is the wall time of one predict() call (parsing, intent, "
        "arbitration, every NMPC call); 'NMPC RTI' is preparation + feedback of every NMPC "
        "call of the step (policy blending solves two NMPCs per step); 'NMPC fb' is the "
        "feedback (QP) part only, the latency after the state is measured."
    ) + _goal_source_text(env)


def _goal_source_text(env) -> str:
    """What the candidates are when they are perceived (empty for ground truth)."""
    source = getattr(getattr(env, "goal_source", None), "name", "ground_truth")
    if source == "ground_truth":
        return ""
    return (
        " Goals: perceived through the simulated D435 and the perception pipeline "
        f"(goal_source={source!r}), the camera calibrated once per worker; "
        "success, wrong goal and the errors are judged against the true objects."
    )


def _targets_section(checks: list[dict]) -> list[str]:
    lines = [
        "## Targets",
        "",
        "Per user, the targets are checked for the best arbitration: the one meeting the "
        "most targets, ties broken by success, then time to goal; it is compared with the "
        "stronger teleoperation baseline of that user (teleop or thesis_teleop where both "
        "ran: higher success, then shorter time to goal). Each target is judged on its "
        "point estimate; the 95 % CI resamples the seeds (paired cells stay paired; "
        "the policy and baseline stay those chosen).",
        "",
        "| user | policy | target | value | 95 % CI | met | missed by |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in checks:
        v = c["value"]
        val = f"{v:.3f}" if isinstance(v, float) else str(v)
        lines.append(
            f"| {c['user']} | {c['policy']} | {c['target']} | {val} | {format_ci(c)} | "
            f"{'yes' if c['met'] else 'NO'} | {c['miss']} |"
        )
    n_met = sum(c["met"] for c in checks)
    return [*lines, "", f"{n_met} of {len(checks)} targets met.", ""]


def _user_tables(summary: dict) -> list[str]:
    lines: list[str] = []
    users = list(dict.fromkeys(u for pol in summary.values() for u in pol))
    header = "| policy | " + " | ".join(TABLE_COLUMNS.values()) + " |"
    for user in users:
        lines += [f"## User `{user}`", "", header, "|---" * (len(TABLE_COLUMNS) + 1) + "|"]
        for pol, per_user in summary.items():
            if user in per_user:
                cells = [
                    format_stat(per_user[user][k], 100.0 if h.endswith("(%)") else 1.0)
                    for k, h in TABLE_COLUMNS.items()
                ]
                lines.append(f"| {pol} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


#: Columns of the safety table, pooled over users: metric -> header.
SAFETY_COLUMNS = {
    "any_violation": "episodes with a violation (%)",
    "violation_ground_steps": "ground steps",
    "violation_joint_steps": "joint-box steps",
    "violation_speed_steps": "speed steps",
    "touched_other_object": "touched another object (%)",
    "filter_intervention_share": "filter changed the action (% of steps)",
}


def safety_table(rows: list[dict]) -> list[str]:
    """One row per policy, pooled over its users and seeds: the share of episodes with
    a safety violation, the mean violation steps per episode by kind, the share of
    episodes in which the arm touched an object other than the goal (the mocap scene's
    stand-in for knocking it over) and the share of steps the safety filter changed
    (``-`` without the filter). Cells: mean [95 % CI]."""
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    header = "| policy | episodes | " + " | ".join(SAFETY_COLUMNS.values()) + " |"
    lines = [
        "## Safety per policy (all users pooled)",
        "",
        header,
        "|---" * (len(SAFETY_COLUMNS) + 2) + "|",
    ]
    for pol in policies:
        sel = [r for r in rows if r["policy"] == pol]
        cells = []
        for key, head in SAFETY_COLUMNS.items():
            if key == "any_violation":
                values = [float(r["violation_steps"] > 0) for r in sel]
            else:
                values = [float(r.get(key, math.nan)) for r in sel]
            cells.append(format_stat(mean_ci(values), 100.0 if "%" in head else 1.0))
        lines.append(f"| {pol} | {len(sel)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def report_markdown(
    summary: dict,
    checks: list[dict],
    meta: dict,
    descriptions: dict[str, str],
    method: str,
    rows: list[dict] | None = None,
) -> str:
    """The Markdown report: method, machine, command, targets, one table per user.
    ``meta`` holds ``command``, ``machine``, ``episodes``, ``seeds``, ``workers`` and
    ``wall_s``; ``descriptions`` maps policy names to one line each; ``rows`` (the
    episode rows) add the pooled safety table (:func:`safety_table`)."""
    lines = [
        "# Reaching benchmark: autonomous vs teleoperated vs assisted",
        "",
        f"Command: `{meta['command']}`  ",
        f"Machine: {meta['machine']}  ",
        f"Episodes per policy x user: {meta['episodes']} (seeds {meta['seeds']}), "
        f"{meta['workers']} workers, wall time {meta['wall_s']:.0f} s.",
        "",
        "## Method",
        "",
        method,
        "",
        "alpha is the user's share (thesis eq. 2.1): 1 = teleoperation, 0 = autonomous.",
        "",
        "| policy | description |",
        "|---|---|",
    ]
    for name in summary:
        lines.append(f"| {name} | {descriptions.get(name, 'learned policy (' + name + ')')} |")
    lines += ["", *_targets_section(checks), *headline_table(summary, checks)]
    if rows:
        lines += safety_table(rows)
    lines += _user_tables(summary)
    lines += [
        "Cells: mean [95 % CI]. Figures: `fig5_*.png` (thesis chapter 5 layout, goal-"
        "directed user, first seed), `belief_alpha_*.png`, `intent_accuracy.png`.",
        "",
    ]
    return "\n".join(lines)
