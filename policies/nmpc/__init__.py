"""The thesis NMPC as a policy object, one job per module along the RTI step.

``config`` (modes, settings) -> ``ocp`` (the problem as CasADi functions) ->
``csource`` + ``codegen`` (the C of the QP back ends from the templates in ``c/``,
compiled with the stage functions and cached) -> ``backend`` (the QP interface) with
``riccati`` and ``condensed`` behind it, put together by ``build`` -> ``expert`` (the
RTI core, with ``obstacles``, the objects and the grasp admission, and ``predict``, the
SB3 protocol), which returns a ``record`` per call.
"""

from policies.nmpc.config import MODE_PRESETS, QP_SOLVERS, ModeWeights, NMPCConfig
from policies.nmpc.expert import NMPCExpert
from policies.nmpc.record import NMPCRecord

#: NMPC weight modes of joystick modes 1, 2, 3 for the user's side: ``position_fast``
#: holds the orientation within 2 deg where the thesis ``position`` weights drift up to
#: 9 deg near the joint-2 box.
TELEOP_MODES = ("position_fast", "orientation", "fingers")


def nmpc_expert(control_dt_s: float) -> NMPCExpert:
    """One NMPC for one policy (every policy of ``policies.registry`` and the learned
    twist-space assistance), its warm start shifted by the env's control period."""
    return NMPCExpert(NMPCConfig(joystick_modes=TELEOP_MODES, control_dt_s=control_dt_s))


__all__ = [
    "MODE_PRESETS",
    "QP_SOLVERS",
    "TELEOP_MODES",
    "ModeWeights",
    "NMPCConfig",
    "NMPCExpert",
    "NMPCRecord",
    "nmpc_expert",
]
