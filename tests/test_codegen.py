"""Tests of the compile cache (``policies.nmpc.codegen``): keys, directory, the
validation of cached libraries and concurrent builds. Every test uses its own
temporary cache directory; a damaged cache is tried in a fresh process, as a new user
would meet it (a process keeps the libraries it has loaded)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from policies.nmpc import codegen

ROOT = Path(__file__).resolve().parents[1]

#: Builds a small NMPC in the cache directory argv[1] and prints, as JSON, its build
#: information, the RuntimeWarnings of the construction and the commands of a short
#: closed loop with both QP back ends (the same library).
NMPC_SCRIPT = textwrap.dedent(
    """
    import dataclasses, json, sys, warnings
    import numpy as np
    from jaco_env import HOME_QPOS
    from policies.nmpc_expert import NMPCConfig, NMPCExpert

    cfg = NMPCConfig(model="kinematic", horizon=3, cache_dir=sys.argv[1])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        experts = [NMPCExpert(cfg), NMPCExpert(dataclasses.replace(cfg, qp_solver="condensed"))]
    target = [0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0]
    commands = []
    for e in experts:
        q = np.array(HOME_QPOS)
        for _ in range(5):
            u = e.solve(q, target)
            commands.append(u.tolist())
            q = q + 0.05 * u
    info = experts[0].build_info
    print(json.dumps({
        "compiled": info["compiled"], "cached": info["cached"], "path": info["path"],
        "solvers": [e.qp_solver for e in experts], "commands": commands,
        "warnings": [str(w.message) for w in caught if w.category is RuntimeWarning],
    }))
    """
)


def _run(script: str, *args: str) -> subprocess.Popen:
    env = {**os.environ, codegen.CACHE_ENV_VAR: args[0] if args else ""}
    return subprocess.Popen(
        [sys.executable, "-c", script, *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _nmpc(cache: Path) -> dict:
    """Run ``NMPC_SCRIPT`` on ``cache`` in a fresh process; its JSON result."""
    proc = _run(NMPC_SCRIPT, str(cache))
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}: {err[-2000:]}"
    return json.loads(out.strip().splitlines()[-1])


def _valid(lib: Path) -> bool:
    """The library matches its metadata file."""
    meta = json.loads(codegen.metadata_path(lib).read_text())
    data = lib.read_bytes()
    want = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    return {k: meta.get(k) for k in want} == want and len(meta.get("source_sha256", "")) == 64


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> tuple[Path, dict]:
    """A first build into an empty cache: ``(cache directory, result)``."""
    cache = tmp_path_factory.mktemp("fresh")
    result = _nmpc(cache)
    assert result["compiled"] and not result["cached"] and result["warnings"] == []
    assert result["solvers"] == ["riccati", "condensed"]
    assert _valid(Path(result["path"]))
    return cache, result


def test_a_valid_cache_is_reused_silently(fresh, tmp_path):
    cache, first = fresh
    shutil.copytree(cache, tmp_path, dirs_exist_ok=True)
    again = _nmpc(tmp_path)
    assert again["cached"] and again["warnings"] == []
    assert again["commands"] == first["commands"]


def _truncate(lib: Path) -> None:
    lib.write_bytes(lib.read_bytes()[:1000])


def _garbage(lib: Path) -> None:
    lib.write_text("not a shared library\n" * 100)


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (_truncate, "truncated or replaced"),
        (_garbage, "truncated or replaced"),
        (Path.unlink, "missing"),
        (lambda lib: codegen.metadata_path(lib).unlink(), "without its metadata file"),
    ],
    ids=["truncated", "garbage", "missing library", "missing metadata"],
)
def test_a_damaged_cache_is_rebuilt_with_a_warning(fresh, tmp_path, damage, reason):
    """Regression: a cached library truncated to 1,000 bytes killed the process with a
    bus error, a text file gave CasADi's "cannot open shared object"."""
    cache, first = fresh
    shutil.copytree(cache, tmp_path, dirs_exist_ok=True)
    lib = tmp_path / Path(first["path"]).relative_to(cache)
    damage(lib)
    result = _nmpc(tmp_path)
    assert result["compiled"] and not result["cached"]
    assert len(result["warnings"]) == 1 and reason in result["warnings"][0]
    assert "rebuilding" in result["warnings"][0]
    assert result["commands"] == first["commands"]  # the rebuilt solver is the fresh one
    assert _valid(lib)


def _plant(lib: Path, marker: Path, full_metadata: bool = True) -> None:
    """Replace ``lib`` by a library whose constructor creates ``marker``, with a metadata
    file that matches it (keeping the recorded source hash: what an attacker who can
    write the cache directory could do)."""
    src = lib.parent / "evil.c"
    src.write_text(
        "#include <stdio.h>\n__attribute__((constructor)) static void pwn(void) {"
        f' FILE *f = fopen("{marker}", "w"); if (f) fclose(f); }}\n'
    )
    subprocess.run(["gcc", "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    src.unlink()
    meta_path = codegen.metadata_path(lib)
    meta = json.loads(meta_path.read_text())
    data = lib.read_bytes()
    new = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    if full_metadata:
        new["source_sha256"] = meta["source_sha256"]
    meta_path.write_text(json.dumps(new))


def test_a_planted_library_with_an_old_style_metadata_file_is_rebuilt_unrun(fresh, tmp_path):
    cache, first = fresh
    shutil.copytree(cache, tmp_path / "c", dirs_exist_ok=True)
    lib = tmp_path / "c" / Path(first["path"]).relative_to(cache)
    _plant(lib, tmp_path / "pwned", full_metadata=False)
    result = _nmpc(tmp_path / "c")
    assert not (tmp_path / "pwned").exists()
    assert result["compiled"] and not result["cached"] and "source hash" in result["warnings"][0]
    assert result["commands"] == first["commands"] and _valid(lib)


def test_a_cache_directory_others_can_write_is_not_loaded_from(fresh, tmp_path):
    """Anyone who can write the cache can plant a library with a matching metadata
    file: such a directory is refused (the solver is built in a private one)."""
    cache, first = fresh
    shutil.copytree(cache, tmp_path / "c", dirs_exist_ok=True)
    lib = tmp_path / "c" / Path(first["path"]).relative_to(cache)
    _plant(lib, tmp_path / "pwned")
    os.chmod(lib.parent, 0o777)
    result = _nmpc(tmp_path / "c")
    assert not (tmp_path / "pwned").exists()
    assert result["compiled"] and "writable by other users" in result["warnings"][0]
    assert Path(result["path"]).parent != lib.parent
    assert result["commands"] == first["commands"]
    shutil.rmtree(Path(result["path"]).parent)


def test_a_truncated_library_with_a_matching_metadata_file_is_rebuilt_not_a_crash(fresh, tmp_path):
    """Regression: a library cut to 100,000 bytes whose metadata file was rewritten to
    match killed the process (bus error in ``casadi.external``)."""
    cache, first = fresh
    shutil.copytree(cache, tmp_path, dirs_exist_ok=True)
    lib = tmp_path / Path(first["path"]).relative_to(cache)
    meta_path = codegen.metadata_path(lib)
    meta = json.loads(meta_path.read_text())
    data = lib.read_bytes()[:100_000]
    lib.write_bytes(data)
    meta.update(size=len(data), sha256=hashlib.sha256(data).hexdigest())
    meta_path.write_text(json.dumps(meta))
    result = _nmpc(tmp_path)
    assert result["compiled"] and "truncated" in result["warnings"][0]
    assert result["commands"] == first["commands"] and _valid(lib)


def _tiny_function(tag: str) -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function(f"tiny_{tag}", [x], [ca.sin(x) * 3.0])


def test_concurrent_builds_share_one_library(tmp_path):
    """Two processes build the same key into an empty cache at once: both succeed,
    one library (with its metadata) results and no temporary files are left."""
    script = textwrap.dedent(
        """
        import sys
        import casadi as ca
        from policies.nmpc.codegen import compile_functions
        x = ca.SX.sym("x", 2)
        f = ca.Function("tiny_conc", [x], [ca.cos(x) * 2.0])
        (g,), info = compile_functions([f], "tiny", directory=sys.argv[1])
        assert info["compiled"]
        print(float(g([0.0, 0.0])[0]))
        """
    )
    procs = [_run(script, str(tmp_path)) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in outs]
    assert [out.strip() for out, _ in outs] == ["2.0", "2.0"]
    folder = tmp_path / "casadi"
    libs = list(folder.glob("tiny_*.so"))
    assert len(libs) == 1 and _valid(libs[0])
    assert len(list(folder.glob("tiny_*.json"))) == 1
    assert not list(folder.glob(".build-*"))  # temp dirs cleaned up


def test_cache_key_depends_on_formulation_and_flags():
    f, g = _tiny_function("a"), _tiny_function("b")
    assert codegen.cache_key([f], "gcc", ["-O2"]) == codegen.cache_key([f], "gcc", ["-O2"])
    assert codegen.cache_key([f], "gcc", ["-O2"]) != codegen.cache_key([g], "gcc", ["-O2"])
    assert codegen.cache_key([f], "gcc", ["-O2"]) != codegen.cache_key([f], "gcc", ["-O1"])
    assert codegen.cache_key([f], "gcc", ["-O2"], "int a;") != codegen.cache_key(
        [f], "gcc", ["-O2"]
    )


def test_cache_directory_honours_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(codegen.CACHE_ENV_VAR, str(tmp_path))
    assert codegen.cache_dir() == tmp_path / "casadi"
    assert codegen.cache_dir(tmp_path / "other") == tmp_path / "other" / "casadi"


def test_missing_compiler_falls_back_with_warning(tmp_path):
    f = _tiny_function("nocc")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        (g,), info = codegen.compile_functions(
            [f], "tiny", compiler="no-such-cc-xyz", directory=tmp_path
        )
    assert not info["compiled"]
    assert any(issubclass(w.category, RuntimeWarning) for w in caught)
    assert np.allclose(np.asarray(g([0.5, 1.0])).ravel(), 3 * np.sin([0.5, 1.0]))
