"""Every ```python block of README.md runs on its own; every Markdown table of the README
and of ``docs/`` is one table with one header.

Each block is extracted from the README and run as a script in a fresh interpreter
(``python BLOCK.py`` in an empty directory, the repository on ``PYTHONPATH``, a time
limit): a block that needs a name from another block, an import path that moved or an
example that no longer matches the API fails the suite.

**Blocks that are not run.** A block whose first line is a comment starting with
``# not run in the tests:`` followed by the reason (e.g. ``# not run in the tests:
opens a window``) is skipped; the comment stays visible in the README. Keep that list
minimal: only what cannot run headless and quickly (a viewer window, hours of
training). Today no block is skipped (``test_skip_list`` pins the list).
"""

from __future__ import annotations

import glob
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SKIP_MARK = "# not run in the tests:"
#: The reasons of the blocks that carry :data:`SKIP_MARK` (a new skip must be added
#: here too, on purpose).
EXPECTED_SKIPS: set[str] = set()
TIMEOUT_S = 600

_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """``(line number of the opening fence, code)`` of each ```python block."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in _BLOCK.finditer(text)]


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def _skipped(code: str) -> bool:
    return code.lstrip().startswith(SKIP_MARK)


def test_blocks_found():
    assert len(BLOCKS) >= 6
    assert all(code.strip() for _, code in BLOCKS)


def _reason(code: str) -> str:
    return code.lstrip().splitlines()[0][len(SKIP_MARK) :].strip()


def test_skip_list():
    """The skipped blocks are exactly the expected ones, each with a reason."""
    reasons = [_reason(code) for _, code in BLOCKS if _skipped(code)]
    assert all(reasons), "say after the mark why the block is not run"
    assert set(reasons) == EXPECTED_SKIPS


@pytest.mark.parametrize(("line", "code"), BLOCKS, ids=[f"line{n}" for n, _ in BLOCKS])
def test_readme_block_runs(line, code, tmp_path):
    if _skipped(code):
        pytest.skip(code.lstrip().splitlines()[0])
    script = tmp_path / f"readme_line{line}.py"
    script.write_text(code, encoding="utf-8")
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    proc = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode == 0, (
        f"README.md block at line {line} failed:\n{code}\n--- stderr ---\n{proc.stderr[-4000:]}"
    )


_SEPARATOR = re.compile(r"\|(\s*:?-+:?\s*\|)+")


def markdown_tables(text: str) -> list[tuple[int, list[str]]]:
    """``(first line number, rows)`` of each run of lines that start with ``|``."""
    tables, rows, first = [], [], 0
    for n, line in enumerate([*text.splitlines(), ""], start=1):
        if line.startswith("|"):
            first = first if rows else n
            rows.append(line.strip())
        elif rows:
            tables.append((first, rows))
            rows = []
    return tables


@pytest.mark.parametrize(
    "path", ["README.md", *sorted(glob.glob("docs/*.md", root_dir=ROOT))], ids=str
)
def test_markdown_tables_have_one_header_each(path):
    """Tables run together render as one, without the headings between them (the
    README's eight per-user result tables once did, as one table of 90 rows): each
    table's second row is its separator, and no row comes twice (a header row that
    comes back is the sign of another table glued on)."""
    for first, rows in markdown_tables((ROOT / path).read_text(encoding="utf-8")):
        where = f"{path}:{first}"
        assert len(rows) >= 2 and _SEPARATOR.fullmatch(rows[1]), f"{where}: no separator"
        assert not any(_SEPARATOR.fullmatch(r) for r in rows[2:]), f"{where}: 2 separators"
        twice = sorted({r for r in rows if rows.count(r) > 1})
        assert not twice, f"{where}: rows that come twice (tables run together?): {twice}"
