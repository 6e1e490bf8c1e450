"""Compare two benchmark runs episode by episode, outside the timing columns.

    python -m benchmarks.compare_runs A/episodes.csv B/episodes.csv

Rows are matched by (policy, user, seed); every column but the timing ones
(``benchmarks.reaching.TIMING_COLUMNS``: solver, feedback and policy times) must be
equal as written. Prints the first differences and a count; the exit status is 1 when
any episode differs or is missing from one side.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from benchmarks.reaching import TIMING_COLUMNS

__all__ = ["differences", "episode_rows", "main"]


def episode_rows(path: str | Path) -> dict[tuple[str, str, str], dict[str, str]]:
    """``episodes.csv`` by (policy, user, seed), the timing columns left out."""
    with open(path, encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    keep = lambda c: not c.startswith(TIMING_COLUMNS)  # noqa: E731
    return {(r["policy"], r["user"], r["seed"]): {c: r[c] for c in r if keep(c)} for r in rows}


def differences(a: dict, b: dict) -> list[tuple[tuple, list[str]]]:
    """Episodes that differ: ``(key, columns)``, a missing episode as ``["missing"]``."""
    out = []
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b:
            out.append((key, ["missing"]))
            continue
        cols = [c for c in a[key].keys() | b[key].keys() if a[key].get(c) != b[key].get(c)]
        if cols:
            out.append((key, sorted(cols)))
    return out


def main(argv: list[str] | None = None) -> int:
    """Compare the two files of ``argv``; 0 when every episode matches (and for
    ``--help``), 2 for a wrong command line."""
    args = sys.argv[1:] if argv is None else argv
    if args[:1] in (["-h"], ["--help"]):
        print(__doc__)
        return 0
    if len(args) != 2:
        print(__doc__)
        return 2
    a, b = episode_rows(args[0]), episode_rows(args[1])
    diff = differences(a, b)
    for key, cols in diff[:10]:
        print(" ".join(key), ":", ", ".join(cols))
    n_cols = len(next(iter(a.values()), {}))
    print(f"episodes compared: {len(set(a) | set(b))} columns: {n_cols} differences: {len(diff)}")
    return 1 if diff else 0


if __name__ == "__main__":
    raise SystemExit(main())
