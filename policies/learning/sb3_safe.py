"""Load a stable-baselines3 ``.zip`` for inference without unpickling anything.

``BaseAlgorithm.load`` reads the archive's ``data`` entry with cloudpickle wherever an
attribute was not JSON-serialisable (the policy class, the spaces, schedules, buffers,
the last observation): a crafted archive runs code in the loading process before any
check. :func:`load_sb3_safely` reads only the JSON text of ``data`` and the tensors of
``policy.pth`` (``torch.load(weights_only=True)``):

- every ``":serialized:"`` payload is ignored; what inference needs is rebuilt from
  the human-readable fields SB3 writes beside it: the policy class is chosen among
  the algorithm's own ``policy_aliases`` by module and name, ``Box`` and ``Dict``
  spaces are parsed from their recorded shape, dtype and bounds, ``activation_fn`` in
  ``policy_kwargs`` from an allow-list of ``torch.nn`` activations;
- the training state (replay and rollout buffers, the last observations, episode
  buffers, schedules, optimiser states, ``pytorch_variables``) is not restored: the
  model predicts exactly like one loaded by SB3 (the tests compare them bitwise on the
  shipped checkpoints) but is not set up to resume training;
- the archive's CRCs are checked first, so a file with damaged bytes is refused with
  its name instead of acting on corrupted weights.

Anything it cannot rebuild from readable fields (a custom policy class, a space other
than ``Box`` or a ``Dict`` of them, a truncated bounds record, a ``policy_kwargs``
entry that is not JSON) raises a ``ValueError`` naming the file and the field. Full
SB3 loading stays available behind ``trusted=True`` in
:func:`policies.learning.learned.load_policy` (``--trust-checkpoint`` on the CLIs), for
archives whose origin the caller vouches for.
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from policies.learning.file_format import check_archive

#: ``torch.nn`` activations a ``policy_kwargs["activation_fn"]`` may name.
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus")
_ACTIVATION_RE = re.compile(r"^<class 'torch\.nn\.modules\.activation\.(\w+)'>$")
_SCHEDULE_RE = re.compile(r"ConstantSchedule\(val=([-+0-9.eE]+|inf|nan)\)")
#: Entries of ``data`` that only training uses: dropped (the algorithm's
#: ``_setup_model`` builds fresh ones where it needs them).
_TRAINING_STATE = {
    "_last_obs": None,
    "_last_episode_starts": None,
    "_last_original_obs": None,
    "ep_info_buffer": None,
    "ep_success_buffer": None,
    "replay_buffer_class": None,
    "replay_buffer_kwargs": {},
    "rollout_buffer_class": None,
    "rollout_buffer_kwargs": {},
    "action_noise": None,
    "train_freq": 1,
}


def _refuse(path: Path, what: str) -> ValueError:
    return ValueError(
        f"{path}: cannot be loaded without unpickling: {what}. Load it with "
        "trusted=True (--trust-checkpoint) only if you trust where the file came from"
    )


def _numbers(text: Any, path: Path, field: str) -> np.ndarray:
    """The array numpy printed as ``text`` (``str(ndarray)`` or a scalar)."""
    if isinstance(text, (int, float)):
        return np.array(float(text))
    if not isinstance(text, str) or "..." in text:
        raise _refuse(path, f"{field} is not recorded in full ({str(text)[:40]!r})")
    tokens = text.replace("[", " ").replace("]", " ").split()
    try:
        return np.array([float(t) for t in tokens])
    except ValueError as exc:
        raise _refuse(path, f"{field} is not a list of numbers ({exc})") from exc


def _box(low: Any, high: Any, shape: Any, dtype: Any, path: Path, field: str) -> spaces.Box:
    try:
        shape = tuple(int(n) for n in shape)
        dtype = np.dtype(str(dtype))
    except (TypeError, ValueError) as exc:
        raise _refuse(path, f"{field} has no readable shape and dtype ({exc})") from exc
    bounds = []
    for name, text in (("low", low), ("high", high)):
        values = _numbers(text, path, f"{field}.{name}")
        if values.size not in (1, int(np.prod(shape))):
            raise _refuse(path, f"{field}.{name} has {values.size} values for shape {shape}")
        bounds.append(np.broadcast_to(values.reshape(-1), (int(np.prod(shape)),)).reshape(shape))
    return spaces.Box(bounds[0].astype(dtype), bounds[1].astype(dtype), shape, dtype)


def _split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets and parentheses."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    parts.append(text[start:].strip())
    return parts


def _dict_space(text: Any, path: Path, field: str) -> spaces.Dict:
    """A ``Dict`` of ``Box`` from its recorded ``repr`` (``{'key': Box(low, high, shape,
    dtype), ...}``)."""
    if not isinstance(text, str):
        raise _refuse(path, f"{field} has no readable sub-spaces")
    boxes = {}
    for match in re.finditer(r"'([^']+)': (\w+)\(", text):
        key, kind = match.group(1), match.group(2)
        if kind != "Box":
            raise _refuse(path, f"{field}[{key!r}] is a {kind}, not a Box")
        depth, i = 1, match.end()
        while depth and i < len(text):
            depth += {"(": 1, ")": -1}.get(text[i], 0)
            i += 1
        args = _split_top(text[match.end() : i - 1])
        if len(args) != 4:
            raise _refuse(path, f"{field}[{key!r}] is not Box(low, high, shape, dtype)")
        low, high, shape, dtype = args
        dims = [d for d in shape.strip("()").split(",") if d.strip()]
        boxes[key] = _box(low, high, dims, dtype, path, f"{field}[{key!r}]")
    if not boxes:
        raise _refuse(path, f"{field} lists no Box sub-spaces")
    return spaces.Dict(boxes)


def _space(entry: Any, path: Path, field: str) -> spaces.Space:
    if not isinstance(entry, dict):
        raise _refuse(path, f"{field} is missing")
    kind = entry.get(":type:", "")
    if kind == "<class 'gymnasium.spaces.box.Box'>":
        return _box(entry.get("low"), entry.get("high"), entry.get("_shape"),
                    entry.get("dtype"), path, field)  # fmt: skip
    if kind == "<class 'gymnasium.spaces.dict.Dict'>":
        return _dict_space(entry.get("spaces"), path, field)
    raise _refuse(path, f"{field} is a {kind or 'unknown type'}, not a Box or a Dict of them")


def _policy_class(algo, entry: Any, path: Path):
    """The class among ``algo.policy_aliases`` that ``entry`` (the serialised
    ``policy_class`` record) describes, by module and name."""
    if isinstance(entry, str):  # saved with a policy alias
        if entry in algo.policy_aliases:
            return algo.policy_aliases[entry]
        raise _refuse(path, f"unknown policy {entry!r} for {algo.__name__}")
    if not isinstance(entry, dict):
        raise _refuse(path, "policy_class is missing")
    init = re.match(r"<function ([\w.]+)\.__init__ at", str(entry.get("__init__", "")))
    for cls in dict.fromkeys(algo.policy_aliases.values()):
        if cls.__module__ != entry.get("__module__"):
            continue
        if init is not None and init.group(1) == cls.__init__.__qualname__.rsplit(".", 1)[0]:
            return cls
        doc = str(entry.get("__doc__", ""))
        if init is None and doc and (cls.__doc__ or "").startswith(doc[:60]):
            return cls
    what = init.group(1) if init else "a class without its own __init__"
    raise _refuse(
        path,
        f"policy_class {entry.get('__module__')}.{what} is not one of {algo.__name__}'s "
        f"policies ({', '.join(sorted(algo.policy_aliases))})",
    )


def _policy_kwargs(entry: Any, path: Path) -> dict[str, Any]:
    if entry is None:
        return {}
    if not isinstance(entry, dict):
        raise _refuse(path, "policy_kwargs is not a dict")
    kwargs = {}
    for key, value in entry.items():
        if key in (":type:", ":serialized:"):
            continue
        if key == "activation_fn" and isinstance(value, str):
            m = _ACTIVATION_RE.match(value)
            if m is None or m.group(1) not in ACTIVATIONS:
                raise _refuse(path, f"policy_kwargs activation_fn {value!r} is not allowed")
            kwargs[key] = getattr(torch.nn, m.group(1))
        elif isinstance(value, str) and value.startswith("<"):
            raise _refuse(path, f"policy_kwargs[{key!r}] is an object ({value[:60]})")
        else:
            kwargs[key] = value
    kwargs.pop("device", None)
    return kwargs


def _schedule_value(entry: Any, default: float) -> Any:
    """A float for a serialised constant schedule (training only: inference ignores it)."""
    if isinstance(entry, (int, float)) or entry is None:
        return entry
    if not isinstance(entry, dict):
        return default
    m = _SCHEDULE_RE.search(str(entry.get("value_schedule", "")))
    return float(m.group(1)) if m else default


def read_archive(path: str | Path) -> tuple[dict, bytes]:
    """The JSON of an SB3 archive's ``data`` entry and the bytes of its ``policy.pth``,
    its CRCs checked first; read once, whichever algorithms are then tried on it.

    Raises:
        ValueError: a damaged archive, a missing entry or a ``data`` that is not a JSON
            object; the message names the file.
    """
    path = Path(path)
    check_archive(path)
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        for needed in ("data", "policy.pth"):
            if needed not in names:
                raise ValueError(f"{path}: not a stable-baselines3 model: no {needed!r} entry")
        try:
            data = json.loads(archive.read("data").decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: its 'data' entry is not JSON ({exc})") from exc
        weights = archive.read("policy.pth")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: its 'data' entry is not a JSON object")
    return data, weights


def load_sb3_safely(algo, path: str | Path, device: str = "cpu", archive=None):
    """An ``algo`` (SB3 class) model built from the readable fields of the archive at
    ``path`` and the weights of its ``policy.pth``, unpickling nothing (module
    docstring); ``archive``: :func:`read_archive`'s result, if the caller read it.

    Raises:
        ValueError: a damaged archive, a field that cannot be rebuilt, or weights that
            do not fit the rebuilt policy; the message names the file.
    """
    path = Path(path)
    data, weights = read_archive(path) if archive is None else archive
    rebuilt = dict(data)
    rebuilt.update(_TRAINING_STATE)
    rebuilt["buffer_size"] = 1  # no replay memory for inference
    policy = _policy_class(algo, data.get("policy_class"), path)
    rebuilt["observation_space"] = _space(data.get("observation_space"), path, "observation_space")
    rebuilt["action_space"] = _space(data.get("action_space"), path, "action_space")
    if not isinstance(rebuilt["action_space"], spaces.Box):
        raise _refuse(path, "action_space is not a Box")
    rebuilt["policy_kwargs"] = _policy_kwargs(data.get("policy_kwargs"), path)
    rebuilt["learning_rate"] = _schedule_value(data.get("learning_rate"), 0.0)
    for key in ("clip_range", "clip_range_vf"):
        if key in data:
            rebuilt[key] = _schedule_value(data[key], 0.2)
    leftovers = [
        k for k, v in rebuilt.items() if isinstance(v, dict) and ":serialized:" in v
    ]  # anything else serialised: unknown to inference, dropped
    for key in leftovers:
        del rebuilt[key]
    if "target_entropy" in data and not isinstance(data["target_entropy"], (int, float)):
        # a numpy scalar (pickled); training only: SAC's default for the action size
        rebuilt["target_entropy"] = -float(np.prod(rebuilt["action_space"].shape))
    for key in ("policy_class", "lr_schedule"):
        rebuilt.pop(key, None)
    try:
        model = algo(policy=policy, env=None, device=device, _init_setup_model=False)
        model.__dict__.update(rebuilt)
        model._setup_model()
    except Exception as exc:
        raise ValueError(
            f"{path}: {algo.__name__} cannot be set up from its readable fields "
            f"({type(exc).__name__}: {exc})"
        ) from exc
    try:
        state = torch.load(io.BytesIO(weights), map_location=device, weights_only=True)
        model.policy.load_state_dict(state, strict=True)
    except Exception as exc:
        raise ValueError(
            f"{path}: its policy weights do not fit a {policy.__name__} on these spaces "
            f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})"
        ) from exc
    model.policy.set_training_mode(False)
    if getattr(model, "use_sde", False):
        model.policy.reset_noise()
    return model


__all__ = ["ACTIVATIONS", "check_archive", "load_sb3_safely", "read_archive"]
