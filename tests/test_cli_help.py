"""``--help`` of every runnable module of ``benchmarks/`` prints its usage and exits 0.

A runnable module is one with ``if __name__ == "__main__"`` or a ``main(argv)``; the
list is found from the files, so a new script is covered without editing this test.
``main(["--help"])`` runs in-process (argparse exits with ``SystemExit(0)``); a module
with a ``__main__`` block but no ``main`` runs as ``python -m`` in a subprocess.
"""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"

_MAIN_DEF = re.compile(r"^def main\(", re.MULTILINE)
_MAIN_GUARD = re.compile(r"^if __name__ == ['\"]__main__['\"]", re.MULTILINE)


def runnable_modules() -> list[tuple[str, bool]]:
    """``(module name, has main())`` for each runnable ``benchmarks/*.py``."""
    out = []
    for path in sorted(BENCHMARKS.glob("*.py")):
        text = path.read_text(encoding="utf-8")
        has_main = bool(_MAIN_DEF.search(text))
        if has_main or _MAIN_GUARD.search(text):
            out.append((f"benchmarks.{path.stem}", has_main))
    return out


MODULES = runnable_modules()


def test_runnable_modules_found():
    names = {name for name, _ in MODULES}
    assert {"benchmarks.perception", "benchmarks.pickup", "benchmarks.reaching"} <= names


@pytest.mark.parametrize(("name", "has_main"), MODULES, ids=[n for n, _ in MODULES])
def test_help_exits_zero(name, has_main, capsys):
    if has_main:
        main = importlib.import_module(name).main
        try:
            code = main(["--help"])
        except SystemExit as exc:
            code = exc.code
        out = capsys.readouterr().out
    else:
        env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
        proc = subprocess.run(
            [sys.executable, "-m", name, "--help"],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        code, out = proc.returncode, proc.stdout
        assert not proc.stderr.strip().endswith("Error"), proc.stderr
    assert code in (0, None), f"{name} --help exited with {code}"
    assert out.strip(), f"{name} --help printed nothing"


def test_percent_in_field_help_is_escaped(capsys):
    """A literal ``%`` in a field's docstring reaches the help text as written."""
    from dataclasses import dataclass

    from benchmarks._args import parse_args

    @dataclass
    class Args:
        share: float = 0.5
        """share of the runs, 50 % by default"""

    with pytest.raises(SystemExit) as exc:
        parse_args(Args, ["--help"])
    assert exc.value.code == 0
    assert "50 % by default" in " ".join(capsys.readouterr().out.split())
