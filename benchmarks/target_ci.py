"""Bootstrap confidence intervals of the benchmarks' target figures.

A target figure (the best arbitration's success, its time cut against teleoperation,
the autonomous expert's median time to lift, ...) is a function of many episodes, often
of two cells at once. Its interval comes from resampling the *seeds* with replacement:
every episode of a drawn seed comes along, so cells that ran on the same seeds (every
policy and user of a benchmark: paired scenes and goals) stay paired, and the figure is
recomputed by the benchmark's own target code on each resample. The policy and the
baseline each target compares stay those of the point estimate; the target is judged
on the point estimate, the interval says how far the figure could move on other seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Any

import numpy as np

#: Resamples of one interval: the percentile interval's ends move by under 1 point of a
#: success share between repeated draws of 1,000.
RESAMPLES = 1000


class SeedResampler:
    """The episode rows of a benchmark grouped into cells, resampled by seed.

    Args:
        rows: episode rows (dicts) with a ``seed_key`` entry.
        cell_keys: the row entries naming a cell (``("policy", "user")``).
        metrics: the numeric entries the target code reads.
        strata: an entry whose values are resampled apart (e.g. the goal object kind
            of the autonomous pick-up, one goal per seed), keeping each stratum's count.
        seed_key: the entry holding the episode's seed.
    """

    def __init__(
        self,
        rows: Sequence[dict],
        cell_keys: Sequence[str],
        metrics: Sequence[str],
        strata: str | None = None,
        seed_key: str = "seed",
    ):
        if not rows:
            raise ValueError("no episode rows to resample")
        self.metrics = tuple(metrics)
        seeds = list(dict.fromkeys(r[seed_key] for r in rows))
        index = {s: i for i, s in enumerate(seeds)}
        self._strata = [np.arange(len(seeds))]
        if strata is not None:
            stratum_of = {r[seed_key]: r[strata] for r in rows}
            self._strata = [
                np.array([index[s] for s in seeds if stratum_of[s] == v], dtype=int)
                for v in dict.fromkeys(stratum_of.values())
            ]
        self.n_seeds = len(seeds)
        self._rows_of_seed: list[list[dict]] = [[] for _ in seeds]
        for r in rows:
            self._rows_of_seed[index[r[seed_key]]].append(r)
        self.cells: dict[tuple, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
        grouped: dict[tuple, list[dict]] = {}
        for r in rows:
            grouped.setdefault(tuple(r[k] for k in cell_keys), []).append(r)
        for cell, sel in grouped.items():
            seed_idx = np.array([index[r[seed_key]] for r in sel], dtype=int)
            values = {m: np.array([float(r[m]) for r in sel]) for m in self.metrics}
            self.cells[cell] = (seed_idx, values)

    def draws(self, resamples: int, seed: int = 0) -> np.ndarray:
        """``(resamples, n_seeds)`` counts: how often each seed is drawn in each
        resample (stratified when the resampler has strata)."""
        rng = np.random.default_rng(seed)
        counts = np.zeros((resamples, self.n_seeds), dtype=int)
        for members in self._strata:
            picks = members[rng.integers(0, members.size, size=(resamples, members.size))]
            for b in range(resamples):
                np.add.at(counts[b], picks[b], 1)
        return counts

    def drawn_rows(self, counts: np.ndarray) -> list[dict]:
        """The episode rows of one resample (``counts`` from :meth:`draws`), seed by
        seed, each as often as its seed was drawn: for target code that reads rows."""
        return [r for rows, n in zip(self._rows_of_seed, counts, strict=True) for r in rows * n]

    def cell_values(self, cell: tuple, counts: np.ndarray | None) -> dict[str, np.ndarray]:
        """The cell's metric values in one resample (``counts`` from :meth:`draws`;
        None: the episodes as they ran)."""
        seed_idx, values = self.cells[cell]
        if counts is None:
            return values
        reps = counts[seed_idx]
        return {m: np.repeat(v, reps) for m, v in values.items()}

    def summary(self, counts: np.ndarray | None, cells=None) -> dict:
        """``{cell[0]: {cell[1]: {metric: {"mean", "median"}}}}`` of finite values (the
        shape of the benchmarks' summaries) for ``cells`` (default: all) in one
        resample."""
        out: dict = {}
        for cell in self.cells if cells is None else cells:
            if cell not in self.cells:
                continue
            stats = {m: _point(v) for m, v in self.cell_values(cell, counts).items()}
            node = out
            for part in cell[:-1]:
                node = node.setdefault(part, {})
            node[cell[-1]] = stats
        return out


def _point(values: np.ndarray) -> dict[str, float]:
    x = values[np.isfinite(values)]
    if x.size == 0:
        return {"mean": float("nan"), "median": float("nan")}
    return {"mean": float(x.mean()), "median": float(np.median(x))}


def bootstrap_figures(
    resampler: SeedResampler,
    figures: Callable[[np.ndarray], dict[Hashable, float]],
    resamples: int = RESAMPLES,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[Hashable, tuple[float, float]]:
    """Percentile intervals of the figures ``figures(counts)`` returns on each resample
    (``counts`` from :meth:`SeedResampler.draws`); NaN ends for a figure undefined in
    more than half of the resamples."""
    samples: dict[Hashable, list[float]] = {}
    for counts in resampler.draws(resamples, seed):
        for key, value in figures(counts).items():
            samples.setdefault(key, []).append(float(value))
    tail = (1.0 - confidence) / 2.0 * 100.0
    out = {}
    for key, vals in samples.items():
        x = np.asarray(vals)
        x = x[np.isfinite(x)]
        if x.size * 2 <= resamples:
            out[key] = (float("nan"), float("nan"))
        else:
            lo, hi = np.percentile(x, [tail, 100.0 - tail])
            out[key] = (float(lo), float(hi))
    return out


def attach(checks: list[dict], intervals: dict[Hashable, tuple[float, float]], key) -> None:
    """Write ``ci_lo``/``ci_hi`` into every check whose ``key(check)`` has an interval."""
    for c in checks:
        lo, hi = intervals.get(key(c), (float("nan"), float("nan")))
        c["ci_lo"], c["ci_hi"] = lo, hi


def format_ci(check: dict[str, Any], digits: int = 3) -> str:
    """``[lo, hi]`` of a check's interval, or ``-`` without one."""
    lo, hi = check.get("ci_lo", float("nan")), check.get("ci_hi", float("nan"))
    if lo != lo or hi != hi:
        return "-"
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


__all__ = ["RESAMPLES", "SeedResampler", "attach", "bootstrap_figures", "format_ci"]
