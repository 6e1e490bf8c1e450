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


#: Tasks whose scene has obstacles as high as the arm, with the obstacle slots they take
#: (the drink's person: ``jaco_env.tasks.drink.PERSON_ROWS``, the last two): their NMPCs
#: keep the whole arm out of those (``NMPCConfig.whole_arm_slots``).
WHOLE_ARM_TASKS = {"drink": 2}


def nmpc_expert(control_dt_s: float, task: str = "reach") -> NMPCExpert:
    """One NMPC for one policy (every policy of ``policies.registry`` and the learned
    twist-space assistance), its warm start shifted by the env's control period, for
    an env with task ``task`` (:data:`WHOLE_ARM_TASKS` cover the whole arm)."""
    whole = WHOLE_ARM_TASKS.get(task, 0)
    return NMPCExpert(
        NMPCConfig(joystick_modes=TELEOP_MODES, control_dt_s=control_dt_s, whole_arm_slots=whole)
    )


__all__ = [
    "MODE_PRESETS",
    "QP_SOLVERS",
    "TELEOP_MODES",
    "WHOLE_ARM_TASKS",
    "ModeWeights",
    "NMPCConfig",
    "NMPCExpert",
    "NMPCRecord",
    "nmpc_expert",
]
