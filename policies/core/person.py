"""A person beside the arm (the drink task's, :mod:`jaco_env.tasks.drink`): every NMPC
that drives the arm slows near the face.

The observation shows the person as its ``mouth`` entry and the last
:data:`jaco_env.tasks.drink.PERSON_ROWS` rows of ``obstacles`` (the head sphere, then
the torso). Within :data:`NEAR_FACE_ZONE_M` of the head's surface (the task's 15 cm and
a margin for the servos' lag) the NMPC's applied command is capped at
:data:`NEAR_FACE_SPEED_MPS` (the task's bound is 0.1 m/s), whoever drives: the expert,
teleoperation and both sides of an arbitration.
"""

from __future__ import annotations

import numpy as np

from jaco_env.tasks.drink import HEAD_RADIUS_M, PERSON_ROWS

__all__ = [
    "NEAR_FACE_SPEED_MPS",
    "NEAR_FACE_ZONE_M",
    "PERSON_MARGIN_M",
    "cap_near_face",
    "guard_person",
    "head_centre",
    "with_person_margin",
]

#: The EE's distance (m) from the head's surface within which the speed is capped ...
NEAR_FACE_ZONE_M = 0.22
#: ... at this (m/s).
NEAR_FACE_SPEED_MPS = 0.07
#: The person's obstacle rows are widened by this (m) before they reach an NMPC, on
#: top of its own obstacle margin: a person is kept farther from than a cup (with the
#: NMPC's 1 cm alone the first wrist link grazed the head in a carry that turned the
#: hand beside it, tuning seed 300031).
PERSON_MARGIN_M = 0.02


def guard_person(expert, ee_pos: np.ndarray, rows: np.ndarray | None) -> np.ndarray | None:
    """Both for one solve of ``expert`` near a person: the speed cap at ``ee_pos``
    (:func:`cap_near_face`) and the rows to hand it (:func:`with_person_margin`)."""
    cap_near_face(expert, ee_pos, rows)
    return with_person_margin(rows)


def with_person_margin(rows: np.ndarray | None, margin_m: float = PERSON_MARGIN_M):
    """The ``obstacles`` rows (k, 5) with the person's (the last
    :data:`jaco_env.tasks.drink.PERSON_ROWS`, where live) widened by ``margin_m`` (a
    copy; None stays None)."""
    if rows is None or rows.shape[0] < PERSON_ROWS:
        return rows
    rows = np.array(rows, dtype=float)
    person = rows[-PERSON_ROWS:]
    person[person[:, 4] > 0, 4] += margin_m
    return rows


def head_centre(rows: np.ndarray | None) -> np.ndarray | None:
    """The head sphere's centre (3,) from the ``obstacles`` rows (k, 5) of an
    observation with a person, or None without a head row."""
    if rows is None or rows.shape[0] < PERSON_ROWS:
        return None
    head = rows[-PERSON_ROWS]
    return None if head[4] <= 0 else np.array([head[0], head[1], head[2]])


def cap_near_face(
    expert,
    ee_pos: np.ndarray,
    rows: np.ndarray | None,
    zone_m: float = NEAR_FACE_ZONE_M,
    speed_mps: float = NEAR_FACE_SPEED_MPS,
) -> bool:
    """Cap ``expert``'s EE speed (:meth:`policies.nmpc.NMPCExpert.cap_ee_speed`) at
    ``speed_mps`` while ``ee_pos`` (3,) is within ``zone_m`` of the head's surface,
    lift it otherwise; returns whether it is capped."""
    head = head_centre(rows)
    near = head is not None and float(np.linalg.norm(ee_pos - head)) - HEAD_RADIUS_M < zone_m
    expert.cap_ee_speed(speed_mps if near else None)
    return near
