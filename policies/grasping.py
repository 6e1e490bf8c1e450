"""The import path the README documents for :mod:`policies.assist.grasping`
(the names the module had here)."""

from policies.assist.grasping import (
    PHASES,
    PickUpAssist,
    PickUpAssistConfig,
    PickUpAssistStep,
    PickUpConfig,
    PickUpExpert,
    PickUpRecord,
    ready_hand,
)

__all__ = [
    "PHASES",
    "PickUpAssist",
    "PickUpAssistConfig",
    "PickUpAssistStep",
    "PickUpConfig",
    "PickUpExpert",
    "PickUpRecord",
    "ready_hand",
]
