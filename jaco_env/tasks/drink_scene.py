"""The person of the drink task (:mod:`jaco_env.tasks.drink`) and the geometry of
drinking: where the mouth may be, the head and torso the arm keeps clear of, the rims
of the objects one drinks from, and the EE pose that holds an object at the mouth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jaco_env.envs.scene import side_grasp_rotation
from jaco_env.kinematics import mat_to_quat
from jaco_env.robot import ASSETS_DIR

#: The drink scene: ``scene_pickup.xml`` and the person.
DRINK_SCENE_XML: Path = ASSETS_DIR / "scene_drink.xml"
#: Objects one can drink from upright, with their rim: radius (m) and height above the
#: body's centre (m) of the top circle (the cup's body, ``scene_pickup.xml``). Not the
#: bottle: its neck is 15.5 cm over its grasp, so that the hand holding it upright at
#: the mouth would sit at the chest (the torso's capsule kept the NMPC 2.2 cm short of
#: the mouth, and the goal-directed user too; one drinks from a bottle tilted).
RIMS = {"cup": (0.04, 0.06)}
#: The mouth's range at reset (m, base frame): beside the arm (x < 0), at the table's
#: near edge, 0.36-0.46 m over the table top (a seated adult's mouth is 0.40-0.50 m over
#: a 0.75 m table).
MOUTH_RANGE_M = ((-0.46, -0.36), (-0.20, -0.13), (0.36, 0.46))
#: The goal stands at least this far (m) from the mouth in the table plane: out of the
#: person's reach, with room in front of the face for the arm to turn the hand (a cup
#: 24 cm in front of the mouth left the arm no way around the head that kept the cup
#: under 15 deg; tuning seed 300031).
MIN_GOAL_DISTANCE_M = 0.30
#: The face turns by up to this (rad) either way about the vertical; at 0 it looks along
#: -y, toward the table.
FACE_YAW_RAD = 0.25
#: The head sphere's radius (m) and the torso capsule (``scene_drink.xml``): its
#: radius, its axis's offset behind the head's centre and its ends below it (m).
HEAD_RADIUS_M = 0.095
TORSO_RADIUS_M, TORSO_BACK_M, TORSO_TOP_M, TORSO_BOTTOM_M = 0.13, 0.06, 0.24, 0.65
#: The drink pose's approach axis is turned this far (rad) from square to the face,
#: the palm away from it: the two fingers on the face's side of the cup then reach
#: toward the face by cos(0.5) = 88 % of the cup's radius (square to it, the upper
#: finger's tip, 2 cm under the rim, touched the face in closing).
DRINK_TURN_RAD = 0.5
#: Obstacle rows the person takes in the observation's ``obstacles`` (the last two).
PERSON_ROWS = 2


def face_direction(yaw_rad: float) -> np.ndarray:
    """The horizontal unit vector (3,) the face looks along, turned by ``yaw_rad``."""
    return np.array([math.sin(yaw_rad), -math.cos(yaw_rad), 0.0])


def drink_pose(
    mouth: np.ndarray, face: np.ndarray, name: str, grasp_offset_m: float, gap_m: float
) -> np.ndarray:
    """The EE pose (7,) holding object ``name`` upright with its rim point ``gap_m`` in
    front of ``mouth`` (3,) along the face's direction ``face`` (3,, horizontal unit),
    the tool point ``grasp_offset_m`` above the object's centre, the approach axis
    turned :data:`DRINK_TURN_RAD` from square to the face (module docstring)."""
    radius, height = RIMS[name]
    face = np.asarray(face, dtype=float)
    centre = np.asarray(mouth, dtype=float) + (radius + gap_m) * face
    centre[2] -= height
    yaw = math.atan2(face[1], face[0]) - 0.5 * math.pi - DRINK_TURN_RAD
    pos = centre + np.array([0.0, 0.0, grasp_offset_m])
    return np.concatenate([pos, mat_to_quat(side_grasp_rotation(yaw))])


def rim_point(centre, axis, mouth, name: str) -> tuple[float, float, float]:
    """The rim point of object ``name`` (one of :data:`RIMS`) whose body centre is
    ``centre`` (3,) and upright axis ``axis`` (3,, unit): the point of its top circle
    nearest ``mouth`` (3,). Plain floats: the task runs it every step."""
    radius, height = RIMS[name]
    px, py, pz = (float(v) for v in centre)
    ax, ay, az = (float(v) for v in axis)
    mx, my, mz = (float(v) for v in mouth)
    cx, cy, cz = px + height * ax, py + height * ay, pz + height * az
    tx, ty, tz = mx - cx, my - cy, mz - cz
    along = tx * ax + ty * ay + tz * az
    tx, ty, tz = tx - along * ax, ty - along * ay, tz - along * az
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    if n < 1e-9:
        return cx, cy, cz
    k = radius / n
    return cx + k * tx, cy + k * ty, cz + k * tz


__all__ = [
    "DRINK_SCENE_XML",
    "DRINK_TURN_RAD",
    "FACE_YAW_RAD",
    "HEAD_RADIUS_M",
    "MIN_GOAL_DISTANCE_M",
    "MOUTH_RANGE_M",
    "PERSON_ROWS",
    "RIMS",
    "TORSO_BACK_M",
    "TORSO_BOTTOM_M",
    "TORSO_RADIUS_M",
    "TORSO_TOP_M",
    "drink_pose",
    "face_direction",
    "rim_point",
]
