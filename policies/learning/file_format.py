"""Reading the files of saved assistants (checkpoints, sidecars) with errors that name
the file and what is wrong with it."""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


def read_checked(
    path: str | Path,
    kind: str,
    fmt: str,
    keys: Sequence[str],
    read: Callable[[Path], Any],
    problem: Callable[[Exception], str],
) -> dict[str, Any]:
    """``read(path)`` if it gives a dict with ``format == fmt`` and every entry of ``keys``.

    Args:
        path: the file.
        kind: what the file is, for the errors ("checkpoint", "sidecar").
        fmt: the expected ``format`` entry.
        keys: the entries the caller needs.
        read: reads the file's content.
        problem: what is wrong with the file, from the exception ``read`` raised.

    Raises:
        ValueError: naming the file and the problem.
    """
    try:
        content = read(Path(path))
    except Exception as exc:
        raise ValueError(f"{path}: not a {fmt} {kind}: {problem(exc)}") from exc
    if not isinstance(content, dict):
        raise ValueError(f"{path}: not a {fmt} {kind}: it holds a {type(content).__name__}")
    if content.get("format") != fmt:
        raise ValueError(f"{path}: not a {fmt} {kind} (format {content.get('format')!r})")
    missing = [k for k in keys if k not in content]
    if missing:
        raise ValueError(f"{path}: the {kind} lacks {', '.join(missing)}")
    return content


def check_archive(path: str | Path) -> None:
    """Refuse ``path`` unless it is a zip archive whose every entry passes its CRC.

    Raises:
        ValueError: naming the file and the first damaged entry.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ValueError(f"{path}: damaged zip archive ({exc})") from exc
    except Exception as exc:  # zlib errors on a corrupted deflate stream
        raise ValueError(f"{path}: damaged zip archive ({type(exc).__name__}: {exc})") from exc
    if bad is not None:
        raise ValueError(f"{path}: damaged file: entry {bad!r} fails its CRC check")


__all__ = ["check_archive", "read_checked"]
