"""Recording a person's episodes in the benchmark's and the imitation data's formats.

:class:`EpisodeRecorder` is fed step by step (``begin`` after a reset, ``step`` after
each ``env.step``, ``end_episode`` when the episode ends) and writes, per episode:

- a row of :func:`policies.trace.episode_metrics` appended to ``DIR/episodes.csv``,
  with the benchmark's columns (``policy, user, seed``, then the metrics), so a
  person's runs sit next to the simulated users' in one table;
- the trajectory as an :class:`policies.learning.dataset.ExpertDataset` ``.npz``
  (``DIR/episode_NNNN.npz``): ``obs`` = the env observation each action answered,
  ``actions`` = the applied actions, for imitation.

The trace is filled as ``benchmarks.reaching_episode.run_episode`` fills it: step
``k`` holds the observation the policy saw, its action and the user's command in it.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jaco_env.robot import STATE_LAYOUT
from jaco_env.users.joystick import COMMAND_LAYOUT
from policies.learning.dataset import ExpertDataset
from policies.trace import STATE_ROWS, VIOLATIONS, EpisodeTrace, episode_metrics

__all__ = ["EpisodeRecorder", "RecordedEpisode"]

#: Name of the metrics table in the output directory.
EPISODES_CSV = "episodes.csv"


@dataclass(frozen=True)
class RecordedEpisode:
    """What :meth:`EpisodeRecorder.end_episode` wrote."""

    row: dict[str, Any]
    """The ``episodes.csv`` row: ``policy, user, seed``, then the metrics."""
    trace: EpisodeTrace
    """The episode's trace."""
    csv_path: Path
    """The table the row was appended to."""
    dataset_path: Path
    """The episode's ``ExpertDataset`` file."""


class EpisodeRecorder:
    """Collects one episode at a time of a teleoperation env and writes it on its end.

    Args:
        out_dir: output directory (created); ``episodes.csv`` is appended to.
        env: the env the episodes run in (its control period, candidates and camera).
        policy: the ``policy`` column (the assistant's name).
        user: the ``user`` column (e.g. ``person:keyboard``).
        meta: extra provenance stored in each dataset's ``meta`` (env id and kwargs).
    """

    def __init__(
        self,
        out_dir: str | Path,
        env,
        policy: str = "teleop_dls",
        user: str = "person",
        meta: dict[str, Any] | None = None,
    ):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.env = env
        self.policy = str(policy)
        self.user = str(user)
        self.meta = dict(meta or {})
        self._obs: dict[str, np.ndarray] | None = None
        self._info: dict[str, Any] = {}
        self._seed: int | None = None
        self._rows: dict[str, list] = {}
        self._records: list = []

    @property
    def steps(self) -> int:
        """Steps recorded in the current episode."""
        return len(self._rows.get("action", ()))

    def begin(self, obs: dict, info: dict, seed: int | None = None) -> None:
        """Start an episode at the observation and ``info`` of ``env.reset(seed=seed)``."""
        self._obs, self._info, self._seed = _copy_obs(obs), dict(info), seed
        keys = (*STATE_ROWS, "qpos", "twist", "axes", "mode", "switch", "action", "goal")
        self._rows = {k: [] for k in (*keys, "viol", "t_policy", "obs", "touch", "filtered")}
        self._records = []

    def step(
        self, action, obs: dict, info: dict, record=None, policy_time_s: float | None = None
    ) -> None:
        """Add one step: ``action`` answered the previous observation, ``obs`` and
        ``info`` are what ``env.step(action)`` returned.

        Args:
            action: the applied action (7,).
            obs: the new observation.
            info: the step's ``info``.
            record: the assistant's :class:`policies.blending.StepRecord` of this step
                (belief, alpha, solve times), or None without one.
            policy_time_s: wall time of the policy's ``predict`` (s), or None.
        """
        if self._obs is None:
            raise RuntimeError("EpisodeRecorder.step before begin")
        rows, prev = self._rows, self._obs
        state, cmd = prev["observation"], prev["user_command"]
        for k in (*STATE_ROWS, "qpos"):
            rows[k].append(np.asarray(state[STATE_LAYOUT[k]], dtype=float))
        rows["twist"].append(np.asarray(cmd[COMMAND_LAYOUT["twist"]], dtype=float))
        rows["axes"].append(np.asarray(cmd[COMMAND_LAYOUT["axes"]], dtype=float))
        rows["mode"].append(int(np.argmax(cmd[COMMAND_LAYOUT["mode_one_hot"]])) + 1)
        n_action = self.env.action_space.shape[0]
        rows["action"].append(np.asarray(action, dtype=float).reshape(-1)[:n_action])
        rows["goal"].append(int(self._info["true_goal_index"]))
        switch_prev = float(self._info["user_switch_time_s"])
        rows["switch"].append(float(info["user_switch_time_s"]) > switch_prev + 1e-12)
        rows["viol"].append(tuple(bool(info[k]) for k in VIOLATIONS))
        goal = self.env.unwrapped.objects[int(info["true_goal_index"])]
        rows["touch"].append(any(n != goal for n in info.get("objects_touched", ())))
        safety = info.get("safety_filter")
        rows["filtered"].append(None if safety is None else bool(safety["intervened"]))
        rows["t_policy"].append(policy_time_s)
        rows["obs"].append(prev)
        self._records.append(record)
        self._obs, self._info = _copy_obs(obs), dict(info)

    def trace(self) -> EpisodeTrace:
        """The current episode as an :class:`EpisodeTrace` (ended or not)."""
        if self._obs is None:
            raise RuntimeError("EpisodeRecorder.trace before begin")
        base = self.env.unwrapped
        rows, final, info = self._rows, self._obs["observation"], self._info
        robot = {k: np.array([*rows[k], final[STATE_LAYOUT[k]]]) for k in STATE_ROWS}
        records = self._records
        assisted = bool(records) and all(r is not None for r in records)
        return EpisodeTrace(
            dt_s=base.control_dt,
            qpos=np.array(rows["qpos"]).reshape(-1, 6),
            **robot,
            action=np.array(rows["action"]).reshape(self.steps, -1),
            user_twist=np.array(rows["twist"]).reshape(-1, 6),
            user_axes=np.array(rows["axes"]).reshape(-1, 3),
            user_mode=np.array(rows["mode"], dtype=int),
            user_switching=np.array(rows["switch"], dtype=bool),
            goals=np.asarray(self._obs["candidate_goals"], dtype=float).reshape(base.n_goals, -1),
            true_goal=np.array(rows["goal"], dtype=int),
            violations=np.array(rows["viol"], dtype=bool).reshape(-1, len(VIOLATIONS)),
            camera_pos=base.robot.camera_pose()[0],
            success=bool(info.get("is_success", False)),
            wrong_goal=bool(info.get("is_wrong_goal", False)),
            final_true_goal=int(info["true_goal_index"]),
            predicted_goal=np.array([r.predicted_goal for r in records]) if assisted else None,
            belief=np.array([r.belief for r in records]) if assisted else None,
            alpha=np.array([r.alpha for r in records]) if assisted else None,
            reference_twist=(
                np.array([r.reference_twist for r in records])
                if assisted
                else np.array(rows["twist"]).reshape(-1, 6)
            ),
            solve_time_s=np.array([r.solve_time_s for r in records]) if assisted else None,
            feedback_time_s=np.array([r.feedback_time_s for r in records]) if assisted else None,
            policy_time_s=_times(rows["t_policy"]),
            other_object_touched=np.array(rows["touch"], dtype=bool),
            filter_intervened=(
                None
                if not rows["filtered"] or None in rows["filtered"]
                else np.array(rows["filtered"], dtype=bool)
            ),
        )

    def end_episode(self) -> RecordedEpisode:
        """Write the current episode (metrics row and dataset) and start none."""
        trace = self.trace()
        row = {"policy": self.policy, "user": self.user, "seed": self._seed}
        row.update(episode_metrics(trace))
        csv_path = self.out_dir / EPISODES_CSV
        _append_row(csv_path, row)
        dataset_path = self._write_dataset(trace)
        self._obs = None
        return RecordedEpisode(row, trace, csv_path, dataset_path)

    def discard(self) -> None:
        """Drop the current episode unwritten (e.g. the window closed mid-episode)."""
        self._obs = None

    def _write_dataset(self, trace: EpisodeTrace) -> Path:
        index = len(list(self.out_dir.glob("episode_*.npz")))
        path = self.out_dir / f"episode_{index:04d}.npz"
        while path.exists():  # pragma: no cover - a file removed from the middle
            index += 1
            path = self.out_dir / f"episode_{index:04d}.npz"
        seen = self._rows["obs"]
        keys = seen[0].keys() if seen else self._obs.keys()
        obs = {k: np.array([o[k] for o in seen], dtype=np.float32) for k in keys}
        n = trace.steps
        meta = {
            **self.meta,
            "source": "person",
            "policy": self.policy,
            "user": self.user,
            "seed": self._seed,
            "control_dt_s": trace.dt_s,
            "success": trace.success,
        }
        dataset = ExpertDataset(
            obs=obs,
            actions=trace.action.astype(np.float32),
            episode_index=np.full(n, index, dtype=np.int64),
            step_index=np.arange(n, dtype=np.int64),
            expert_acted=np.ones(n, dtype=bool),
            meta=json.loads(json.dumps(meta, default=str)),
        )
        return dataset.save(path)


def _copy_obs(obs: dict) -> dict[str, np.ndarray]:
    return {k: np.array(v, dtype=float) for k, v in obs.items()}


def _times(values: list) -> np.ndarray | None:
    """Per-step times as an array, or None when any is missing."""
    if not values or any(v is None for v in values):
        return None
    return np.array(values, dtype=float)


def _append_row(path: Path, row: dict[str, Any]) -> None:
    """Append ``row`` to the CSV at ``path``, with a header for a new file; an existing
    file must have the same columns."""
    fields = list(row)
    if path.exists() and path.stat().st_size > 0:
        with open(path, newline="", encoding="utf-8") as f:
            header = next(csv.reader(f), [])
        if header != fields:
            raise ValueError(f"{path} has other columns than this recorder's; use another DIR")
        with open(path, "a", newline="", encoding="utf-8") as f:
            csv.DictWriter(f, fieldnames=fields).writerow(row)
        return
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerow(row)
