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

__all__ = ["MODE_PRESETS", "QP_SOLVERS", "ModeWeights", "NMPCConfig", "NMPCExpert", "NMPCRecord"]
