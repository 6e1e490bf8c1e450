"""Compile CasADi functions (plus hand-written C) to a shared library, cached on disk.

The generated C source (CasADi's code for the functions plus the hand-written C) is
produced in memory first; the cache key hashes that source with the compiler command,
the platform and the CasADi version, so any change of formulation or options builds a
new library, and the library is built from exactly the source that was hashed. Each
library is written to a temporary file and moved into place with ``os.replace``
(atomic), under an advisory file lock so that concurrent processes build it once (a
process that waited for another's build reports it as cached), together with a
metadata file: the library's size and SHA-256 and the source's SHA-256.

Before a cached library is loaded (``dlopen`` runs its constructors, and a truncated
shared object can kill the process with a bus error) it must

- sit in a directory owned by this user and writable by no one else (else the cache is
  refused with a warning and the library is built in a private temporary directory:
  anyone who can write the cache could plant a library with a matching metadata file);
- match its metadata (size, SHA-256, the source hash of this key);
- be a complete ELF file (every segment and the section table inside the file).

A library that fails a check is rebuilt with a warning naming the file. Without a
working C compiler the uncompiled functions are returned with a warning.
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


def generate_source(
    functions: Sequence[ca.Function], name: str = "jaco", extra_source: str = ""
) -> str:
    """The C translation unit of a library: CasADi's code for ``functions`` followed by
    ``extra_source``."""
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    return gen.dump() + extra_source


def _key_of_source(source: str, compiler: str, flags: Sequence[str]) -> str:
    h = hashlib.sha256()
    cpu = _cpu_model() if any("native" in f for f in flags) else ""
    for part in (ca.__version__, compiler, " ".join(flags), platform.machine(), sys.platform, cpu):
        h.update(part.encode())
        h.update(b"\0")
    h.update(source.encode())
    return h.hexdigest()


def cache_key(
    functions: Sequence[ca.Function],
    compiler: str,
    flags: Sequence[str],
    extra_source: str = "",
    name: str = "jaco",
) -> str:
    """Hash of the generated C source (:func:`generate_source`), compiler, flags,
    platform and CasADi version (plus the CPU model when the flags tune for the host
    CPU); 24 hex digits."""
    return _key_of_source(generate_source(functions, name, extra_source), compiler, flags)[:24]


def _elf_problem(path: Path) -> str | None:
    """None if ``path`` is a complete ELF file (every program segment and the section
    header table lie inside it), else what is wrong."""
    import struct

    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(64)
        if len(head) < 52 or head[:4] != b"\x7fELF":
            return "not an ELF shared object"
        wide, order = head[4] == 2, "<" if head[5] == 1 else ">"
        if wide:
            phoff, shoff = struct.unpack_from(order + "QQ", head, 32)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 54)
        else:
            phoff, shoff = struct.unpack_from(order + "II", head, 28)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 42)
        if shoff + shnum * shentsize > size or phoff + phnum * phentsize > size:
            return f"{size} bytes long, shorter than its ELF headers say (truncated)"
        fh.seek(phoff)
        table = fh.read(phnum * phentsize)
    for i in range(phnum):
        entry = table[i * phentsize : (i + 1) * phentsize]
        if wide:
            offset, filesz = (
                struct.unpack_from(order + "Q", entry, 8)[0],
                struct.unpack_from(order + "Q", entry, 32)[0],
            )
        else:
            offset, filesz = (
                struct.unpack_from(order + "I", entry, 4)[0],
                struct.unpack_from(order + "I", entry, 16)[0],
            )
        if offset + filesz > size:
            return f"{size} bytes long, shorter than its segments (truncated)"
    return None


def directory_problem(folder: Path) -> str | None:
    """None if ``folder`` is owned by this user and writable by no one else (POSIX;
    always None elsewhere), else what is wrong with it."""
    if not hasattr(os, "getuid"):  # pragma: no cover - Windows
        return None
    st = folder.stat()
    if st.st_uid != os.getuid():
        return f"owned by another user (uid {st.st_uid})"
    if st.st_mode & 0o022:
        return f"writable by other users (mode {oct(st.st_mode & 0o777)})"
    return None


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


def _check(lib: Path, source_sha256: str = "") -> str | None:
    """None if ``lib`` matches its metadata (and, given, the source hash of its key)
    and is a complete ELF file, else what is wrong with the cache entry."""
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
    if source_sha256 and want.get("source_sha256") != source_sha256:
        return "not recorded as built from this key's source (source hash mismatch)"
    try:
        return _elf_problem(lib)
    except (OSError, ValueError) as err:  # struct.error is a ValueError
        return f"unreadable as ELF ({err})"


def _build(source: str, name: str, target: Path, compiler: str, flags: Sequence[str]) -> None:
    """Compile ``source`` to a temp file, move it and its metadata into place."""
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(source)
        tmp_lib = Path(tmp) / f"{name}.so"
        cmd = [compiler, *flags, str(src), "-o", str(tmp_lib), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {src.name} failed: {proc.stderr[-2000:]}")
        tmp_meta = Path(tmp) / f"{name}.json"
        meta = _digest(tmp_lib)
        meta["source_sha256"] = hashlib.sha256(source.encode()).hexdigest()
        tmp_meta.write_text(json.dumps(meta))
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
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        unsafe = directory_problem(folder)
    except OSError as err:
        unsafe = f"unusable ({err})"
    if unsafe is not None:
        warnings.warn(
            f"NMPC cache directory {folder} is {unsafe}: not loading from it; building "
            "in a private temporary directory instead",
            RuntimeWarning,
            stacklevel=4,
        )
        folder = Path(tempfile.mkdtemp(prefix="jaco_env-casadi-"))
    source = generate_source(functions, name, extra_source)
    source_sha256 = hashlib.sha256(source.encode()).hexdigest()
    key = _key_of_source(source, compiler, flags)[:24]
    lib = folder / f"{name}_{key}.so"
    info["path"] = str(lib)
    info["cached"] = _check(lib, source_sha256) is None
    if not info["cached"]:
        t0 = time.perf_counter()
        try:
            with _file_lock(folder / f"{name}_{key}.lock"):
                problem = _check(lib, source_sha256)  # another process may have built it
                if problem is None:
                    info["cached"] = True  # built by the process we waited for
                else:
                    if problem != _NOT_BUILT:
                        warnings.warn(
                            f"cached NMPC library {lib} is {problem}: rebuilding it",
                            RuntimeWarning,
                            stacklevel=4,  # the caller of NMPCExpert()
                        )
                    _build(source, name, lib, exe, flags)
        except (OSError, RuntimeError) as err:
            return _uncompiled(functions, info, f"building the NMPC library failed ({err})")
        info["build_s"] = time.perf_counter() - t0
    try:
        compiled = [ca.external(f.name(), str(lib)) for f in functions]
    except RuntimeError as err:
        return _uncompiled(functions, info, f"loading the NMPC library {lib} failed ({err})")
    info["compiled"] = True
    return compiled, info
