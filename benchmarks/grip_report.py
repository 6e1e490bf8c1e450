"""Summary and report of ``benchmarks.grip_hold`` (which runs the episodes): the
per-kind counts and slip statistics, the Markdown table and ``report.md``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _finite(values) -> list[float]:
    return [float(v) for v in values if not math.isnan(float(v))]


def _stat(values, fn) -> float:
    v = _finite(values)
    return float(fn(v)) if v else math.nan


def summarise_kind(rows: list[dict]) -> dict[str, Any]:
    """Counts and slip statistics of one kind's rows (slip over every lifted episode: to
    the end of the hold, or to the fall)."""
    lifted = [r for r in rows if r["lifted"]]
    carried = [r for r in rows if r["carried"]]
    return {
        "episodes": len(rows),
        "lifted": len(lifted),
        "held": sum(r["held"] for r in rows),
        "fell_at_s": sorted(_finite(r["fell_at_s"] for r in rows)),
        "slip_mm_median": _stat((r["slip_mm"] for r in lifted), np.median),
        "slip_mm_max": _stat((r["slip_mm"] for r in lifted), max),
        "slip_rate_mm_s_median": _stat((r["slip_rate_mm_s"] for r in lifted), np.median),
        "slip_rate_mm_s_max": _stat((r["slip_rate_mm_s"] for r in lifted), max),
        "slip_approach_mm_median": _stat((r["slip_approach_mm"] for r in lifted), np.median),
        "carried": len(carried),
        "fell_during_carry": sum(r["fell_during_carry"] for r in carried),
        "carry_hit": sum(r["carry_hit"] for r in carried),
        "carry_slip_mm_max": _stat((r["carry_slip_mm"] for r in carried), max),
        "carry_peak_speed_mps_median": _stat(
            (r["carry_peak_speed_mps"] for r in carried), np.median
        ),
    }


def all_kept(k: dict) -> bool:
    """Every episode of a kind lifted, held through the hold, carried and kept."""
    n = k["episodes"]
    return k["held"] == n and k["carried"] == n and k["fell_during_carry"] == 0


HEADER = (
    "| kind | lifted | held | slip mm (median / max) | slip rate mm/s (median / max) "
    "| approach slip mm (median) | carried | fell in carry | carry hits "
    "| carry slip mm (max) | carry peak m/s |"
)


def table_rows(per_kind: dict[str, dict]) -> list[str]:
    """The per-kind table (Markdown)."""
    lines = [HEADER, "|---|---|---|---|---|---|---|---|---|---|---|"]
    for kind, k in per_kind.items():
        n = k["episodes"]
        lines.append(
            f"| {kind} | {k['lifted']}/{n} | {k['held']}/{n} | "
            f"{k['slip_mm_median']:.2f} / {k['slip_mm_max']:.2f} | "
            f"{k['slip_rate_mm_s_median']:.4f} / {k['slip_rate_mm_s_max']:.4f} | "
            f"{k['slip_approach_mm_median']:+.2f} | {k['carried']}/{n} | "
            f"{k['fell_during_carry']} | {k['carry_hit']} | {k['carry_slip_mm_max']:.2f} | "
            f"{k['carry_peak_speed_mps_median']:.3f} |"
        )
    return lines


def method_line(doc: dict) -> str:
    """One paragraph: what was run."""
    m, c, env_id = doc["meta"], doc["config"], doc["method"]["env_id"]
    return (
        f"Method: {env_id} ({c['n_objects']} object(s) on the table, the goal forced to each "
        f"kind), PickUpExpert until the lift (is_success: 0.10 m held 1 s), then the arm "
        f"still for {c['hold_s']:g} s of simulated time (grip: {c['grip']}), then a "
        f"{c['carry_m']:g} m sideways carry and back at {c['carry_speed_mps']:g} m/s "
        f"({c['carry_accel_mps2']:g} m/s^2) and {c['settle_s']:g} s still; "
        f"{m['episodes']} episodes per kind, seeds {m['seeds']}; {m['workers']} worker(s), "
        f"wall time {m['wall_s']:.0f} s."
    )


def report_markdown(doc: dict) -> str:
    """``report.md``."""
    m = doc["meta"]
    lines = [
        "# Grip hold: does the lifted object stay in the hand?",
        "",
        f"Command: `{m['command']}`  ",
        f"Machine: {m['machine']}  ",
        method_line(doc),
        "",
        f"**{m['all_held_kinds']} of {len(doc['per_kind'])} kinds kept in every episode, "
        f"hold and carry.**",
        "",
        *table_rows(doc["per_kind"]),
        "",
        "Held: grasped (thumb and another finger on the object) at every step of the hold. "
        "Slip: the object's displacement in the EE frame over the hold (to the fall for a "
        "dropped one), over every lifted episode; rate = slip / time held; approach: + out "
        "of the hand. Fell in carry: the grasp lost during the carry or the settle after "
        "it; carry hits: the arm or the object touched another object; carry slip: the "
        "displacement in the EE frame over the carry and the settle.",
    ]
    falls = {k: v["fell_at_s"] for k, v in doc["per_kind"].items() if v["fell_at_s"]}
    if falls:
        lines += ["", "Falls during the hold (s after the lift):", ""]
        lines += [f"- {k}: {', '.join(f'{t:.1f}' for t in v)}" for k, v in falls.items()]
    return "\n".join(lines) + "\n"


__all__ = ["HEADER", "all_kept", "method_line", "report_markdown", "summarise_kind", "table_rows"]
