"""The one way from observation to action: :class:`Policy`, the base of the package's
policies, in the Stable-Baselines3 convention.

``predict(observation, state=None, episode_start=None, deterministic=True)`` returns
``(action, state)`` and is written once, here. A subclass implements ``_predict(obs,
deterministic)`` for one observation (a dict of unbatched entries) and, if it keeps
anything between calls, ``reset()``:

- one observation: a true ``episode_start`` (a bool or one flag) calls ``reset()``
  first; the action is (7,) float32;
- a batch (``observation["observation"]`` is (B, n), a vector env): every row is its
  own episode and the actions are (B, 7) float32. A stateless policy (``stateful =
  False``) is applied row by row, or all at once through ``_predict_batch``. A stateful
  one that can save and restore its memory (``_save_memory`` / ``_load_memory``, the
  NMPC's warm start) keeps one memory per row, a row starting fresh (``reset``) where
  its ``episode_start`` is true; any other stateful one answers a batch of one as one
  observation, and a larger batch needs one policy per env (the error says so).

``state`` is passed through (the policies keep their own memory); ``deterministic``
matters to the learned ones only (the package's policies act deterministically unless
told otherwise).
"""

from __future__ import annotations

import numpy as np

from policies.core.observation import is_episode_start, require_keys


def batch_size(observation, who: str = "predict") -> int | None:
    """B of a batch of dict observations (``observation["observation"]`` is (B, n)),
    None for one observation; ``who`` names the caller in the errors.

    Raises:
        TypeError: not a dict observation.
        KeyError: no ``observation`` entry.
        ValueError: ``observation`` neither (n,) nor (B, n).
    """
    require_keys(observation, ("observation",), who)
    shape = np.shape(observation["observation"])
    if len(shape) == 1:
        return None
    if len(shape) == 2:
        return int(shape[0])
    raise ValueError(f"'observation' must have shape (n,) or (B, n), got {shape}")


def episode_starts(episode_start, n: int) -> np.ndarray:
    """SB3's ``episode_start`` of a batch of ``n`` as (n,) bools (None: no row starts)."""
    if episode_start is None:
        return np.zeros(n, dtype=bool)
    return np.asarray(episode_start, dtype=bool).reshape(n)


def batch_row(observation: dict, i: int) -> dict:
    """Row ``i`` of a batch of dict observations."""
    return {k: np.asarray(v)[i] for k, v in observation.items()}


class Policy:
    """Base of the policies (module docstring)."""

    #: The policy keeps something between calls (a warm start, a belief, a phase).
    stateful: bool = True

    def reset(self) -> None:
        """Forget the episode (called on ``episode_start``)."""

    def _predict(self, observation: dict, deterministic: bool) -> np.ndarray:
        """The action (7,) for one observation."""
        raise NotImplementedError

    def _save_memory(self):
        """A stateful policy's memory between calls (for batches: one per row); None:
        the policy cannot save it and takes one episode at a time."""
        return None

    def _load_memory(self, memory) -> None:
        """Restore a :meth:`_save_memory`."""
        raise NotImplementedError

    def _predict_batch(self, observation: dict, deterministic: bool) -> np.ndarray:
        """The actions (B, 7) of a batch, for a stateless policy: row by row unless a
        subclass computes them at once."""
        n = batch_size(observation)
        return np.stack([self._predict(batch_row(observation, i), deterministic) for i in range(n)])

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 ``predict``: ``(action, state)`` (module docstring)."""
        n = batch_size(observation, f"{type(self).__name__}.predict")
        if n is None:
            if is_episode_start(episode_start):
                self.reset()
            return np.asarray(self._predict(observation, deterministic), np.float32), state
        if not self.stateful:
            return np.asarray(self._predict_batch(observation, deterministic), np.float32), state
        if type(self)._save_memory is not Policy._save_memory:
            return self._predict_rows(observation, n, episode_start, deterministic), state
        if n != 1:
            raise ValueError(
                f"{type(self).__name__} keeps one episode's memory: pass one observation "
                f"at a time (one policy per env of a vector env), got a batch of {n}"
            )
        if is_episode_start(episode_start):
            self.reset()
        action = self._predict(batch_row(observation, 0), deterministic)
        return np.asarray(action, np.float32).reshape(1, -1), state

    def _predict_rows(self, observation, n: int, episode_start, deterministic) -> np.ndarray:
        """A batch of a stateful policy with a saved memory per row."""
        starts = episode_starts(episode_start, n)
        memories = self.__dict__.setdefault("_row_memory", {})
        out = np.zeros((n, 7), dtype=np.float32)
        for i in range(n):
            memory = None if starts[i] else memories.get(i)
            if memory is None:
                self.reset()
            else:
                self._load_memory(memory)
            out[i] = self._predict(batch_row(observation, i), deterministic)
            memories[i] = self._save_memory()
        return out


__all__ = ["Policy", "batch_row", "batch_size", "episode_starts"]
