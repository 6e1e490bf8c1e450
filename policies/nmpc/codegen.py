"""Compile CasADi functions (plus hand-written C) to a shared library, cached on disk.

The cache key hashes the serialized functions, the extra C source, the compiler
command and the CasADi version, so any change of formulation or options builds a new
library. Each library is written to a temporary file and moved into place with
``os.replace`` (atomic), under an advisory file lock so that concurrent processes build
it once, together with a small metadata file (size and SHA-256 of the library). A
cached library is loaded only if it matches its metadata; a truncated, overwritten or
orphaned one is rebuilt with a warning (loading a truncated shared object can kill the
process with a bus error). Without a working C compiler the uncompiled functions are
returned with a warning.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import casadi as ca

#: Environment variable that overrides the cache directory.
CACHE_ENV_VAR = "JACO_ENV_CACHE"
#: ``-march=native`` makes the preparation ~18 % faster (N = 10) at no extra build
#: time; the cache key then includes the CPU model, so a shared cache stays safe.
DEFAULT_FLAGS = ("-O2", "-march=native", "-fPIC", "-shared")
#: ``_check`` result for a library that was never built (no warning: a first build).
_NOT_BUILT = "not built"


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    """The directory holding compiled solvers: ``override``, ``$JACO_ENV_CACHE`` or
    ``$XDG_CACHE_HOME/jaco_env`` (default ``~/.cache/jaco_env``), plus ``/casadi``."""
    if override is not None:
        root = Path(override)
    elif os.environ.get(CACHE_ENV_VAR):
        root = Path(os.environ[CACHE_ENV_VAR])
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg) if xdg else Path.home() / ".cache") / "jaco_env"
    return root / "casadi"


def _cpu_model() -> str:
    """CPU model name (Linux ``/proc/cpuinfo``), for keys of ``-march=native`` builds."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("model name", "flags")):
                    return line.strip()
    except OSError:
        pass
    return platform.processor()


def cache_key(
    functions: Sequence[ca.Function],
    compiler: str,
    flags: Sequence[str],
    extra_source: str = "",
) -> str:
    """Hash of the serialized functions, the extra C source, compiler, flags, platform
    and CasADi version (plus the CPU model when the flags tune for the host CPU)."""
    h = hashlib.sha256()
    cpu = _cpu_model() if any("native" in f for f in flags) else ""
    for part in (ca.__version__, compiler, " ".join(flags), platform.machine(), sys.platform, cpu):
        h.update(part.encode())
        h.update(b"\0")
    for f in functions:
        h.update(f.serialize().encode())
        h.update(b"\0")
    h.update(extra_source.encode())
    return h.hexdigest()[:24]


@contextlib.contextmanager
def _file_lock(path: Path) -> Iterator[None]:
    """Exclusive advisory lock on ``path`` (POSIX ``flock``; no-op elsewhere)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(path, "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _digest(path: Path) -> dict:
    """Size and SHA-256 of a file (the library's metadata)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return {"size": path.stat().st_size, "sha256": h.hexdigest()}


def metadata_path(library: str | os.PathLike) -> Path:
    """The metadata file written next to a cached library."""
    return Path(library).with_suffix(".json")


def _check(lib: Path) -> str | None:
    """None if ``lib`` matches its metadata, else what is wrong with the cache entry."""
    meta = metadata_path(lib)
    if not lib.exists():
        return "missing (its metadata file is there)" if meta.exists() else _NOT_BUILT
    try:
        want = json.loads(meta.read_text())
    except FileNotFoundError:
        return "without its metadata file"
    except (OSError, ValueError) as err:
        return f"with an unreadable metadata file ({err})"
    try:
        got = _digest(lib)
    except OSError as err:
        return f"unreadable ({err})"
    if not isinstance(want, dict):
        return "with a malformed metadata file"
    if got["size"] != want.get("size"):
        return f"{got['size']} bytes long, not {want.get('size')} (truncated or replaced)"
    if got["sha256"] != want.get("sha256"):
        return "changed since it was built (SHA-256 mismatch)"
    return None


def _build(
    functions: Sequence[ca.Function],
    name: str,
    target: Path,
    compiler: str,
    flags: Sequence[str],
    extra_source: str = "",
) -> None:
    """Generate C for ``functions`` (plus ``extra_source``, appended to the same
    translation unit), compile it to a temp file, move it and its metadata into place."""
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        src = Path(gen.generate(tmp + os.sep))
        if extra_source:
            with open(src, "a") as fh:
                fh.write(extra_source)
        tmp_lib = Path(tmp) / f"{name}.so"
        cmd = [compiler, *flags, str(src), "-o", str(tmp_lib), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {src.name} failed: {proc.stderr[-2000:]}")
        tmp_meta = Path(tmp) / f"{name}.json"
        tmp_meta.write_text(json.dumps(_digest(tmp_lib)))
        os.replace(tmp_lib, target)
        os.replace(tmp_meta, metadata_path(target))


def _uncompiled(functions: Sequence[ca.Function], info: dict, why: str):
    """The fallback: the uncompiled functions, with a warning saying why."""
    warnings.warn(
        f"{why}: the NMPC runs uncompiled (much slower)",
        RuntimeWarning,
        stacklevel=5,  # the caller of NMPCExpert()
    )
    return list(functions), info


def compile_functions(
    functions: Sequence[ca.Function],
    name: str,
    *,
    compiler: str = "gcc",
    flags: Sequence[str] = DEFAULT_FLAGS,
    directory: str | os.PathLike | None = None,
    extra_source: str = "",
) -> tuple[list[ca.Function], dict]:
    """Compiled (and cached) versions of ``functions``, or the originals as fallback.

    Args:
        functions: CasADi functions with distinct names.
        name: stem of the library file (the cache key is appended).
        compiler: C compiler executable.
        flags: compiler flags; must produce a shared library.
        directory: cache directory override (see ``cache_dir``).
        extra_source: hand-written C appended to the generated file (it can call the
            generated functions by name); part of the cache key. Load its symbols
            from ``info["path"]`` (e.g. with ctypes).

    Returns:
        ``(functions, info)`` where ``info`` holds ``compiled`` (bool), ``cached``
        (whether a valid library was already there), ``path`` and ``build_s``.
    """
    info: dict = {"compiled": False, "cached": False, "path": None, "build_s": 0.0}
    exe = shutil.which(compiler)
    if exe is None:
        return _uncompiled(functions, info, f"C compiler {compiler!r} not found")
    folder = cache_dir(directory)
    folder.mkdir(parents=True, exist_ok=True)
    key = cache_key(functions, compiler, flags, extra_source)
    lib = folder / f"{name}_{key}.so"
    info["path"] = str(lib)
    info["cached"] = _check(lib) is None
    if not info["cached"]:
        t0 = time.perf_counter()
        try:
            with _file_lock(folder / f"{name}_{key}.lock"):
                problem = _check(lib)  # another process may have built it meanwhile
                if problem is not None:
                    if problem != _NOT_BUILT:
                        warnings.warn(
                            f"cached NMPC library {lib} is {problem}: rebuilding it",
                            RuntimeWarning,
                            stacklevel=4,  # the caller of NMPCExpert()
                        )
                    _build(functions, name, lib, exe, flags, extra_source)
        except (OSError, RuntimeError) as err:
            return _uncompiled(functions, info, f"building the NMPC library failed ({err})")
        info["build_s"] = time.perf_counter() - t0
    try:
        compiled = [ca.external(f.name(), str(lib)) for f in functions]
    except RuntimeError as err:
        return _uncompiled(functions, info, f"loading the NMPC library {lib} failed ({err})")
    info["compiled"] = True
    return compiled, info
