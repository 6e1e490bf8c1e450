"""The soak's report: the memory figure, per-policy tables and the goals
(``benchmarks.soak`` runs the soak)."""

from __future__ import annotations

from benchmarks._machine import machine_line

#: Growth of RSS after the warm-up (fraction) that counts as a leak.
MEMORY_GROWTH_GOAL = 0.05
#: Share of the campaign's steps that is warm-up for the memory figure.
WARMUP_FRACTION = 0.1
#: Fewest campaign steps for which the memory goal is judged (the quick soak has fewer).
MEMORY_MIN_STEPS = 100_000


def memory_figures(samples: list[tuple[int, float, float]]) -> dict:
    """The memory in use (RSS after a garbage collection and ``malloc_trim``, the
    samples' third entry) at the end of the warm-up (the first sample past
    :data:`WARMUP_FRACTION` of the steps), at the end and at most after it, and its
    growth (fraction; the goal's figure); the raw RSS (second entry) beside it."""
    if len(samples) < 2:
        return {"samples": len(samples)}
    total = samples[-1][0]
    i = next(k for k, s in enumerate(samples) if s[0] >= WARMUP_FRACTION * total)
    base, after = samples[i], samples[i:]
    in_use = [s[2] for s in after]
    raw = [s[1] for s in after]
    return {
        "samples": len(samples),
        "warmup_steps": base[0],
        "steps": total,
        "rss_warm_mb": base[2],
        "rss_end_mb": in_use[-1],
        "rss_max_after_warmup_mb": max(in_use),
        "growth": (in_use[-1] - base[2]) / base[2],
        "max_growth": (max(in_use) - base[2]) / base[2],
        "raw_rss_warm_mb": base[1],
        "raw_rss_end_mb": raw[-1],
        "raw_growth": (raw[-1] - base[1]) / base[1],
    }


def summarise(tally, memory: list, figures: dict, fd: dict, nmpc: set[str]) -> dict:
    """The report document: figures, per-policy tables and the goals (True: met,
    False: missed, None: not judged, e.g. memory in a short soak)."""
    names = sorted(tally.episodes)
    per_policy = {
        n: {
            "nmpc_driven": n in nmpc,
            "episodes": tally.episodes[n],
            "steps": tally.steps[n],
            "violation_steps": dict(tally.violation_steps.get(n, {})),
            "violation_episodes": dict(tally.violation_episodes.get(n, {})),
            "violation_steps_while_homing": dict(tally.homing_violation_steps.get(n, {})),
            "max_ee_speed_mps": tally.worst_speed.get(n, (0.0,))[0],
            "nmpc_status": dict(tally.nmpc_status.get(n, {})),
            "solver_failed_causes": dict(tally.failures.get(n, {})),
        }
        for n in names
    }
    nmpc_viol = sum(sum(tally.violation_episodes.get(n, {}).values()) for n in names if n in nmpc)
    mem = memory_figures(memory)
    goals = {
        "exceptions == 0": sum(e["count"] for e in tally.exceptions.values()) == 0,
        "NMPC-policy violation episodes == 0": nmpc_viol == 0,
        "nondeterministic episodes == 0": not tally.nondeterministic,
        "bad-input probes: every one a clear error, state untouched": bool(tally.probes)
        and all(outcome == "clear" for _, outcome in tally.probes),
        f"RSS growth after warm-up <= {MEMORY_GROWTH_GOAL:.0%}": (
            mem["growth"] <= MEMORY_GROWTH_GOAL if mem.get("steps", 0) >= MEMORY_MIN_STEPS else None
        ),
        "no descriptor or renderer leak": "error" not in fd
        and fd["fd_leak"] <= 0
        and fd["renderers_end"] <= fd.get("renderers_warm", 0),
    }
    examples = {f"{p} {a}": s for (p, a), s in sorted(tally.examples.items())}
    exceptions = {k: {**v, "policies": dict(v["policies"])} for k, v in tally.exceptions.items()}
    return {
        "machine": machine_line(),
        "campaign": figures,
        "memory": mem,
        "creations": fd,
        "goals": goals,
        "exceptions": exceptions,
        "nondeterministic": tally.nondeterministic,
        "policies": per_policy,
        "probes": {f"{k} {o}": n for (k, o), n in sorted(tally.probes.items())},
        "examples": examples,
    }


def print_report(doc: dict) -> None:
    """The headline figures, one line per policy and the goals."""
    c, m, f = doc["campaign"], doc["memory"], doc["creations"]
    print(f"soak on {doc['machine']}")
    print(f"campaign: {c['episodes']} episodes, {c['steps']} steps in {c['wall_s']:.0f} s")
    if "growth" in m:
        print(
            f"RSS in use (after gc + malloc_trim) {m['rss_warm_mb']:.0f} MiB after "
            f"{m['warmup_steps']} steps -> {m['rss_end_mb']:.0f} MiB ({m['growth']:+.1%}, "
            f"max {m['max_growth']:+.1%}); raw RSS {m['raw_rss_warm_mb']:.0f} -> "
            f"{m['raw_rss_end_mb']:.0f} MiB ({m['raw_growth']:+.1%})"
        )
    probes = doc.get("probes", {})
    if probes:
        print("bad-input probes: " + ", ".join(f"{k} {n}" for k, n in probes.items()))
    print(
        f"env creations: {f['created']} in {f['wall_s']:.0f} s, descriptors "
        f"{f.get('fds_warm')} -> {f['fds_end']}, renderers {f.get('renderers_warm')} -> "
        f"{f['renderers_end']} {f.get('error', '')}"
    )
    for name, p in doc["policies"].items():
        homing = p["violation_steps_while_homing"]
        viol = ", ".join(
            f"{k} {v} ({p['violation_steps'][k]} steps, {homing.get(k, 0)} homing)"
            for k, v in p["violation_episodes"].items()
        )
        status = ", ".join(f"{k} {v}" for k, v in sorted(p["nmpc_status"].items()))
        print(
            f"  {name} ({'NMPC' if p['nmpc_driven'] else 'other'}): {p['episodes']} episodes, "
            f"violation episodes: {viol or 'none'}; max EE speed "
            f"{p['max_ee_speed_mps']:.3f} m/s; {status}"
        )
    for key, e in doc["exceptions"].items():
        print(f"  EXCEPTION x{e['count']}: {key}")
    for goal, met in doc["goals"].items():
        print(f"  [{ {True: 'met', False: 'MISSED', None: 'not judged'}[met] }] {goal}")


__all__ = ["memory_figures", "print_report", "summarise"]
