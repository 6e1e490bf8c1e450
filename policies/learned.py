"""The import path the README documents for :mod:`policies.learning.learned`
(the names the module had here)."""

from policies.learning.learned import (
    CHECKPOINT_DIR,
    OTHER_CHECKPOINTS,
    SHIPPED_CHECKPOINTS,
    SB3Policy,
    load_policy,
    shipped_checkpoint,
)

__all__ = [
    "CHECKPOINT_DIR",
    "OTHER_CHECKPOINTS",
    "SHIPPED_CHECKPOINTS",
    "SB3Policy",
    "load_policy",
    "shipped_checkpoint",
]
