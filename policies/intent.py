"""The import path the README documents for :mod:`policies.assist.intent`
(the names the module had here)."""

from policies.assist.intent import (
    GoalPredictor,
    PredictorConfig,
)

__all__ = ["GoalPredictor", "PredictorConfig"]
