"""Figures of the reaching benchmark (matplotlib, Agg backend, PNG).

Thesis chapter 5 layout: 5-1 / 5-5 3-D EE trajectory with the occlusion cone, 5-2 EE
error, 5-3 / 5-7 joint positions and velocities, 5-4 / 5-6 EE velocity against its
reference, 5-5b EE height against the ground constraint, 5-8 feedback step time; the
command-step latency against the control rate; plus belief and alpha over time for the assisted
policies and intent-prediction accuracy against normalised time. Each ``fig_*``
function writes one PNG and returns its (closed) Figure, whose lines hold the data.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from policies.trace import INTENT_BINS, OCCLUSION_RADIUS_M, EpisodeTrace

_AXES = ("x", "y", "z")
#: Resolution of the PNG files (dots per inch).
DPI = 110


def _save(fig: Figure, path: Path, title: str | None = None) -> Figure:
    """Title, lay out, write ``path`` and close ``fig``; returns it."""
    if title is not None:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return fig


def _time(trace: EpisodeTrace, n: int) -> np.ndarray:
    return np.arange(n) * trace.dt_s


def _cone(ax, apex: np.ndarray, base: np.ndarray, radius_m: float) -> None:
    """Wireframe of the line-of-sight cone from ``apex`` to a disc at ``base``."""
    axis = base - apex
    length = float(np.linalg.norm(axis))
    if length <= 0:
        return
    axis /= length
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0, 2 * np.pi, 25)
    s = np.linspace(0, 1, 8)
    pp, ss = np.meshgrid(phi, s)
    pts = (
        apex[:, None, None]
        + (ss * length)[None] * axis[:, None, None]
        + (ss * radius_m)[None]
        * (np.cos(pp)[None] * e1[:, None, None] + np.sin(pp)[None] * e2[:, None, None])
    )
    ax.plot_wireframe(pts[0], pts[1], pts[2], color="tab:orange", alpha=0.3, linewidth=0.5)


def fig_trajectory(
    trace: EpisodeTrace, path: Path, title: str, radius_m: float = OCCLUSION_RADIUS_M
) -> Figure:
    """3-D EE trajectory, candidate goals and the occlusion cone (figs 5-1, 5-5)."""
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    p = trace.ee_pos
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:blue", label="EE")
    ax.scatter(*p[0], color="k", marker="o", label="start")
    goal = trace.goals[trace.final_true_goal]
    for i, g in enumerate(trace.goals):
        ax.scatter(
            *g[:3],
            color="tab:green" if i == trace.final_true_goal else "tab:gray",
            marker="*",
            s=80,
        )
    _cone(ax, trace.camera_pos, goal[:3], radius_m)
    ax.scatter(*trace.camera_pos, color="tab:orange", marker="^", label="camera")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def fig_ee_error(trace: EpisodeTrace, path: Path, title: str) -> Figure:
    """EE position error per axis and distance left to the goal (fig 5-2)."""
    goal = trace.goals[trace.final_true_goal]
    err = trace.ee_pos - goal[:3]
    t = _time(trace, len(err))
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.5))
    for i in range(3):
        a.plot(t, err[:, i] * 100, label=_AXES[i])
    a.set_xlabel("time (s)")
    a.set_ylabel("position error (cm)")
    a.legend()
    a.set_title("(a) EE position error")
    b.plot(t, np.linalg.norm(err, axis=1) * 100)
    b.axhline(1.0, color="gray", linestyle=":", label="1 cm")
    b.set_yscale("log")
    b.set_xlabel("time (s)")
    b.set_ylabel("distance to goal (cm)")
    b.legend()
    b.set_title("(b) distance left")
    return _save(fig, path, title)


def fig_joints(trace: EpisodeTrace, path: Path, title: str) -> Figure:
    """Joint positions and velocities (figs 5-3, 5-7)."""
    t = _time(trace, len(trace.qpos))
    tv = _time(trace, len(trace.qvel))
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.5))
    for j in range(6):
        a.plot(t, trace.qpos[:, j], label=f"joint {j + 1}")
        b.plot(tv, trace.qvel[:, j], label=f"joint {j + 1}")
    a.set_xlabel("time (s)")
    a.set_ylabel("position (rad)")
    a.set_title("(a) joint positions")
    b.set_xlabel("time (s)")
    b.set_ylabel("velocity (rad/s)")
    b.set_title("(b) joint velocities")
    b.legend(fontsize=7, ncol=2)
    return _save(fig, path, title)


def fig_ee_velocity(trace: EpisodeTrace, path: Path, title: str) -> Figure:
    """Measured EE linear velocity against the reference twist (figs 5-4, 5-6)."""
    v = trace.ee_twist[:, :3]
    ref = trace.reference_twist if trace.reference_twist is not None else trace.user_twist
    t, tr = _time(trace, len(v)), _time(trace, len(ref))
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(tr, ref[:, i], color="tab:red", label="reference")
        ax.plot(t, v[:, i], color="tab:blue", label="measured")
        ax.set_ylabel(f"v_{_AXES[i]} (m/s)")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time (s)")
    return _save(fig, path, title)


def fig_ee_height(trace: EpisodeTrace, path: Path, title: str, min_height_m: float) -> Figure:
    """EE height over time against the ground constraint (fig 5-5b)."""
    z = trace.ee_pos[:, 2]
    t = _time(trace, len(z))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, z, color="tab:blue", label="EE height")
    ax.axhline(min_height_m, color="tab:red", linestyle="--", label="ground constraint")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("z (m)")
    ax.legend(fontsize=7)
    return _save(fig, path, title)


def fig_latency(
    rates_hz, mean_s, max_s, path: Path, band_s: tuple[float, float] | None = None
) -> Figure:
    """Command-step latency (mean and worst case, ms) against the control rate, with
    an optional reported band (e.g. the thesis's 200-250 ms at 10 Hz)."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    r = np.asarray(rates_hz, dtype=float)
    ax.plot(r, np.asarray(mean_s) * 1e3, marker="o", label="mean over steps")
    ax.plot(r, np.asarray(max_s) * 1e3, marker="s", linestyle="--", label="worst step")
    if band_s is not None:
        ax.fill_between(
            [r.min() * 0.9, r.min() * 1.1],
            band_s[0] * 1e3,
            band_s[1] * 1e3,
            color="tab:gray",
            alpha=0.3,
            label="reported",
        )
    ax.set_xscale("log")
    ax.set_xlabel("control rate (Hz)")
    ax.set_ylabel("latency to 90 % of the commanded speed (ms)")
    ax.legend(fontsize=7)
    return _save(fig, path, "Command-step latency")


def fig_step_time(traces: dict[str, EpisodeTrace], path: Path) -> Figure:
    """NMPC feedback time per step for several policies (fig 5-8; all solves of a step
    summed, so policy blending shows two)."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for name, tr in traces.items():
        arr = tr.feedback_time_s if tr.feedback_time_s is not None else tr.solve_time_s
        if arr is None:
            continue
        ms = arr * 1e3
        ax.plot(_time(tr, len(ms)), ms, label=f"{name} (mean {ms.mean():.2f} ms)", linewidth=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("NMPC feedback time per step (ms)")
    ax.legend(fontsize=7)
    ax.set_title("Feedback step time")
    return _save(fig, path)


def fig_belief_alpha(trace: EpisodeTrace, path: Path, title: str) -> Figure | None:
    """Belief per goal (true goal bold) and alpha over time; None (nothing written)
    for a policy without intent inference."""
    if trace.belief is None:
        return None
    t = _time(trace, len(trace.belief))
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for g in range(trace.belief.shape[1]):
        true = g == trace.final_true_goal
        a.plot(
            t,
            trace.belief[:, g],
            linewidth=2.0 if true else 1.0,
            label=f"goal {g}" + (" (true)" if true else ""),
        )
    a.set_ylabel("belief")
    a.set_ylim(-0.02, 1.02)
    a.legend(fontsize=7)
    b.plot(t, trace.alpha, color="k")
    b.set_ylabel("alpha (user's share)")
    b.set_ylim(-0.02, 1.02)
    b.set_xlabel("time (s)")
    return _save(fig, path, title)


def fig_intent_accuracy(rows: list[dict], path: Path) -> Figure:
    """Intent-prediction accuracy against normalised time, per policy (all users)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    x = (np.arange(INTENT_BINS) + 0.5) / INTENT_BINS
    for pol in dict.fromkeys(r["policy"] for r in rows):
        sel = [r for r in rows if r["policy"] == pol]
        curve = np.array([[r[f"intent_acc_{b}"] for b in range(INTENT_BINS)] for r in sel])
        if not np.isfinite(curve).any():
            continue
        ax.plot(x, np.nanmean(curve, axis=0) * 100, marker="o", label=pol)
    ax.set_xlabel("normalised time t / T")
    ax.set_ylabel("predicted goal = true goal (%)")
    ax.set_ylim(0, 102)
    ax.legend(fontsize=7)
    return _save(fig, path)


def write_all(out: Path, traces: dict, rows: list[dict], user: str) -> list[Path]:
    """Every figure the benchmark writes; ``traces`` maps (policy, user) -> trace and
    ``user`` picks the traces of the thesis figures. Returns the paths written."""
    out = Path(out)
    written: list[Path] = []

    def go(fn, name, *a):
        path = out / name
        if fn(*a[:1], path, *a[1:]) is not None:
            written.append(path)

    auto, tele = traces.get(("autonomous", user)), traces.get(("teleop", user))
    if auto is not None:
        go(fig_trajectory, "fig5_1_trajectory_autonomous.png", auto, "Fig 5-1 autonomous reaching")
        go(fig_ee_error, "fig5_2_ee_error_autonomous.png", auto, "Fig 5-2 EE error, autonomous")
        go(fig_joints, "fig5_3_joints_autonomous.png", auto, "Fig 5-3 joints, autonomous")
        go(
            fig_ee_velocity,
            "fig5_4_ee_velocity_autonomous.png",
            auto,
            "Fig 5-4 EE velocity, autonomous (reference = user twist, weakly tracked)",
        )
    if tele is not None:
        go(fig_trajectory, "fig5_5_trajectory_teleop.png", tele, "Fig 5-5 teleoperated reaching")
        go(
            fig_ee_velocity,
            "fig5_6_ee_velocity_teleop.png",
            tele,
            "Fig 5-6 EE reference (user) vs measured velocity, teleoperation",
        )
        go(fig_joints, "fig5_7_joints_teleop.png", tele, "Fig 5-7 joints, teleoperation")
    timed = {p: tr for (p, u), tr in traces.items() if u == user}
    if timed:
        go(fig_step_time, "fig5_8_step_time.png", timed)
    for (p, u), tr in sorted(traces.items()):
        name = f"belief_alpha_{p}_{u}.png".replace(":", "_").replace("+", "_")
        go(fig_belief_alpha, name, tr, f"{p}, user {u}")
    if rows:
        go(fig_intent_accuracy, "intent_accuracy.png", rows)
    return written
