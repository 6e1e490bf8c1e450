"""Imitation of an expert controller: the public names of BC and DAgger in one import.

Any object with the stable-baselines3 ``predict`` protocol can be the expert; the
project's is :class:`policies.nmpc_expert.NMPCExpert`. The pieces live by job:

- :mod:`policies.learning.dataset`: :func:`collect` rolls out the expert (or a DAgger mixture)
  and labels every visited state; :class:`ExpertDataset` and its ``.npz`` format;
  :func:`reveal_true_goal`, the expert's view where the learner must not see the goal.
- :mod:`policies.learning.mlp`: the learner :class:`MLPPolicy` and its ``.pt`` checkpoint.
- :mod:`policies.learning.dagger`: :func:`train_policy` (behaviour cloning) and :func:`dagger`.
- :mod:`policies.learning.evaluation`: :func:`evaluate`, closed-loop success of any policy.
- :mod:`policies.learning.experts`: :class:`StatelessExpert` (labels that depend on the
  observation alone) and :class:`JointPController` (a cheap expert for tests).
"""

from __future__ import annotations

from policies.learning.dagger import DAggerConfig, TrainConfig, dagger, train_policy
from policies.learning.dataset import ExpertDataset, collect, reveal_true_goal
from policies.learning.evaluation import evaluate
from policies.learning.experts import JointPController, StatelessExpert
from policies.learning.mlp import CHECKPOINT_FORMAT, MLPPolicy, build_mlp

__all__ = [
    "CHECKPOINT_FORMAT",
    "DAggerConfig",
    "ExpertDataset",
    "JointPController",
    "MLPPolicy",
    "StatelessExpert",
    "TrainConfig",
    "build_mlp",
    "collect",
    "dagger",
    "evaluate",
    "reveal_true_goal",
    "train_policy",
]
