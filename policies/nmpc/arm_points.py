"""The points on the arm that the NMPC keeps out of the obstacles: spheres along the
links and on the hand, each placed on the DH frame origins
(:func:`jaco_env.kinematics.joint_positions`) of the Jaco, and where each one is (numpy
or CasADi: the same function feeds the OCP's rows and the safety filter's check of its
prediction)."""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

__all__ = ["ARM_POINTS", "DEFAULT_ARM_POINTS", "WHOLE_ARM_POINTS", "ArmPoint", "arm_point"]


class ArmPoint(NamedTuple):
    """A sphere on the arm kept out of the obstacles."""

    a: int
    """DH frame of the segment's start (1..6; 6 is the tool point)."""
    b: int
    """DH frame of the segment's end."""
    t: float
    """Position along the segment: ``(1 - t) o_a + t o_b`` of the frame origins."""
    radius: float
    """Radius (m): it covers the link or the part of the hand around the point."""
    hand: bool
    """A hand point: off for the object the hand may take (``hand`` flag 0)."""
    offset: tuple[float, float, float] | None = None
    """Offset (m) in the EE frame added to the point (the fingers off the tool axis)."""


#: Arm points kept out of the obstacles (frame 6 is the tool point between the finger
#: tips; the Jaco's forearm tube is 0.04 m wide at the wrist). The three finger points
#: (offset in the EE frame, ``ArmPoint.offset``) cover each finger's two capsules with
#: the hand open (MuJoCo's geoms in the EE frame: the thumb's at x = 0.050 and 0.077 m,
#: the two others' at x = -0.045 and -0.072, y = +-0.026 and +-0.031, 1.3-4.2 cm behind
#: the tool point): with the palm points alone the open finger tips, 7.5 cm off the
#: axis, brushed objects the NMPC kept clear of. They count only while the hand is open
#: (the parameter ``fingers_open``): closed fingers curl in toward the tool axis, where
#: the palm and tip points cover them, and the open-hand points would keep a closed
#: hand needlessly far from the objects (a position-goal RL policy that closes its
#: hand stopped 3-4 cm short of pre-grasp points beside an object behind the filter).
ARM_POINTS = {
    "forearm": ArmPoint(3, 4, 0.5, 0.045, False),
    "wrist": ArmPoint(5, 5, 0.0, 0.045, False),
    "palm": ArmPoint(5, 6, 0.45, 0.05, True),
    "fingers": ArmPoint(5, 6, 0.75, 0.05, True),
    "tips": ArmPoint(6, 6, 0.0, 0.03, True),
    "thumb": ArmPoint(6, 6, 0.0, 0.04, True, (0.064, 0.0, -0.028)),
    "finger2": ArmPoint(6, 6, 0.0, 0.04, True, (-0.059, -0.029, -0.028)),
    "finger3": ArmPoint(6, 6, 0.0, 0.04, True, (-0.059, 0.029, -0.028)),
    "upper_arm_low": ArmPoint(1, 2, 0.35, 0.05, False),
    "upper_arm_high": ArmPoint(1, 2, 0.7, 0.05, False),
    "elbow": ArmPoint(2, 2, 0.0, 0.06, False),
    "forearm_near": ArmPoint(3, 4, 0.2, 0.045, False),
    "forearm_far": ArmPoint(3, 4, 0.8, 0.045, False),
    "wrist_1": ArmPoint(4, 4, 0.0, 0.045, False),
    "wrist_mid": ArmPoint(4, 5, 0.5, 0.045, False),
}
#: The points that cover the rest of the arm: two along the upper arm (link 2, DH
#: frames 1 to 2, the shoulder to the elbow, 41 cm; the tube 4.5 cm in radius), the
#: elbow's joint housing (frame 2, where links 2 and 3 meet), two more along the
#: forearm (frames 3 to 4, 24 cm, which the default formulation covers by its middle
#: only), the first wrist joint (frame 4) and the link from it to the second (frames 4
#: to 5, 9 cm, whose middle the two joints' points leave 1 cm wide). Off by default:
#: over the table these parts stay above every object. A scene with obstacles at their
#: height (the drink task's person: the elbow, then the first wrist joint, touched the
#: head) turns them on for the person's obstacle slots (``NMPCConfig.whole_arm_slots``;
#: on the objects' slots the first wrist joint's point blocked grasps beside another
#: object, tuning seed 300076).
WHOLE_ARM_POINTS = (
    "upper_arm_low",
    "upper_arm_high",
    "elbow",
    "forearm_near",
    "forearm_far",
    "wrist_1",
    "wrist_mid",
)
#: Arm points of the default formulation.
DEFAULT_ARM_POINTS = tuple(n for n in ARM_POINTS if n not in WHOLE_ARM_POINTS)


def arm_point(frames, ee, name: str, rot=None):
    """The arm point ``name`` of ``ARM_POINTS`` from the DH frame origins ``frames``
    (frames 1..6, ``kinematics.joint_positions``), the EE position ``ee`` and, for a
    point with an offset, the EE rotation ``rot`` (3, 3) (numpy or CasADi)."""
    pt = ARM_POINTS[name]
    pa = ee if pt.a == 6 else frames[pt.a - 1]
    pb = ee if pt.b == 6 else frames[pt.b - 1]
    p = pa if pt.t == 0.0 else (1.0 - pt.t) * pa + pt.t * pb
    if pt.offset is None:
        return p
    if rot is None:
        raise ValueError(f"arm point {name!r} needs the EE rotation")
    off = np.asarray(pt.offset, dtype=float)
    if isinstance(rot, (ca.SX, ca.MX, ca.DM)):
        return p + ca.mtimes(rot, ca.DM(off))
    return p + np.asarray(rot) @ off
