"""The thesis-vs-ours table of ``benchmarks.thesis``: the figures the thesis reports
(constants with their source), ours from the runs, the deviation and its reason.

:func:`table_rows` is a pure function of the results dict ``benchmarks.thesis`` builds
(``reach``, ``teleop``, ``variants``, ``latency``, ``target``), so every number in a row
comes from the run that wrote it; :func:`table_markdown` renders the rows.
"""

from __future__ import annotations

import math

#: What the thesis reports: key -> (value or None, as the thesis says it, source).
THESIS = {
    "time_to_1cm_s": (10.0, "about 10 s", "sec. 5.1, fig. 5-2"),
    "overshoot_m": (0.0, "practically none", "sec. 5.1, fig. 5-2a"),
    "joints_settled_s": (14.0, "about 14 s", "sec. 5.1, fig. 5-3"),
    "joint_speed": (0.8, "below the allowed 0.8 rad/s", "sec. 5.1, fig. 5-3b"),
    "ee_speed_mps": (0.4, "below 0.4 m/s", "sec. 5.1, fig. 5-4"),
    "violations": (0.0, "none", "sec. 5.1-5.2"),
    "ground_m": (0.05, "not below 5 cm (the notch)", "sec. 5.2, fig. 5-5b"),
    "teleop_speed_mps": (0.4, "inside the allowed margin", "sec. 5.2, fig. 5-6"),
    "teleop_orientation": (None, "adjusted by the controller; no mode switch", "sec. 5.2"),
    "latency_10hz_s": ((0.2, 0.25), "200-250 ms", "sec. 5.2"),
    "latency_rate": (None, "a higher rate should reduce it (future work)", "sec. 5.3"),
    "feedback_autonomous_ms": (3.0, "3.0 ms (ACADO, i9-7900X 3.3 GHz)", "fig. 5-8"),
    "feedback_teleop_ms": (3.4, "3.4 ms (ACADO, i9-7900X 3.3 GHz)", "fig. 5-8"),
}


def _row(key: str, quantity: str, ours: str, value, deviation: str, reason: str) -> dict:
    thesis_value, thesis_text, source = THESIS[key]
    return {
        "key": key,
        "quantity": quantity,
        "thesis": thesis_text,
        "thesis_value": thesis_value,
        "source": source,
        "ours": ours,
        "ours_value": value,
        "deviation": deviation,
        "reason": reason,
    }


def _s(x: float) -> str:
    return "never" if x != x else f"{x:.1f} s"


def _d(x: float, unit: str = "s", digits: int = 1, suffix: str = "") -> str:
    """A signed difference, ``-`` when undefined."""
    return "-" if x != x else f"{x:+.{digits}f} {unit}{suffix}"


def reach_verdict(results: dict) -> dict:
    """Whether the thesis preset reaches the tolerance by the target time and stays
    (``holds``), the one-respect variants that do (``passing``), and among them the
    one that converges closest (``ingredient``)."""
    tol, target = results["target"]["tolerance_m"], results["target"]["time_s"]

    def ok(f):
        t, stays = f["time_to_tol_s"], f["stays_from_s"]
        return t == t and t <= target and stays == stays and stays <= target

    variants = results["variants"]
    passing = [name for name, v in variants.items() if ok(v["figures"])]
    f = results["reach"]["figures"]
    t = f["time_to_tol_s"]
    reached = t == t and t <= target
    if ok(f):
        text = f"the thesis preset reaches < {100 * tol:.0f} cm by {target:.0f} s and stays"
    elif reached:
        text = (
            f"the thesis preset reaches < {100 * tol:.0f} cm at {_s(t)} but does not stay "
            f"(final {100 * f['final_error_m']:.2f} cm)"
        )
    else:
        text = f"the thesis preset misses < {100 * tol:.0f} cm by {target:.0f} s"
    ingredient = (
        min(passing, key=lambda n: variants[n]["figures"]["final_error_m"]) if passing else None
    )
    return {
        "holds": ok(f),
        "reached": reached,
        "text": text,
        "passing": passing,
        "ingredient": ingredient,
    }


def _reach_rows(results: dict) -> list[dict]:
    """The autonomous reach's time to the tolerance, the preset and its variants."""
    reach, variants = results["reach"]["figures"], results["variants"]
    tol, target = results["target"]["tolerance_m"], results["target"]["time_s"]
    verdict = reach_verdict(results)
    text = verdict["text"]
    if verdict["passing"] and not verdict["holds"]:
        best = variants[verdict["ingredient"]]
        text += (
            f". Variants that reach and stay by {target:.0f} s, each different in one "
            f"respect: {', '.join(verdict['passing'])}; the one that converges closest: "
            f"{best['respect']} ({100 * best['figures']['final_error_m']:.2f} cm at the end)"
        )
    elif not verdict["holds"]:
        text += ". No one-respect variant reaches and stays by the target"
    text += (
        f". The start is {results['reach']['start_orientation_deg']:.0f} deg from the "
        "grasp orientation, far from 180 deg where the gradient of the eq. 3.4 error "
        "vanishes"
    )
    rows = [
        _row(
            "time_to_1cm_s",
            f"autonomous reach: time to < {100 * tol:.0f} cm (thesis preset)",
            f"{_s(reach['time_to_tol_s'])}, stays from {_s(reach['stays_from_s'])}, "
            f"final {100 * reach['final_error_m']:.2f} cm",
            reach["time_to_tol_s"],
            _d(reach["time_to_tol_s"] - 10.0),
            text,
        )
    ]
    for name, v in variants.items():
        f = v["figures"]
        rows.append(
            _row(
                "time_to_1cm_s",
                f"  variant '{name}' (one respect: {v['respect']})",
                f"{_s(f['time_to_tol_s'])}, stays from {_s(f['stays_from_s'])}, "
                f"final {100 * f['final_error_m']:.2f} cm",
                f["time_to_tol_s"],
                _d(f["time_to_tol_s"] - reach["time_to_tol_s"], suffix=" vs the preset"),
                v["why"],
            )
        )
    return rows


def table_rows(results: dict) -> list[dict]:
    """The rows of the table (see the module docstring for ``results``)."""
    reach, tele = results["reach"]["figures"], results["teleop"]["figures"]
    variants, tp = results["variants"], results["teleop"]
    no_friction = variants.get("no_joint_friction")
    overshoot_why = (
        "the position error is traded against the orientation error (equal weights 5e-4)"
    )
    if no_friction is not None:
        overshoot_why += (
            " while the wrist turns, and the friction-held joints do not take it back: "
            f"without joint friction it is {100 * no_friction['figures']['overshoot_m']:.2f} cm"
        )
    n_viol = reach["violation_steps"] + tele["violation_steps"]
    rows = [
        *_reach_rows(results),
        _row(
            "overshoot_m",
            "autonomous reach: overshoot past the grasp (largest axis)",
            f"{100 * reach['overshoot_m']:.2f} cm",
            reach["overshoot_m"],
            _d(100 * reach["overshoot_m"], "cm", 2),
            overshoot_why,
        ),
        _row(
            "joints_settled_s",
            f"autonomous reach: joints settled (all < {results['settled_radps']} rad/s)",
            _s(reach["joints_settled_s"]),
            reach["joints_settled_s"],
            _d(reach["joints_settled_s"] - 14.0),
            "the orientation error decays with a time constant of "
            f"{results['reach']['orientation_time_constant_s']:.0f} s (quaternion weight "
            "5e-4 against 5e-3 on the angular velocity), so the wrist keeps turning "
            f"(orientation error {reach['final_orientation_deg']:.0f} deg at the end)",
        ),
        _row(
            "joint_speed",
            "autonomous reach: largest joint speed / its bound",
            f"{reach['joint_speed_over_bound']:.3f} (bounds {results['joint_bounds']} rad/s)",
            reach["joint_speed_over_bound"],
            "within" if reach["joint_speed_over_bound"] <= 1.01 else "over",
            "bound min(0.8 rad/s, actuator range): Kinova's 36 deg/s on joints 1-3",
        ),
        _row(
            "ee_speed_mps",
            "autonomous reach: largest EE speed",
            f"{reach['ee_speed_max_mps']:.3f} m/s",
            reach["ee_speed_max_mps"],
            _d(reach["ee_speed_max_mps"] - 0.4, "m/s", 3, " to the limit"),
            "the autonomous weights stay below the limit"
            if reach["ee_speed_max_mps"] < 0.4
            else "the speed limit binds",
        ),
        _row(
            "violations",
            "constraint violations (ground, joint boxes, EE speed), both runs",
            f"{n_viol:.0f} steps; largest occlusion slack "
            f"{max(reach['occlusion_slack_max'], tele['occlusion_slack_max']):.1e}",
            n_viol,
            "none" if n_viol == 0 else "some",
            "soft constraints with an exact L1 penalty: inactive or held at their bounds",
        ),
        _row(
            "ground_m",
            "teleoperated reach: lowest EE height during the push at the table",
            f"{tele['ee_height_min_m']:.3f} m",
            tele["ee_height_min_m"],
            _d(tele["ee_height_min_m"] - 0.05, "m", 3, " above the bound"),
            "the ground constraint on every stage of the 1 s horizon brakes the push "
            f"({tp['push_speed_mps']:.2f} m/s) before the bound",
        ),
        _row(
            "teleop_speed_mps",
            "teleoperated reach: largest EE speed",
            f"{tele['ee_speed_max_mps']:.3f} m/s",
            tele["ee_speed_max_mps"],
            _d(tele["ee_speed_max_mps"] - 0.4, "m/s", 3, " to the limit"),
            "the user's command is scaled to <= 0.2 m/s (sec. 4.4.1)",
        ),
        _row(
            "teleop_orientation",
            "teleoperated reach: orientation (thesis mode-1 weights)",
            f"the push turned the hand {-tp['push_turn_deg']:.0f} deg away (to "
            f"{tp['orientation_after_push_deg']:.0f} deg); {tp['mode2_s']:.1f} s in mode 2; "
            f"mode 1 otherwise turned it {tp['mode1_turn_deg']:+.0f} deg toward the grasp; "
            f"final {tele['final_orientation_deg']:.0f} deg, < 1 cm at "
            f"{_s(tele['time_to_tol_s'])}",
            tp["mode2_s"],
            "the user had to switch modes" if tp["mode2_s"] > 0 else "no switch",
            "quaternion weight 5e-1 against 1e2 on the angular velocity and 5e4 on the "
            "linear one: the orientation reference barely turns the hand, and where joint "
            f"bounds bind ({100 * tp['push_saturated_share']:.0f} % of the push steps) "
            "the angular velocity is given up first",
        ),
    ]
    lat = results["latency"]
    for i, r in enumerate(lat):
        rows.append(
            _row(
                "latency_10hz_s" if i == 0 else "latency_rate",
                f"latency, command step to 90 % EE speed, {r['control_hz']:.0f} Hz",
                f"mean {1e3 * r['mean_s']:.0f} ms, worst {1e3 * r['max_s']:.0f} ms",
                r["mean_s"],
                _d(1e3 * (r["mean_s"] - 0.2), "ms", 0, " vs 200 ms")
                if i == 0
                else _d(
                    1e3 * (r["mean_s"] - lat[0]["mean_s"]),
                    "ms",
                    0,
                    f" vs {lat[0]['control_hz']:.0f} Hz",
                ),
                "one RTI tracks a new twist within one period; the wait for the next "
                "control instant and the servos' rise make the rest (the real arm adds "
                "its driver and USB)"
                if i == 0
                else "a shorter wait for the next control instant",
            )
        )
    for key, run in (("feedback_autonomous_ms", reach), ("feedback_teleop_ms", tele)):
        rows.append(
            _row(
                key,
                f"feedback step time, {'autonomous' if 'auto' in key else 'teleoperated'}",
                f"mean {run['feedback_mean_ms']:.3f} ms, median "
                f"{run['feedback_median_ms']:.3f} ms, p99 {run['feedback_p99_ms']:.3f} ms",
                run["feedback_mean_ms"],
                f"x{run['feedback_mean_ms'] / THESIS[key][0]:.3f}",
                f"compiled stage functions and the warm-started {results['qp_solver']} QP, "
                f"one core of an {results['cpu']} (the thesis: ACADO, condensing + qpOASES)",
            )
        )
    return rows


def table_markdown(rows: list[dict]) -> str:
    """The rows as one Markdown table."""
    lines = [
        "| quantity | thesis | source | ours | deviation | reason |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [r["quantity"], r["thesis"], r["source"], r["ours"], r["deviation"], r["reason"]]
        lines.append("| " + " | ".join(str(c).replace("|", "/") for c in cells) + " |")
    return "\n".join(lines) + "\n"


def finite_or_none(x):
    """JSON-friendly number: None for NaN or infinity."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
