"""The import path the README documents for :mod:`policies.learning.dataset`
(the names the module had here)."""

from policies.learning.dataset import (
    EpisodeLabels,
    ExpertDataset,
    ExpertObsFn,
    Recipe,
    collect,
    episode_seeds,
    label_episode,
    reveal_true_goal,
)

__all__ = [
    "EpisodeLabels",
    "ExpertDataset",
    "ExpertObsFn",
    "Recipe",
    "collect",
    "episode_seeds",
    "label_episode",
    "reveal_true_goal",
]
