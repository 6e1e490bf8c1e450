"""The import path the README documents for :mod:`policies.assist.sides`
(the names the module had here)."""

from policies.assist.sides import (
    AutonomousPolicy,
    NMPCTeleopPolicy,
    ThesisTeleopPolicy,
    solve_times,
)

__all__ = ["AutonomousPolicy", "NMPCTeleopPolicy", "ThesisTeleopPolicy", "solve_times"]
