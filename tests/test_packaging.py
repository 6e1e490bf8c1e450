"""The wheel: what a ``pip install`` of the package puts on a machine. It must carry
every scene and mesh the envs load, the C templates the NMPC compiles, the shipped
checkpoints and the ``py.typed`` markers (PEP 561), and install exactly the three
top-level packages the README names."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _clean_copy(dest: Path) -> Path:
    """The sources a wheel is built from, copied without the checkout's build caches
    (``build/``, ``*.egg-info``: setuptools would take their stale file lists)."""
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, dest / name)
    skip = shutil.ignore_patterns("__pycache__", "*.so", "*.egg-info")
    for package in ("jaco_env", "policies", "benchmarks"):
        shutil.copytree(ROOT / package, dest / package, ignore=skip)
    return dest


def test_the_wheel_carries_every_data_file_and_the_typing_markers(tmp_path):
    (tmp_path / "src").mkdir()
    src = _clean_copy(tmp_path / "src")
    pip = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
    out = tmp_path / "wheel"
    subprocess.run([*pip, str(src), "-w", str(out)], check=True, capture_output=True)
    (wheel,) = out.glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    wanted = [
        *ROOT.glob("jaco_env/assets/*.xml"),
        *ROOT.glob("jaco_env/assets/meshes/*.stl"),
        *ROOT.glob("policies/nmpc/c/*.c"),
        *ROOT.glob("policies/checkpoints/*.json"),
        ROOT / "jaco_env/py.typed",
        ROOT / "policies/py.typed",
    ]
    missing = [str(p.relative_to(ROOT)) for p in wanted if str(p.relative_to(ROOT)) not in names]
    assert not missing, missing
    assert any(n.endswith("scene_drink.xml") for n in names)  # the newest scenes too
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"jaco_env", "policies", "benchmarks"}


def test_the_citation_file_names_this_version_and_the_thesis():
    yaml = pytest.importorskip("yaml")
    tomllib = pytest.importorskip("tomllib")  # Python 3.11 on

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert str(cff["version"]) == project["version"]
    assert cff["authors"] and cff["title"].startswith("jaco-env")
    (thesis,) = cff["references"]
    assert thesis["type"] == "thesis" and thesis["year"] == 2021
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert f"version = {{{project['version']}}}" in readme  # the BibTeX block agrees
