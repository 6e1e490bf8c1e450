"""What one call of ``NMPCExpert.solve`` (or a home request) did."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["NMPCRecord"]


@dataclass
class NMPCRecord:
    """What one call of ``solve`` did."""

    status: str
    """``ok``, ``slack_active``, ``target_unreachable``, ``solver_failed`` or
    ``homing`` (joystick home request, joint-space motion, no NMPC solve)."""
    success: bool
    """Whether the QP solver succeeded (a command from the NMPC was applied)."""
    command: np.ndarray
    """Applied joint velocities (6,), rad/s."""
    states: np.ndarray
    """Predicted states (N+1, nx) after the iteration."""
    controls: np.ndarray
    """Predicted controls (N, 6), rad/s."""
    rti_iterations: int
    """Real-time iterations done in this call."""
    qp_status: int
    """Return flag of the last QP: qpOASES's (0 = success) or the Riccati solver's
    (0 = converged, 1 = pass limit, feasible iterate applied, 2 = failed)."""
    slack: dict[str, float]
    """L1 slack per constraint group (0 when the constraint holds)."""
    preparation_s: float
    """Linearisation, condensing, shift and warm start (s)."""
    feedback_s: float
    """Initial-value embedding and QP solution (s)."""
    mode: str
    """Weight mode used."""
    pos_error_m: float
    """Distance of the current EE position from the target (m)."""
    ang_error_rad: float
    """Angle between the current EE orientation and the target (rad)."""
    qp_restarted: bool = False
    """The warm-started QP failed and was solved again from scratch."""
