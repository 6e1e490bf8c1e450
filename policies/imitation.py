"""The import path the README documents for :mod:`policies.learning.imitation`
(the names the module had here)."""

from policies.learning.imitation import (
    CHECKPOINT_FORMAT,
    DAggerConfig,
    ExpertDataset,
    JointPController,
    MLPPolicy,
    StatelessExpert,
    TrainConfig,
    build_mlp,
    collect,
    dagger,
    evaluate,
    reveal_true_goal,
    train_policy,
)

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
