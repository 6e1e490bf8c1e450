"""Summary and report of ``benchmarks.perception`` (its figures:
``benchmarks.perception_figures``)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

#: The refined method's condition every target is read in: noisy depth and the noisy
#: four-point calibration, the chain as a robot would run it.
TARGET_CONDITION = "full_chain"


def value_stats(values) -> dict:
    """Median, p95, mean, max and count of the finite values (None when none are)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "p95": None, "mean": None, "max": None, "n": 0}
    return {
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "mean": float(v.mean()),
        "max": float(v.max()),
        "n": int(v.size),
    }


def summarise(rows: list[dict], cal_rows: list[dict], closed_loop: dict | None = None) -> dict:
    """The summary of the scene rows (one per object x condition x method), the
    calibration rows (one per trial x method) and the closed-loop summary
    (``benchmarks.perception_loop.summarise_closed_loop``)."""
    groups = defaultdict(list)
    for r in rows:
        groups[(r["method"], r["condition"])].append(r)
    pos, ori, found, seg, timing, by_k = (defaultdict(dict) for _ in range(6))
    for (method, cond), rs in groups.items():
        hit = [r for r in rs if r["found"]]
        pos[method][cond] = value_stats(r["position_mm"] for r in hit)
        ori[method][cond] = value_stats(r["orientation_deg"] for r in hit)
        per_object = defaultdict(list)
        for r in rs:
            per_object[r["object"]].append(r["found"])
        scenes = defaultdict(list)
        for r in rs:
            scenes[r["scene"]].append(r)
        found[method][cond] = {
            "overall": float(np.mean([r["found"] for r in rs])),
            "min_per_object": float(min(np.mean(v) for v in per_object.values())),
            "per_object": {k: float(np.mean(v)) for k, v in sorted(per_object.items())},
            "scenes_all_found": float(
                np.mean([all(r["found"] for r in s) for s in scenes.values()])
            ),
            "extra_clusters_per_scene": float(
                np.mean([s[0]["extra_clusters"] for s in scenes.values()])
            ),
        }
        seg[method][cond] = {
            "purity": value_stats(r["purity"] for r in hit),
            "coverage": value_stats(r["coverage"] for r in hit),
        }
        frames = [s[0] for s in scenes.values()]
        stages = [k[3:] for k in frames[0] if k.startswith("ms_")]
        timing[method][cond] = {k: value_stats(f["ms_" + k] for f in frames) for k in stages}
        by_k[method][cond] = {
            str(k): value_stats(f["ms_total"] for f in frames if f["n_objects"] == k)
            for k in range(1, 6)
        }
    cal_mm, cal_deg = {}, {}
    for method in sorted({r["method"] for r in cal_rows}):
        rs = [r for r in cal_rows if r["method"] == method]
        cal_mm[method] = {
            "centroid": value_stats(r["centroid_mm"] for r in rs),
            "objects": value_stats(r["objects_mm"] for r in rs),
            "objects_max": value_stats(r["objects_max_mm"] for r in rs),
            "residual": value_stats(r["residual_mm"] for r in rs),
        }
        cal_deg[method] = value_stats(r["rotation_deg"] for r in rs)
    summary = {
        "grasp_position_error_mm": dict(pos),
        "grasp_orientation_error_deg": dict(ori),
        "calibration_error_mm": cal_mm,
        "calibration_error_deg": cal_deg,
        "objects_found_ratio": dict(found),
        "segmentation": dict(seg),
        "pipeline_ms": dict(timing),
        "pipeline_ms_by_objects": dict(by_k),
    }
    if closed_loop:
        summary["closed_loop"] = closed_loop
    summary["closed_loop_success"] = closed_loop["camera"]["success"] if closed_loop else None
    summary["targets"] = check_targets(summary)
    return summary


def target(name: str, value: float, bound: float, method: str, upper: bool = True) -> dict:
    """One target: ``value`` against ``bound`` (an upper bound unless ``upper`` is False)."""
    margin = (bound - value) if upper else (value - bound)
    return {
        "target": name,
        "method": method,
        "value": value,
        "bound": bound,
        "met": bool(margin >= 0),
        "margin": margin,
    }


def closed_loop_targets(loop: dict) -> list[dict]:
    """The closed-loop targets: 95 % of the episodes end within 2 cm of the true grasp,
    95 % within 1 s of the ground-truth run's time to 2 cm."""
    shares = {
        "episodes ending within 2 cm of the true grasp": loop["camera"]["success"],
        "within 1 s of the ground-truth run's time to 2 cm": loop["within_time"],
    }
    return [
        target(f"closed loop: {k} (share) >=", v, 0.95, "refined", upper=False)
        for k, v in shares.items()
    ]


def check_targets(s: dict) -> list[dict]:
    """Every target with its value, bound, margin and whether it is met."""
    c = TARGET_CONDITION
    out = []

    def add(*args, **kwargs):
        out.append(target(*args, **kwargs))

    for m in ("kabsch", "frame_construction"):
        add(
            "calibration at the points' centroid, p95 (mm) <=",
            s["calibration_error_mm"][m]["centroid"]["p95"],
            3.0,
            m,
        )
        add(
            "calibration at the objects, p95 of the mean (mm) <=",
            s["calibration_error_mm"][m]["objects"]["p95"],
            6.0,
            m,
        )
        add("calibration rotation, p95 (deg) <=", s["calibration_error_deg"][m]["p95"], 1.0, m)
    for m in ("refined", "zapata_impata"):
        add(
            "every object found, worst object (share of scenes) >=",
            s["objects_found_ratio"][m][c]["min_per_object"],
            0.98,
            m,
            upper=False,
        )
        add("grasp position median (mm) <=", s["grasp_position_error_mm"][m][c]["median"], 5.0, m)
        add("grasp position p95 (mm) <=", s["grasp_position_error_mm"][m][c]["p95"], 12.0, m)
        add(
            "grasp orientation median (deg) <=",
            s["grasp_orientation_error_deg"][m][c]["median"],
            5.0,
            m,
        )
        add(
            "pipeline per frame, median (ms, one core) <=",
            s["pipeline_ms"][m][c]["total"]["median"],
            20.0,
            m,
        )
    if s.get("closed_loop"):
        out += closed_loop_targets(s["closed_loop"])
    return out


def _header(*columns: str) -> list[str]:
    """The two header lines of a markdown table."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def _by_method_condition(s: dict, key: str):
    """(method, condition, value, objects-found ratios) of each entry of the method ->
    condition table ``s[key]``, in its order."""
    for m, conds in s[key].items():
        for c, v in conds.items():
            yield m, c, v, s["objects_found_ratio"][m][c]


def _f(x, digits=1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def report_markdown(s: dict, figures: bool = True) -> str:
    """The benchmark's report (markdown)."""
    run = s["run"]
    lines = [
        "# Perception benchmark: D435 -> point cloud -> grasp -> robot frame",
        "",
        f"`python -m benchmarks.perception` ({run['args']['scenes']} scenes, "
        f"{run['args']['calibrations']} calibrations, {run['args']['width']} x "
        f"{run['args']['height']}, seed {run['args']['seed']}), {run['seconds']} s. Machine: "
        f"{run['machine']}; timings: {run['timing']}.",
        "",
        "## Targets",
        "",
        f"Scene targets are read on the refined method in the `{TARGET_CONDITION}` condition "
        "(noisy D435 depth and the noisy four-point calibration); the faithful method "
        "and the frame construction are checked against the same bounds beside it.",
        "",
        "| target | method | value | bound | margin | met |",
        "|---|---|---|---|---|---|",
    ]
    for t in s["targets"]:
        lines.append(
            f"| {t['target']} | {t['method']} | {_f(t['value'], 2)} | {t['bound']} | "
            f"{_f(t['margin'], 2)} | {'yes' if t['met'] else '**no**'} |"
        )
    lines += [
        "",
        "## Grasp errors (against `JacoBaseEnv.grasp_pose`, radial approach)",
        "",
        "Orientation is the geodesic angle, the smaller over the 180-degree flip about "
        "the closing axis.",
        "",
        *_header(
            "method",
            "condition",
            "found",
            "position median / p95 / max (mm)",
            "orientation median / p95 (deg)",
        ),
    ]
    for m, c, p, fr in _by_method_condition(s, "grasp_position_error_mm"):
        o = s["grasp_orientation_error_deg"][m][c]
        lines.append(
            f"| {m} | {c} | {fr['overall']:.3f} (worst {fr['min_per_object']:.3f}) | "
            f"{_f(p['median'])} / {_f(p['p95'])} / {_f(p['max'])} | "
            f"{_f(o['median'])} / {_f(o['p95'])} |"
        )
    lines += [
        "",
        "## Segmentation against MuJoCo's segmentation render",
        "",
        "Purity: share of a cluster's pixels on its object; coverage: its pixels over the "
        "object's visible pixels (the bottom 2 cm go with the table plane).",
        "",
        *_header(
            "method",
            "condition",
            "scenes all found",
            "extra clusters / scene",
            "purity median",
            "coverage median",
        ),
    ]
    for m, c, v, fr in _by_method_condition(s, "segmentation"):
        lines.append(
            f"| {m} | {c} | {fr['scenes_all_found']:.3f} | "
            f"{fr['extra_clusters_per_scene']:.2f} | "
            f"{_f(v['purity']['median'], 3)} | {_f(v['coverage']['median'], 3)} |"
        )
    lines += ["", "## Calibration (1 px click noise, five clicks per point)", ""]
    lines += _header(
        "method",
        "centroid median / p95 (mm)",
        "objects mean median / p95 (mm)",
        "objects max p95 (mm)",
        "rotation median / p95 (deg)",
    )
    for m, v in s["calibration_error_mm"].items():
        d = s["calibration_error_deg"][m]
        lines.append(
            f"| {m} | {_f(v['centroid']['median'], 2)} / {_f(v['centroid']['p95'], 2)} | "
            f"{_f(v['objects']['median'], 2)} / {_f(v['objects']['p95'], 2)} | "
            f"{_f(v['objects_max']['p95'], 2)} | {_f(d['median'], 2)} / {_f(d['p95'], 2)} |"
        )
    lines += ["", f"## Time per frame by stage (ms, median, `{TARGET_CONDITION}`)", ""]
    lines += [
        "CPU time of the thread (the machine is shared, so the elapsed `wall` time also "
        "counts other processes); the render is excluded.",
        "",
    ]
    stages = list(next(iter(s["pipeline_ms"].values()))[TARGET_CONDITION])
    lines += ["| method | " + " | ".join(stages) + " |", "|---" * (len(stages) + 1) + "|"]
    for m, conds in s["pipeline_ms"].items():
        st = conds[TARGET_CONDITION]
        lines.append(f"| {m} | " + " | ".join(_f(st[k]["median"], 2) for k in stages) + " |")
    lines += ["", "Total by number of objects (ms, median):", ""]
    lines += ["| method | 1 | 2 | 3 | 4 | 5 |", "|---|---|---|---|---|---|"]
    for m, conds in s["pipeline_ms_by_objects"].items():
        lines.append(
            f"| {m} | "
            + " | ".join(_f(conds[TARGET_CONDITION][str(k)]["median"], 1) for k in range(1, 6))
            + " |"
        )
    lines += _closed_loop_lines(s.get("closed_loop"), run["args"])
    lines += ["", "## Method", "", METHOD_TEXT, "", "## Limits", "", LIMITS_TEXT]
    if figures:
        lines += [
            "",
            "![Fig. 4-1: calibration](fig4_1_calibration.png)",
            "",
            "![Fig. 4-2: estimated grasp](fig4_2_grasp.png)",
        ]
    return "\n".join(lines) + "\n"


def _closed_loop_lines(loop: dict | None, args: dict) -> list[str]:
    """The closed-loop section of the report (none without closed-loop episodes)."""
    if not loop:
        return []
    lines = [
        "",
        "## Closed loop: the NMPC reaching perceived goals",
        "",
        f'`JacoReach-v0` with `goal_source="camera"` (noisy D435, refined method, one of '
        f"{loop['calibrations']} Kabsch calibrations), `NMPCExpert(NMPCConfig()).predict` "
        "with the line of sight from the calibrated camera "
        "(`NMPCExpert.set_camera_position(env.unwrapped.camera_position_m)`), "
        f"{args['closed_loop_steps']} steps without early end, {loop['episodes']} seeds from "
        f"{args['seed']}; each seed also run on the ground-truth goal. Judged against "
        '`info["true_goal_pose"]`: success = ending within 2 cm of the true grasp point; '
        "time = the first time within 2 cm.",
        "",
        *_header(
            "goals",
            "ends within 2 cm",
            "env is_success (1 cm, 3 deg)",
            "final error median / max (mm)",
            "final orientation median / max (deg)",
            "time to 2 cm median / max (s)",
        ),
    ]
    for src, label in (("camera", "perceived"), ("truth", "ground truth")):
        v = loop[src]
        lines.append(
            f"| {label} | {v['success']:.3f} | {v['env_is_success']:.3f} | "
            f"{_f(v['final_mm']['median'])} / {_f(v['final_mm']['max'])} | "
            f"{_f(v['final_deg']['median'], 2)} / {_f(v['final_deg']['max'], 2)} | "
            f"{_f(v['reached_s']['median'], 2)} / {_f(v['reached_s']['max'], 2)} |"
        )
    dt, seen = loop["dt_s"], loop["goal_seen_mm"]
    lines += [
        "",
        f"Time to 2 cm, perceived minus ground truth: median {_f(dt['median'], 2)} s, "
        f"max |dt| {_f(loop['abs_dt_s']['max'], 2)} s; {loop['within_time']:.3f} of the "
        f"episodes within 1 s. Perceived goal at reset: {_f(seen['median'])} mm median, "
        f"{_f(seen['max'])} mm max from the true grasp point; goal found in "
        f"{loop['goal_found']:.3f} of the episodes; calibrated camera position "
        f"{_f(loop['camera_position_mm']['median'])} mm median from the MJCF camera.",
    ]
    return lines


METHOD_TEXT = """\
- **Camera**: `jaco_env.perception.D435Camera` on `scene_camera` (MuJoCo fovy 42 deg,
  fx = fy = (H / 2) / tan(fovy / 2)); RGB, depth aligned to it and MuJoCo's segmentation
  (ground truth, for scoring only). Depth noise: Intel's stereo RMS formula
  sigma_z = z^2 x 0.08 / (f_px x 0.050 m) as a standard deviation, f_px of the 848 px,
  87 deg depth imager (3.6 mm at 1 m), 1 mm quantisation, 0.2-10 m range, stereo
  shadow left of foreground edges, both pixels of every depth step over 3 %.
- **Scene step** (both methods): decimation 2, crop to the table's work volume in the
  robot frame (through the calibration), seeded RANSAC plane (50 iterations, 0.02 m),
  points above it, 4 mm voxel grid, Euclidean clusters (0.01 m, cKDTree +
  connected components). The refined method also merges clusters whose footprints on
  the table touch (an occluder or a grazing top splits an object).
- **Faithful grasp** (`zapata_impata`, Zapata-Impata et al. 2019 as their GeoGrasp code
  computes it, in the optical frame): statistical outlier removal (50, 1 sd), PCA
  centroid and axis on a 15 mm voxel grid, cutting plane 7 mm, initial pair across the
  view, candidate areas, r1 / r2 ranking (1.5 / 1.0, rejection < 1), pose z = closing
  line, x = z x axis, then the thesis's 180 deg about z; then optical -> base.
- **Refined grasp** (`refined`): a capped vertical cylinder, and an upright box when
  the cylinder's wall residuals carry a four-fold harmonic, fitted by robust
  Gauss-Newton (Cauchy) to the points' distances to the surface; each point belongs to
  the top or the wall by where its camera ray crosses the top (depth noise runs along
  rays), a narrower part on top (a bottle's neck) is left out, and the silhouette's
  unoccluded edges, widened by the one edge pixel the camera loses, anchor the width.
  Grasp at half the fitted height on the axis, approach from the arm's axis.
- **Goal convention**: hand z = approach (horizontal), hand y = up, x = closing line;
  the method's frame (z' closing, y' axis) maps as R_hand = R' R_y(+90 deg); grasp
  heights raised to 0.07 m as the environments do.
- **Calibration** (thesis 4.2): the red marker site at the tool point, four arm poses
  (three at z = 0.15 m, one at 0.40 m), five clicks per point (1 px noise, depth of a
  new noisy frame at the clicked pixel, the marker's 15 mm radius added along the ray),
  the robot point from forward kinematics; Kabsch least squares and the thesis's frame
  construction (origin p1, x to p2, z normal to (p1, p2, p3) toward p4).
"""


LIMITS_TEXT = """\
- The truth is the environments' grasp (`grasp_pose`: the body centre raised to 0.07 m,
  approach straight out from the arm's axis). The faithful method approaches along the
  camera's line of sight and grasps the visible surface above the middle, hence its
  errors; the refined method adopts the environments' approach, so its orientation
  error measures the axis (the table normal) and the centre, not a choice of side.
- The refined fit assumes objects standing upright on the table, cylinders or boxes.
  An object whose silhouette is cut by an occluder on one side loses the width anchor:
  in tuning, a box seen face-on behind the bottle was off by about 4 cm.
- The arm is not removed from the cloud: it stays out of the work volume at reset,
  when the environments perceive (once per reset: the objects are static).
- In the loop (`jaco_env.envs.goals`), the approach side of a perceived grasp is the
  task's seeded offset from the radial approach, as the true grasp's; the slots are
  ordered by pairing with the true objects (5 cm gate), extra clusters are dropped and
  a missed object's slot holds the EE pose at reset.
"""


__all__ = [
    "check_targets",
    "closed_loop_targets",
    "report_markdown",
    "summarise",
    "target",
    "value_stats",
]
