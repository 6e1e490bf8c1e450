"""Compile CasADi functions to a shared library once and cache it on disk.

The cache key hashes the serialized functions, the compiler command and the CasADi
version, so any change of formulation or options builds a new library. Libraries are
written to a temporary file and moved into place with ``os.replace`` (atomic), under
an advisory file lock so concurrent processes build each library once. Without a
working C compiler the uncompiled functions are returned with a warning.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import casadi as ca

#: Environment variable that overrides the cache directory.
CACHE_ENV_VAR = "JACO_ENV_CACHE"
#: ``-march=native`` makes the preparation ~18 % faster (N = 10) at no extra build
#: time; the cache key then includes the CPU model, so a shared cache stays safe.
DEFAULT_FLAGS = ("-O2", "-march=native", "-fPIC", "-shared")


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


def _build(
    functions: Sequence[ca.Function],
    name: str,
    target: Path,
    compiler: str,
    flags: Sequence[str],
    extra_source: str = "",
) -> None:
    """Generate C for ``functions`` (plus ``extra_source``, appended to the same
    translation unit), compile it to a temp file, move it to ``target``."""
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
        os.replace(tmp_lib, target)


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
        (whether the library already existed), ``path`` and ``build_s``.
    """
    info: dict = {"compiled": False, "cached": False, "path": None, "build_s": 0.0}
    exe = shutil.which(compiler)
    if exe is None:
        warnings.warn(
            f"C compiler {compiler!r} not found: the NMPC runs uncompiled (much slower)",
            RuntimeWarning,
            stacklevel=3,
        )
        return list(functions), info
    folder = cache_dir(directory)
    folder.mkdir(parents=True, exist_ok=True)
    key = cache_key(functions, compiler, flags, extra_source)
    lib = folder / f"{name}_{key}.so"
    info["path"] = str(lib)
    info["cached"] = lib.exists()
    if not info["cached"]:
        import time

        t0 = time.perf_counter()
        try:
            with _file_lock(folder / f"{name}_{key}.lock"):
                if not lib.exists():  # another process may have built it meanwhile
                    _build(functions, name, lib, exe, flags, extra_source)
        except (OSError, RuntimeError) as err:
            warnings.warn(
                f"building the NMPC library failed ({err}); running uncompiled",
                RuntimeWarning,
                stacklevel=3,
            )
            return list(functions), info
        info["build_s"] = time.perf_counter() - t0
    info["compiled"] = True
    return [ca.external(f.name(), str(lib)) for f in functions], info
