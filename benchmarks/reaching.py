"""Reaching benchmark: autonomous vs teleoperated vs assisted, for every simulated user.

Runs ``JacoSharedAutonomy-v0`` (three candidate objects, hidden goal) with each policy
and each user model in ``jaco_env.users.USER_MODELS``, the same seeds (so the same
scenes and goals) for every policy, and writes into ``--out``: per-episode CSV,
``summary.json`` (mean and 95 % bootstrap CI per policy x user x metric), ``report.md``
(tables, targets met or missed) and PNG figures (thesis figures 5-1 to 5-8, belief and
alpha over time, intent accuracy).

    python -m benchmarks.reaching --quick          # about a minute on 2 cores
    python -m benchmarks.reaching                  # about ten minutes on 2 cores
    python -m benchmarks.reaching --policy runs/x/model.zip --episodes 30 --out results
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks._machine import machine_info, machine_line
from benchmarks.metrics import EpisodeTrace, episode_metrics, mean_ci

#: Policies of the benchmark besides learned ones: name -> one-line description.
POLICIES = {
    "autonomous": "NMPC reaches the user's true goal (oracle), pre-grasp funnel",
    "teleop": "NMPC tracks the user's twist in the user's mode (no assistance)",
    "fixed": "policy blending, constant alpha = 0.5 toward the predicted goal",
    "ramp": "policy blending, Gopinath & Argall confidence ramp (defaults)",
    "predict_then_act": "teleoperation until p1 - p2 > 0.4, then autonomous",
    "hindsight": "HOP-style additive assistance: user twist + belief-weighted twist",
    "cost_blend": "alpha (confidence ramp) interpolates the NMPC weights",
}
#: Episodes per policy x user of the default run and of ``--quick``.
DEFAULT_EPISODES = 50
QUICK_EPISODES = 2
#: The assisted policies (the candidates for "best arbitration").
ARBITRATIONS = ("fixed", "ramp", "predict_then_act", "hindsight", "cost_blend")
#: Metrics shown in the report's tables.
TABLE_METRICS = (
    ("success", "success", 100.0, "%"),
    ("wrong_goal", "wrong goal", 100.0, "%"),
    ("time_to_goal_s", "time to goal", 1.0, "s"),
    ("user_effort_s", "effort", 1.0, "s"),
    ("mode_switches", "switches", 1.0, ""),
    ("agreement_cosine", "agree cos", 1.0, ""),
    ("intent_accuracy", "intent acc", 100.0, "%"),
    ("path_efficiency", "path eff", 1.0, ""),
    ("occlusion_share", "LOS blocked", 100.0, "%"),
    ("violation_steps", "viol. steps", 1.0, ""),
    ("policy_time_mean_ms", "policy step", 1.0, "ms"),
    ("solver_time_mean_ms", "NMPC RTI", 1.0, "ms"),
    ("feedback_time_mean_ms", "NMPC fb", 1.0, "ms"),
)
#: NMPC weight modes of joystick modes 1, 2, 3 for the user's side (see METHOD).
TELEOP_MODES = ("position_fast", "orientation", "fingers")
METHOD = (
    "JacoSharedAutonomy-v0, 3 candidate objects, hidden goal, control at 20 Hz; "
    "episode ends on the user's goal (success: 2 cm, 10 deg), another candidate "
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
)
#: Rationality beta (1/s) of the goal predictor per arbitration where it differs from
#: the PredictorConfig default, tuned on held-out seeds 1000-1024 (not the benchmark's).
PREDICTOR_BETA = {"hindsight": 8.0}


@dataclass
class Args:
    """Command-line arguments of the reaching benchmark."""

    quick: bool = False
    """About a minute: 2 episodes per policy x user."""
    episodes: int | None = None
    """Episodes per policy x user (default DEFAULT_EPISODES, --quick 2)."""
    seed: int = 0
    """First seed; episode i uses seed + i for every policy."""
    users: tuple[str, ...] = ()
    """User models (default: every model in USER_MODELS)."""
    policies: tuple[str, ...] = ()
    """Built-in policies to run (default: all of POLICIES)."""
    policy: tuple[str, ...] = ()
    """Learned policy checkpoints (SB3 .zip, DAgger .pt or a shipped name), loaded
    through policies.learned.load_policy; repeatable. Default: the shipped
    ``dagger_reach`` (unless ``--no-learned``)."""
    max_steps: int = 400
    """Step limit of an episode (20 s at 20 Hz)."""
    workers: int = 0
    """Worker processes (0: one per CPU core)."""
    out: str = "results/reaching"
    """Output directory."""
    plots: bool = True
    """Write the PNG figures."""


def parse_args(argv: list[str] | None = None) -> Args:
    """The command line as :class:`Args`."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="about a minute: 2 episodes each")
    p.add_argument("--episodes", type=int, default=None, help="episodes per policy x user")
    p.add_argument("--seed", type=int, default=0, help="first seed (episode i: seed + i)")
    p.add_argument("--users", nargs="+", default=[], help="user models (default: all)")
    p.add_argument(
        "--policies", nargs="+", default=[], help=f"built-in policies: {', '.join(POLICIES)}"
    )
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="PATH",
        help="learned checkpoint (.zip/.pt or a shipped name) via "
        "policies.learned.load_policy; repeatable (default: the shipped dagger_reach)",
    )
    p.add_argument("--no-learned", action="store_true", help="do not add the shipped dagger_reach")
    p.add_argument("--max-steps", type=int, default=400, help="step limit of an episode")
    p.add_argument("--workers", type=int, default=0, help="processes (0: one per core)")
    p.add_argument("--out", default="results/reaching", help="output directory")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    a = p.parse_args(argv)
    from jaco_env.users import USER_MODELS

    bad = [x for x in a.policies if x not in POLICIES]
    if bad:
        p.error(f"unknown policy {bad[0]!r}; choose from {', '.join(POLICIES)}")
    learned = tuple(a.policy)
    if not learned and not a.no_learned:
        from policies.learned import SHIPPED_CHECKPOINTS, shipped_checkpoint

        learned = tuple(n for n in SHIPPED_CHECKPOINTS if shipped_checkpoint(n).exists())
    return Args(
        quick=a.quick,
        episodes=a.episodes,
        seed=a.seed,
        users=tuple(a.users) or USER_MODELS,
        policies=tuple(a.policies) or tuple(POLICIES),
        policy=learned,
        max_steps=a.max_steps,
        workers=a.workers,
        out=a.out,
        plots=not a.no_plots,
    )


# -- workers ---------------------------------------------------------------------------

_CACHE: dict = {}


def _learned_name(path: str) -> str:
    """Table name of a learned policy: the file stem, or the run directory for the
    generic stems training scripts write (``runs/<run>/model.zip``)."""
    p = Path(path)
    stem = p.stem
    if stem in ("model", "policy", "best_model") and p.parent.name:
        stem = p.parent.name
    return "learned:" + stem


class LearnedAdapter:
    """A learned policy on the benchmark's env: one trained on ``JacoReach-v0`` gets
    the oracle goal (``reveal_goal``) as ``desired_goal`` and the EE pose as
    ``achieved_goal``; others get the observation unchanged."""

    def __init__(self, policy):
        self.policy = policy
        meta = getattr(policy, "meta", {}) or {}
        self.oracle = meta.get("env_id") == "JacoReach-v0"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if self.oracle:
            from jaco_env.robot import STATE_LAYOUT as L

            robot = observation["observation"]
            observation = {
                "observation": robot,
                "achieved_goal": robot[L["ee_pos"].start : L["ee_quat"].stop],
                "desired_goal": observation["desired_goal"],
            }
        return self.policy.predict(observation, state, episode_start, deterministic)


def _make_policy(name: str, paths: dict[str, str]):
    """Build a policy by benchmark name (one NMPC per policy)."""
    from policies import blending as bl
    from policies.nmpc_expert import NMPCConfig, NMPCExpert

    if name in paths:
        from policies.learned import load_policy

        return LearnedAdapter(load_policy(paths[name]))
    expert = NMPCExpert(NMPCConfig(joystick_modes=TELEOP_MODES))
    if name == "autonomous":
        return bl.AutonomousPolicy(expert)
    if name == "teleop":
        return bl.NMPCTeleopPolicy(expert)
    arbitration = {
        "fixed": bl.FixedAlpha(0.5),
        "ramp": bl.ConfidenceRamp(),
        "predict_then_act": bl.PredictThenAct(),
        "hindsight": bl.HindsightAssist(),
        "cost_blend": bl.CostBlending(),
    }[name]
    predictor = None
    if name in PREDICTOR_BETA:
        predictor = bl.GoalPredictor(bl.PredictorConfig(rationality_per_s=PREDICTOR_BETA[name]))
    return bl.SharedAutonomyPolicy(expert, arbitration, predictor)


def _get(kind: str, key, factory):
    store = _CACHE.setdefault(kind, {})
    if key not in store:
        store[key] = factory()
    return store[key]


def run_episode(policy_name: str, user: str, seed: int, max_steps: int, paths: dict[str, str]):
    """Run one episode; returns ``(metrics dict, EpisodeTrace)``."""
    import gymnasium as gym

    import jaco_env  # noqa: F401  (registers the environments)
    from policies.blending import SharedAutonomyPolicy

    policy = _get("policy", policy_name, lambda: _make_policy(policy_name, paths))
    oracle = policy_name == "autonomous" or getattr(policy, "oracle", False)
    env = _get(
        "env",
        (user, oracle, max_steps),
        lambda: gym.make(
            "JacoSharedAutonomy-v0", user=user, reveal_goal=oracle, max_episode_steps=max_steps
        ),
    )
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    rows: dict[str, list] = {k: [] for k in ("qpos", "twist_user", "axes", "mode", "switch")}
    rows.update({k: [] for k in ("action", "goal", "t_solve", "t_fb", "t_policy", "viol")})
    ee_pos, ee_quat, ee_twist, qvel = [], [], [], []
    start = True
    switch_prev = info["user_switch_time_s"]
    from jaco_env.robot import STATE_LAYOUT as L
    from jaco_env.users.joystick import COMMAND_LAYOUT as C

    while True:
        state, cmd = obs["observation"], obs["user_command"]
        t0 = time.perf_counter()
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        wall = time.perf_counter() - t0
        start = False
        t_solve = getattr(policy, "last_solve_time_s", None)
        t_fb = getattr(policy, "last_feedback_time_s", None)
        if isinstance(policy, SharedAutonomyPolicy):
            t_solve = policy.history[-1].solve_time_s
            t_fb = policy.history[-1].feedback_time_s
        rows["qpos"].append(state[L["qpos"]].copy())
        ee_pos.append(state[L["ee_pos"]].copy())
        ee_quat.append(state[L["ee_quat"]].copy())
        ee_twist.append(state[L["ee_twist"]].copy())
        qvel.append(state[L["qvel"]].copy())
        rows["twist_user"].append(cmd[C["twist"]].copy())
        rows["axes"].append(cmd[C["axes"]].copy())
        rows["mode"].append(int(np.argmax(cmd[C["mode_one_hot"]])) + 1)
        rows["action"].append(np.asarray(action, dtype=float).reshape(-1)[:7])
        rows["goal"].append(info["true_goal_index"])
        rows["t_solve"].append(t_solve)
        rows["t_fb"].append(t_fb)
        rows["t_policy"].append(wall)
        obs, _, terminated, truncated, info = env.step(action)
        rows["switch"].append(info["user_switch_time_s"] > switch_prev + 1e-12)
        switch_prev = info["user_switch_time_s"]
        rows["viol"].append(
            (info["violation_ground"], info["violation_joint_limits"], info["violation_speed"])
        )
        if terminated or truncated:
            break
    state = obs["observation"]
    ee_pos.append(state[L["ee_pos"]].copy())
    ee_quat.append(state[L["ee_quat"]].copy())
    ee_twist.append(state[L["ee_twist"]].copy())
    qvel.append(state[L["qvel"]].copy())
    sa = policy if isinstance(policy, SharedAutonomyPolicy) else None
    trace = EpisodeTrace(
        dt_s=base.control_dt,
        qpos=np.array(rows["qpos"]),
        ee_pos=np.array(ee_pos),
        ee_quat=np.array(ee_quat),
        ee_twist=np.array(ee_twist),
        qvel=np.array(qvel),
        action=np.array(rows["action"]),
        user_twist=np.array(rows["twist_user"]),
        user_axes=np.array(rows["axes"]),
        user_mode=np.array(rows["mode"]),
        user_switching=np.array(rows["switch"], dtype=bool),
        goals=np.asarray(obs["candidate_goals"], dtype=float).reshape(-1, 7),
        true_goal=np.array(rows["goal"]),
        violations=np.array(rows["viol"], dtype=bool).reshape(-1, 3),
        camera_pos=base.robot.camera_pose()[0],
        success=bool(info["is_success"]),
        wrong_goal=bool(info["is_wrong_goal"]),
        final_true_goal=int(info["true_goal_index"]),
        predicted_goal=None if sa is None else np.array([h.predicted_goal for h in sa.history]),
        belief=None if sa is None else np.array([h.belief for h in sa.history]),
        alpha=None if sa is None else np.array([h.alpha for h in sa.history]),
        reference_twist=(
            np.array(rows["twist_user"])
            if sa is None
            else np.array([h.reference_twist for h in sa.history])
        ),
        solve_time_s=_times(rows["t_solve"]),
        feedback_time_s=_times(rows["t_fb"]),
        policy_time_s=np.array(rows["t_policy"], dtype=float),
    )
    return episode_metrics(trace), trace


def _times(values: list) -> np.ndarray | None:
    """Per-step times as an array, or None for a policy without an NMPC."""
    return None if not values or values[0] is None else np.array(values, dtype=float)


def _task(job):
    policy_name, user, seed, max_steps, paths, keep = job
    metrics, trace = run_episode(policy_name, user, seed, max_steps, paths)
    return policy_name, user, seed, metrics, (trace if keep else None)


# -- summary and report ----------------------------------------------------------------


def summarise(rows: list[dict]) -> dict:
    """``{policy: {user: {metric: mean_ci}}}`` over the episode rows."""
    out: dict = {}
    keys = [k for k in rows[0] if k not in ("policy", "user", "seed")]
    for pol in dict.fromkeys(r["policy"] for r in rows):
        out[pol] = {}
        for user in dict.fromkeys(r["user"] for r in rows):
            sel = [r for r in rows if r["policy"] == pol and r["user"] == user]
            if sel:
                out[pol][user] = {k: mean_ci([r[k] for r in sel]) for k in keys}
    return out


def _targets_for(summary: dict, user: str, policy: str, limit_s: float) -> list[dict]:
    """The issue's per-user targets of one assisted policy against teleoperation. When
    teleoperation never succeeds its time to goal is censored at the episode limit
    ``limit_s``, so the time gain is a lower bound."""
    s, t = summary[policy][user], summary["teleop"][user]
    succ, succ_t = s["success"]["mean"], t["success"]["mean"]
    time_b, time_t = s["time_to_goal_s"]["mean"], t["time_to_goal_s"]["mean"]
    if time_t != time_t:  # teleop never reached the goal: censored at the limit
        time_t = limit_s
    eff_b, eff_t = s["user_effort_s"]["mean"], t["user_effort_s"]["mean"]
    wrong = s["wrong_goal"]["mean"]
    time_gain = 1.0 - time_b / time_t if time_t and time_t == time_t else math.nan
    eff_gain = 1.0 - eff_b / eff_t if eff_t else math.nan
    rows = [
        (
            "beats teleop on success",
            succ - succ_t,
            0.0,
            succ > succ_t or (succ == succ_t == 1.0),
            f"{100 * (succ_t - succ):.1f} points below teleop",
        ),
        (
            "beats teleop on time to goal",
            time_gain,
            0.0,
            time_gain > 0,
            f"{-100 * time_gain:.1f} % slower",
        ),
        (
            "wrong goal <= 5 %",
            wrong,
            0.05,
            wrong <= 0.05,
            f"{100 * (wrong - 0.05):.1f} points over",
        ),
        ("success >= 95 %", succ, 0.95, succ >= 0.95, f"{100 * (0.95 - succ):.1f} points short"),
        (
            "time to goal >= 40 % shorter",
            time_gain,
            0.4,
            time_gain >= 0.4,
            f"{100 * (0.4 - time_gain):.1f} points short ({100 * time_gain:.1f} %)",
        ),
        (
            "user effort >= 50 % lower",
            eff_gain,
            0.5,
            eff_gain >= 0.5,
            f"{100 * (0.5 - eff_gain):.1f} points short ({100 * eff_gain:.1f} %)",
        ),
    ]
    return [
        {
            "user": user,
            "policy": policy,
            "target": target,
            "value": value,
            "threshold": threshold,
            "met": bool(met),
            "miss": "" if met else miss,
        }
        for target, value, threshold, met, miss in rows
    ]


def best_arbitration(summary: dict, user: str, candidates, limit_s: float = math.inf) -> str | None:
    """The assisted policy meeting the most of the issue's targets for ``user``; ties
    broken by higher success, then shorter time to goal. The rule is fixed before the
    results are seen and printed in the report."""
    cands = [c for c in candidates if c in summary and user in summary[c]]
    if not cands or "teleop" not in summary:
        return None

    def key(c):
        s = summary[c][user]
        t = s["time_to_goal_s"]["mean"]
        n_met = sum(row["met"] for row in _targets_for(summary, user, c, limit_s))
        return (n_met, s["success"]["mean"], -(t if t == t else 1e9))

    return max(cands, key=key)


def check_targets(summary: dict, users, candidates, limit_s: float = math.inf) -> list[dict]:
    """Every target of the issue: value, threshold, met, and the margin; per user for
    the best arbitration (:func:`best_arbitration`)."""
    checks: list[dict] = []
    if "autonomous" in summary:
        med = [summary["autonomous"][u]["time_to_goal_s"]["median"] for u in users]
        med = [m for m in med if m == m]
        value = float(np.median(med)) if med else math.nan
        checks.append(
            {
                "user": "all",
                "policy": "autonomous",
                "target": "median time to goal <= 4 s",
                "value": value,
                "threshold": 4.0,
                "met": bool(value <= 4.0),
                "miss": "" if value <= 4.0 else f"{value - 4.0:.2f} s too slow",
            }
        )
    if "teleop" not in summary:
        return checks
    for user in users:
        best = best_arbitration(summary, user, candidates, limit_s)
        if best is not None:
            checks.extend(_targets_for(summary, user, best, limit_s))
    return checks


def _fmt(stat: dict, scale: float) -> str:
    m = stat["mean"]
    if m != m:
        return "-"
    lo, hi = stat["lo"] * scale, stat["hi"] * scale
    digits = 0 if scale == 100.0 else (2 if abs(m * scale) < 10 else 1)
    return f"{m * scale:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def headline_table(summary: dict, checks: list[dict]) -> list[str]:
    """Markdown lines: per user, teleoperation against the best arbitration (the
    policy the target checks chose for that user)."""
    best_of = {c["user"]: c["policy"] for c in checks if c["user"] != "all"}
    if "teleop" not in summary:
        return []
    lines = [
        "## Headline: teleoperation vs the best arbitration",
        "",
        "| user | best | success (%) teleop -> best | time to goal (s) | effort (s) "
        "| wrong goal (%) |",
        "|---|---|---|---|---|---|",
    ]
    for user, t in summary["teleop"].items():
        best = best_of.get(user)
        if best is None:
            continue
        b = summary[best][user]

        def pair(key, scale=1.0, digits=1, t=t, b=b):
            x, y = t[key]["mean"] * scale, b[key]["mean"] * scale
            fx = "-" if x != x else f"{x:.{digits}f}"
            fy = "-" if y != y else f"{y:.{digits}f}"
            return f"{fx} -> {fy}"

        lines.append(
            f"| {user} | {best} | {pair('success', 100, 0)} | {pair('time_to_goal_s')} | "
            f"{pair('user_effort_s', 1.0, 2)} | {pair('wrong_goal', 100, 0)} |"
        )
    lines += ["", "Time to goal: mean over successful episodes only.", ""]
    return lines


def write_report(path: Path, summary: dict, checks: list[dict], meta: dict) -> None:
    """Markdown report: method, machine, command, targets, one table per user."""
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
        METHOD,
        "",
        "alpha is the user's share (thesis eq. 2.1): 1 = teleoperation, 0 = autonomous.",
        "",
        "| policy | description |",
        "|---|---|",
    ]
    for name in summary:
        lines.append(f"| {name} | {POLICIES.get(name, 'learned policy (' + name + ')')} |")
    lines += [
        "",
        "## Targets",
        "",
        "Per user, the targets are checked for the best arbitration: the one meeting the "
        "most targets, ties broken by success, then time to goal.",
        "",
        "| user | policy | target | value | met | missed by |",
    ]
    lines.append("|---|---|---|---|---|---|")
    for c in checks:
        v = c["value"]
        val = f"{v:.3f}" if isinstance(v, float) else str(v)
        lines.append(
            f"| {c['user']} | {c['policy']} | {c['target']} | {val} | "
            f"{'yes' if c['met'] else 'NO'} | {c['miss']} |"
        )
    n_met = sum(c["met"] for c in checks)
    lines += ["", f"{n_met} of {len(checks)} targets met.", ""]
    lines += headline_table(summary, checks)
    users = list(dict.fromkeys(u for pol in summary.values() for u in pol))
    header = "| policy | " + " | ".join(
        f"{label}" + (f" ({unit})" if unit else "") for _, label, _, unit in TABLE_METRICS
    )
    for user in users:
        lines += [f"## User `{user}`", "", header + " |"]
        lines.append("|---" * (len(TABLE_METRICS) + 1) + "|")
        for pol, per_user in summary.items():
            if user not in per_user:
                continue
            s = per_user[user]
            cells = [_fmt(s[k], scale) for k, _, scale, _ in TABLE_METRICS]
            lines.append(f"| {pol} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "Cells: mean [95 % CI]. Figures: `fig5_*.png` (thesis chapter 5 layout, goal-"
        "directed user, first seed), `belief_alpha_*.png`, `intent_accuracy.png`.",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")


# -- main ------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark; returns the summary dict."""
    import sys

    args = parse_args(argv)
    episodes = args.episodes
    if episodes is None:
        episodes = QUICK_EPISODES if args.quick else DEFAULT_EPISODES
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {_learned_name(p): str(p) for p in args.policy}
    names = list(args.policies) + list(paths)
    seeds = [args.seed + i for i in range(episodes)]
    plot_user = "goal_directed" if "goal_directed" in args.users else args.users[0]
    jobs = [
        (pol, user, s, args.max_steps, paths, s == seeds[0] and user in (plot_user, "noisy"))
        for s in seeds
        for user in args.users
        for pol in names
    ]
    workers = args.workers or os.cpu_count() or 1
    print(
        f"reaching benchmark: {len(names)} policies x {len(args.users)} users x "
        f"{episodes} episodes on {machine_line()}"
    )
    t0 = time.perf_counter()
    results = []
    if workers > 1:
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        with ctx.Pool(workers) as pool:
            for r in tqdm(pool.imap_unordered(_task, jobs), total=len(jobs), desc="episodes"):
                results.append(r)
    else:
        for job in tqdm(jobs, desc="episodes"):
            results.append(_task(job))
    wall = time.perf_counter() - t0
    order = {n: i for i, n in enumerate(names)}
    uorder = {u: i for i, u in enumerate(args.users)}
    results.sort(key=lambda r: (order[r[0]], uorder[r[1]], r[2]))
    rows = [{"policy": p, "user": u, "seed": s, **m} for p, u, s, m, _ in results]
    with open(out / "episodes.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = summarise(rows)
    oracle_learned = {n for n in paths if _make_policy(n, paths).oracle}
    candidates = [n for n in names if n in ARBITRATIONS or (n in paths and n not in oracle_learned)]
    for n in paths:
        kind = "oracle goal, trained on JacoReach-v0" if n in oracle_learned else "hidden goal"
        POLICIES.setdefault(n, f"learned policy {paths[n]} ({kind})")
    checks = check_targets(summary, args.users, candidates, args.max_steps * 0.05)
    command = "python -m benchmarks.reaching" + (" " + " ".join(argv) if argv else "")
    if argv is None:
        command = "python -m benchmarks.reaching " + " ".join(sys.argv[1:])
    meta = {
        "command": command.strip(),
        "machine": machine_line(),
        "episodes": episodes,
        "seeds": f"{seeds[0]}..{seeds[-1]}",
        "workers": workers,
        "wall_s": wall,
        "candidates": candidates,
    }
    doc = {
        "method": METHOD,
        "machine": machine_info(),
        "args": asdict(args),
        "meta": meta,
        "policies": {n: POLICIES.get(n, paths.get(n, "")) for n in names},
        "targets": checks,
        "results": summary,
    }
    (out / "summary.json").write_text(json.dumps(doc, indent=1, allow_nan=True), encoding="utf-8")
    write_report(out / "report.md", summary, checks, meta)
    if args.plots:
        from benchmarks import plots

        traces = {(p, u): tr for p, u, _, _, tr in results if tr is not None}
        plots.write_all(out, traces, rows, plot_user)
    met = sum(c["met"] for c in checks)
    print(
        f"wrote {out}/episodes.csv, summary.json, report.md ({met}/{len(checks)} targets "
        f"met) in {wall:.0f} s"
    )
    return doc


if __name__ == "__main__":
    main()
