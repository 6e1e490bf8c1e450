"""Pickling and deep copies of the NMPC (for ``SubprocVecEnv``, Ray actors, saved
wrappers): the compiled back end holds ctypes pointers bound to the buffers'
addresses, so a copy is rebuilt from its ``config`` (loading the cached library) and
then given the original's memory: the buffers, the back end's warm start and every
other attribute, written in place where the new instance already has an array of that
shape (those may be bound into compiled calls). The copy then acts bitwise like the
original from the same inputs."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


class RebuiltOnUnpickle:
    """Mixin for a class with ``config``, ``_buf`` (a dataclass of arrays) and
    ``_backend`` (with ``save``/``load``, ``status``, ``restarted``, ``fresh``); it
    implements ``_build_from_config(config)``."""

    #: Attributes rebuilt from the config, not pickled: the back end and the buffers
    #: (their state is carried over in place) and the command filter bound to them
    #: (no state between calls).
    _UNPICKLED = ("_backend", "_buf", "_command_filter")

    def _build_from_config(self, config) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def __getstate__(self) -> dict[str, Any]:
        state = {k: v for k, v in self.__dict__.items() if k not in self._UNPICKLED}
        buf = self._buf
        state["_buf"] = {f.name: getattr(buf, f.name).copy() for f in dataclasses.fields(buf)}
        b = self._backend
        state["_backend"] = (b.save(), b.status, b.restarted, b.fresh)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        self._build_from_config(state["config"])
        for name, value in state.pop("_buf").items():
            getattr(self._buf, name)[...] = value
        memory, status, restarted, fresh = state.pop("_backend")
        self._backend.load(memory)
        self._backend.status, self._backend.restarted, self._backend.fresh = (
            status,
            restarted,
            fresh,
        )
        for key, value in state.items():
            mine = self.__dict__.get(key)
            if (
                isinstance(mine, np.ndarray)
                and isinstance(value, np.ndarray)
                and mine.shape == value.shape
                and mine.dtype == value.dtype
            ):
                mine[...] = value
            else:
                self.__dict__[key] = value


__all__ = ["RebuiltOnUnpickle"]
