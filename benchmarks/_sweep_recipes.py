"""The training scripts of the shipped checkpoints as recipes of
:mod:`benchmarks.seed_sweep`: how each trains one seed, where its model lands, and
the env and users its models are evaluated on.

Each recipe runs its script's ``main`` with the flags the shipped checkpoint was
trained with and ``--seed``; every trained model is then loaded back with
:func:`policies.learning.learned.load_policy` (the path a user takes) and evaluated
by the sweep on the same reset seeds per user, so the scores are paired across the
training seeds (a script's own final evaluation may use seeds that depend on its
training seed).
"""

from __future__ import annotations

import importlib
import json
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks._args import RUNS_DIR


@dataclass(frozen=True)
class ScriptRecipe:
    """One shipped checkpoint's training script as a sweep recipe."""

    module: str
    """The training script (its ``main(argv)``)."""
    argv: tuple[str, ...]
    """Its flags for the shipped recipe (``--seed`` is added)."""
    model_file: str
    """The trained model in the run directory."""
    env_id: str
    """The env its models are evaluated on."""
    users: tuple[str, ...] | None
    """The users evaluated (a task each); None: the env has no user (one task)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the evaluation env (besides ``user``)."""
    safety_filter: bool = False
    """Evaluate behind :class:`policies.safety.SafetyFilterWrapper` (as trained)."""
    budget: str = ""
    """The training budget, for the report."""

    def tasks(self) -> tuple[str, ...]:
        """The evaluation's task names (the users, or the env id)."""
        return self.users if self.users is not None else (self.env_id,)


def _flags(line: str) -> tuple[str, ...]:
    """A command line's flags, as the shell splits them."""
    return tuple(shlex.split(line))


#: The shipped checkpoints' recipes (their sidecars' commands and defaults).
SCRIPT_RECIPES: dict[str, ScriptRecipe] = {
    "dagger_assist": ScriptRecipe(
        "benchmarks.train_dagger_intent",
        ("--no-progress", "--final-episodes", "1"),
        "policy.pt",
        "JacoSharedAutonomy-v0",
        ("goal_directed", "laggy+noisy"),
        budget="80,000 labels",
    ),
    "dagger_reach": ScriptRecipe(
        "benchmarks.train_dagger",
        _flags(
            "--env-id JacoReach-v0 --iterations 6 --steps-per-iteration 10000 "
            "--action-noise 0.05 --fine-goal-scales 0.02 0.05 --lr-final-fraction 0.1 "
            "--final-epochs 20 --eval-episodes 5 --no-progress"
        ),
        "policy.pt",
        "JacoReach-v0",
        None,
        budget="80,000 labels",
    ),
    "residual_laggy_noisy": ScriptRecipe(
        "benchmarks.train_residual",
        ("--final-eval-episodes", "1"),
        "model.zip",
        "JacoSharedAutonomy-v0",
        ("laggy+noisy",),
        safety_filter=True,
        budget="401,408 env steps",
    ),
    "sac_her_reach_position": ScriptRecipe(
        "benchmarks.train_sac_her",
        (),
        "model.zip",
        "JacoReachPosition-v0",
        None,
        budget="100,000 env steps",
    ),
    "ppo_reach_position": ScriptRecipe(
        "benchmarks.train_ppo_reach",
        (),
        "model.zip",
        "JacoReachPosition-v0",
        None,
        budget="1,000,000 env steps",
    ),
}


def _run_dir(name: str, since: float) -> Path:
    """The run directory ``name`` (or ``name-2``, ...) written after ``since``."""
    found = [
        p
        for p in RUNS_DIR.glob(f"{name}*")
        if p.is_dir()
        and (p.name == name or p.name.startswith(name + "-"))
        and p.stat().st_mtime >= since
    ]
    if not found:
        raise FileNotFoundError(f"no run directory {name!r} under {RUNS_DIR} after the training")
    return max(found, key=lambda p: p.stat().st_mtime)


def train_script(recipe: ScriptRecipe, seed: int, overrides: dict[str, Any]) -> dict:
    """Train one seed with the recipe's script; its run directory, seed and wall time."""
    argv = [*recipe.argv, "--seed", str(seed)]
    for key, value in overrides.items():
        flag = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + flag[2:])
            continue
        values = value if isinstance(value, list | tuple) else [value]
        argv += [flag, *(json.dumps(v) if isinstance(v, dict) else str(v) for v in values)]
    since = time.time() - 1.0
    t0 = time.perf_counter()
    results = importlib.import_module(recipe.module).main(argv)
    wall = time.perf_counter() - t0
    run_dir = _run_dir(str(results["run_name"]), since)
    return {"run_dir": str(run_dir), "seed": seed, "train_wall_s": round(wall, 1)}


def run_seed(run_dir: str | Path) -> int:
    """The training seed of a run directory (its ``args.json``)."""
    return int(json.loads((Path(run_dir) / "args.json").read_text())["seed"])


def evaluate_script(recipe: ScriptRecipe, run_dir: str | Path, episodes: int, seed: int) -> dict:
    """The run's model, loaded as a user loads it, on ``episodes`` reset seeds from
    ``seed`` for every task: success and wrong-goal rates per task."""
    import gymnasium as gym

    import jaco_env  # noqa: F401  (registers the environments)
    from policies.learning.evaluation import evaluate
    from policies.learning.learned import load_policy

    policy = load_policy(Path(run_dir) / recipe.model_file)
    out = {}
    for task in recipe.tasks():
        kwargs = dict(recipe.env_kwargs)
        if recipe.users is not None:
            kwargs["user"] = task
        env = gym.make(recipe.env_id, **kwargs)
        if recipe.safety_filter:
            from policies.safety import SafetyFilterWrapper

            env = SafetyFilterWrapper(env)
        figures = evaluate(env, policy, episodes, seed)
        env.close()
        out[task] = {k: figures[k] for k in ("success_rate", "wrong_goal_rate")}
    return out


__all__ = ["SCRIPT_RECIPES", "ScriptRecipe", "evaluate_script", "run_seed", "train_script"]
