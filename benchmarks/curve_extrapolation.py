"""Where a learning curve would cross its goal: a trend fitted to the last points of an
``eval.csv`` (``benchmarks._goal_eval.EvalCallback``), extrapolated to the goal.

- Success: a straight line through the last ``--tail`` points (least squares), solved
  for ``--target``; only once the tail has a success, and only for a rising line.
- Final errors (position and, where the curve has it, orientation): a straight line
  through the logarithm of the last ``--tail`` points (an exponential decay), solved for
  the thresholds of the task (``--position-m``, ``--orientation-deg``). A mean error
  under the threshold is necessary for the success rule, not sufficient: the estimate is
  a lower bound of the steps to success.

    python -m benchmarks.curve_extrapolation --eval-csv runs/<run>/eval.csv
    python -m benchmarks.curve_extrapolation --eval-csv runs/<run>/eval.csv --png curve.png

Prints one line per quantity (the last value, the fitted trend, the step where it
crosses or why there is none) and, with ``--png``, plots the curve and the trends.
These are extrapolations of a few points of one run: a guide to a budget, not a result.
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks._args import parse_args

#: A trend that changes its quantity (or its logarithm) by less than this over the tail
#: is flat: rounding, not a trend.
_FLAT = 1e-9


@dataclass(frozen=True)
class Args:
    eval_csv: str = ""
    """The curve (an ``eval.csv`` with ``env_steps``, ``success_rate``,
    ``final_distance_m`` and, optionally, ``final_orientation_rad``)."""
    target: float = 0.8
    """Success rate the extrapolation solves for."""
    tail: int = 6
    """Points of the curve the trends are fitted to (the last ones)."""
    position_m: float = 0.01
    """Position threshold of the task's success rule (m)."""
    orientation_deg: float = 3.0
    """Orientation threshold of the task's success rule (deg)."""
    png: str | None = None
    """Also plot the curve and the trends here."""


@dataclass(frozen=True)
class Crossing:
    """One quantity's trend and where it crosses its goal."""

    name: str
    last: float
    """The curve's last value."""
    slope_per_step: float
    """Of the fitted line (of the value, or of its logarithm)."""
    crossing_steps: float | None
    """Env steps at which the trend reaches the goal (None: it does not, ``why``)."""
    why: str = ""


def read_curve(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of an ``eval.csv`` as float arrays.

    Raises:
        ValueError: no such file, no rows, or no ``env_steps`` column (naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "env_steps" not in rows[0]:
        raise ValueError(f"{path}: no eval rows with an env_steps column")
    return {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in rows[0]}


def success_crossing(steps: np.ndarray, success: np.ndarray, target: float, tail: int) -> Crossing:
    """Linear trend of the last ``tail`` success rates, solved for ``target``."""
    s, y = steps[-tail:], success[-tail:]
    if y[-1] >= target:
        return Crossing("success", float(y[-1]), 0.0, float(s[-1]), "already there")
    if not np.any(y > 0):
        return Crossing("success", float(y[-1]), 0.0, None, "no success in the tail: no trend")
    slope, icept = np.polyfit(s, y, 1)
    if slope * (s[-1] - s[0]) <= _FLAT:
        return Crossing("success", float(y[-1]), float(slope), None, "the trend does not rise")
    return Crossing("success", float(y[-1]), float(slope), float((target - icept) / slope))


def decay_crossing(
    name: str, steps: np.ndarray, error: np.ndarray, threshold: float, tail: int
) -> Crossing:
    """Exponential trend (a line through the logarithm) of the last ``tail`` errors,
    solved for ``threshold``."""
    s, y = steps[-tail:], error[-tail:]
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return Crossing(name, float(y[-1]), 0.0, None, "fewer than two finite points")
    if y[ok][-1] <= threshold:
        return Crossing(name, float(y[ok][-1]), 0.0, float(s[ok][-1]), "already there")
    slope, icept = np.polyfit(s[ok], np.log(y[ok]), 1)
    if slope * (s[ok][-1] - s[ok][0]) >= -_FLAT:
        return Crossing(name, float(y[ok][-1]), float(slope), None, "the trend does not fall")
    return Crossing(
        name, float(y[ok][-1]), float(slope), float((math.log(threshold) - icept) / slope)
    )


def crossings(curve: dict[str, np.ndarray], args: Args) -> list[Crossing]:
    """Success, position and (if the curve has it) orientation crossings."""
    if args.tail < 2:
        raise ValueError(f"--tail must be at least 2, got {args.tail}")
    steps = curve["env_steps"]
    out = [
        success_crossing(steps, curve["success_rate"], args.target, args.tail),
        decay_crossing("position_m", steps, curve["final_distance_m"], args.position_m, args.tail),
    ]
    if "final_orientation_rad" in curve and np.isfinite(curve["final_orientation_rad"]).any():
        out.append(
            decay_crossing(
                "orientation_rad",
                steps,
                curve["final_orientation_rad"],
                math.radians(args.orientation_deg),
                args.tail,
            )
        )
    return out


def describe(c: Crossing) -> str:
    """One line for a crossing."""
    if c.crossing_steps is None:
        where = c.why
    else:
        where = f"crosses at {c.crossing_steps:,.0f} steps" + (f" ({c.why})" if c.why else "")
    return f"{c.name}: last {c.last:.4g}, trend {c.slope_per_step:.3g}/step, {where}"


def plot(curve: dict[str, np.ndarray], found: list[Crossing], args: Args, png: Path) -> None:
    """The curve and the fitted trends, out to the furthest crossing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = curve["env_steps"]
    ends = [c.crossing_steps for c in found if c.crossing_steps is not None] + [steps[-1]]
    far = np.linspace(steps[-args.tail], min(max(ends), 20 * steps[-1]), 100)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax1.plot(steps, curve["success_rate"], "o-", label="success")
    ax1.axhline(args.target, color="grey", ls=":", label=f"target {args.target:.2f}")
    succ = found[0]
    if succ.slope_per_step > 0:
        y0 = curve["success_rate"][-args.tail :]
        s0 = steps[-args.tail :]
        b, a = np.polyfit(s0, y0, 1)
        ax1.plot(far, a + b * far, "--", label="linear trend")
    ax1.set_xlabel("env steps")
    ax1.set_ylabel("held-out success")
    ax1.legend()
    until = {c.name: c.crossing_steps for c in found}
    for key, name, scale, label, thr, color in (
        ("final_distance_m", "position_m", 100.0, "position (cm)", args.position_m * 100, "C0"),
        (
            "final_orientation_rad",
            "orientation_rad",
            180 / math.pi,
            "orientation (deg)",
            args.orientation_deg,
            "C1",
        ),
    ):
        if key not in curve or not np.isfinite(curve[key]).any():
            continue
        y = curve[key] * scale
        ax2.semilogy(steps, y, "o-", color=color, label=label)
        ax2.axhline(thr, color=color, ls=":", lw=0.8)
        s0, y0 = steps[-args.tail :], y[-args.tail :]
        ok = np.isfinite(y0) & (y0 > 0)
        if ok.sum() >= 2:
            b, a = np.polyfit(s0[ok], np.log(y0[ok]), 1)
            if b < 0:  # the trend up to its crossing
                end = until.get(name) or far[-1]
                ax2.semilogy(far[far <= end], np.exp(a + b * far[far <= end]), "--", color=color)
    ax2.set_xlabel("env steps")
    ax2.set_ylabel("mean final error (dotted: thresholds)")
    ax2.legend()
    for ax in (ax1, ax2):
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(Args, argv)
    try:
        curve = read_curve(args.eval_csv)
        found = crossings(curve, args)
    except ValueError as exc:
        raise SystemExit(str(exc)) from exc
    print(f"{args.eval_csv}: {len(curve['env_steps'])} points, trends on the last {args.tail}")
    for c in found:
        print(describe(c))
    if args.png:
        plot(curve, found, args, Path(args.png))
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
