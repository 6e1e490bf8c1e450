"""Public import path of the NMPC expert (the implementation is ``policies.nmpc``)."""

from policies.nmpc import (
    MODE_PRESETS,
    QP_SOLVERS,
    ModeWeights,
    NMPCConfig,
    NMPCExpert,
    NMPCRecord,
)

__all__ = ["MODE_PRESETS", "QP_SOLVERS", "ModeWeights", "NMPCConfig", "NMPCExpert", "NMPCRecord"]
