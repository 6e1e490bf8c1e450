"""Command lines from argument dataclasses (CleanRL style, without tyro), run names and
run directories for the training experiments.

Each field of the dataclass becomes ``--field-name``; its one-line docstring (the
string literal under the field) is the help text, its default the default. Booleans
get ``--flag/--no-flag``; tuples take several values; a ``Literal`` lists its choices.
A float must be finite, and a class attribute ``MINIMUMS`` (field -> least value) is
checked, each with an argparse error naming the flag.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import json
import math
import textwrap
import time
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

#: Directory of all training outputs (git-ignored).
RUNS_DIR = Path("runs")


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> the docstring written under it in the class body."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _scalar_type(tp: Any):
    """The callable argparse converts with, for ``int``, ``float``, ``str`` and
    ``X | None``."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    return tp


def parse_args(cls: type[T], argv: list[str] | None = None) -> T:
    """Parse a command line into an instance of the dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    parser = argparse.ArgumentParser(
        description=(inspect.getdoc(inspect.getmodule(cls)) or "").split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        # argparse %-formats help strings (``%(default)s``): a literal ``%`` in a
        # docstring ("95 % of the runs") must be doubled or ``--help`` crashes.
        help_text = docs.get(f.name, "").replace("%", "%%")
        kwargs: dict[str, Any] = {"default": default, "help": help_text}
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(tp) is tuple:
            kwargs.update(nargs="+", type=typing.get_args(tp)[0])
        elif typing.get_origin(tp) is typing.Literal:
            choices = typing.get_args(tp)
            kwargs.update(choices=choices, type=type(choices[0]))
        else:
            kwargs["type"] = _scalar_type(tp)
        parser.add_argument(flag, dest=f.name, **kwargs)
    ns = vars(parser.parse_args(argv))
    minimums = getattr(cls, "MINIMUMS", {})
    for f in dataclasses.fields(cls):
        if typing.get_origin(hints[f.name]) is tuple:
            ns[f.name] = tuple(ns[f.name])
        flag, value = "--" + f.name.replace("_", "-"), ns[f.name]
        if isinstance(value, float) and not math.isfinite(value):
            parser.error(f"{flag} must be a finite number, got {value}")
        low = minimums.get(f.name)
        if low is not None and value is not None and value < low:
            parser.error(f"{flag} must be >= {low}, got {value}")
    return cls(**ns)


def run_name(env_id: str, experiment: str, seed: int) -> str:
    """``env__experiment__seed__time`` (CleanRL's run naming)."""
    return f"{env_id}__{experiment}__{seed}__{int(time.time())}"


def make_run_dir(name: str, args: Any, root: Path = RUNS_DIR) -> Path:
    """Create ``root/name`` (``name-2``, ``name-3``, ... if it exists: two runs started
    in the same second never share a directory) and write the arguments to
    ``args.json`` in it."""
    root.mkdir(parents=True, exist_ok=True)
    path, n = root / name, 1
    while True:
        try:
            path.mkdir()
            break
        except FileExistsError:
            n += 1
            path = root / f"{name}-{n}"
    (path / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2) + "\n")
    return path


__all__ = ["RUNS_DIR", "field_docs", "make_run_dir", "parse_args", "run_name"]
