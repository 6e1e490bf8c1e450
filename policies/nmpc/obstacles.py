"""The objects on the table as NMPC obstacles, and the grasp admission.

:class:`ObstacleHandling` is the part of :class:`policies.nmpc.expert.NMPCExpert` that
writes the obstacle block of the parameter vector: capsules given once
(:meth:`~ObstacleHandling.set_obstacles`), or the objects of each observation
(:meth:`~ObstacleHandling.observe_obstacles`), of which the one the hand goes for has
its hand rows off while the grasp admission (``GRASP_*``) lets the hand take it.
"""

from __future__ import annotations

import math

import numpy as np

from jaco_env import kinematics as kin
from jaco_env.obstacles import obstacle_array
from policies.nmpc.ocp import INACTIVE_OBSTACLE, OBSTACLE_WIDTH, P_LAYOUT

#: How far (m) beyond its radius the target of a ``solve`` may lie from an obstacle's
#: axis for that obstacle to count as the object the hand goes for: the pre-grasp
#: funnel's approach point is up to 0.12 m back from the grasp.
GOAL_CAPTURE_M = 0.15
#: The grasp admission, the approach funnel of the object the hand goes for: its hand
#: rows come off only while the hand can take it. Entry: every finger joint at most
#: ``GRASP_FINGERS_OPEN_RAD`` (the hand open; the fingers close to 0.7-0.9 rad on an
#: object, to 1.35 with nothing between them), the object's axis within
#: ``GRASP_ADMIT_LATERAL_M`` of the approach line (the tool point along the EE z axis;
#: at a grasp it is 0.1-1.1 cm), widened by ``GRASP_FUNNEL_SLOPE`` per metre the
#: object lies ahead of the tool point (up to ``GRASP_FUNNEL_DEPTH_M``: a cone, so a
#: hand that points at the object from a little off its line is let in, one beside it
#: is not), and at most ``GRASP_ADMIT_BEHIND_M`` behind the tool point. An object
#: already in the hand (within ``GRASP_ADMIT_LATERAL_M`` of the line and
#: ``GRASP_IN_HAND_M`` of the tool point along it, every finger below
#: ``GRASP_FIST_RAD``) is admitted too, whatever this NMPC saw before: the user's side
#: of a blend taking over mid-grasp would otherwise push it out of the closing hand.
#: Once admitted the object stays so while its axis is within
#: ``GRASP_OPEN_KEEP_LATERAL_M`` (plus the same cone; ``GRASP_KEEP_LATERAL_M`` once
#: the fingers close) and ``GRASP_KEEP_BEHIND_M``: a hand that leaves the funnel, or
#: comes at the object sideways or as a fist, is kept out of it like out of any other.
#: Without it, a closed hand or a sideways sweep pushed the goal object over in 8-12 %
#: of the assisted pick-ups (``benchmarks.pickup``, seeds 96000-96049).
GRASP_FINGERS_OPEN_RAD = 0.5
GRASP_ADMIT_LATERAL_M = 0.035
GRASP_ADMIT_BEHIND_M = 0.03
GRASP_KEEP_LATERAL_M = 0.07
GRASP_KEEP_BEHIND_M = 0.06
GRASP_IN_HAND_M = 0.03
GRASP_OPEN_KEEP_LATERAL_M = 0.045
GRASP_FUNNEL_SLOPE = 0.5
GRASP_FUNNEL_DEPTH_M = 0.15
GRASP_FIST_RAD = 1.2
#: Side entry (``NMPCConfig.grasp_side_entry``): an object whose axis lies within
#: ``GRASP_ADMIT_LATERAL_M`` of the plane between the thumb (+x) and the fingers (-x),
#: from ``GRASP_KEEP_BEHIND_M`` behind the tool point (the fingers' length) to
#: ``GRASP_SIDE_AHEAD_M`` ahead, is admitted at any offset along the hand's y axis
#: (its hand rows off) while the hand is open, and kept while within
#: ``GRASP_OPEN_KEEP_LATERAL_M`` of it: the front entry's distances, measured along x
#: only (the open tips are 13 cm apart, the objects 7-10 cm across).
GRASP_SIDE_AHEAD_M = 0.03


def _axis_offset(row: np.ndarray, ee_pos: np.ndarray) -> tuple[float, float, float]:
    """Offset (m, base frame) from the tool point to obstacle ``row``'s axis point at the
    EE's height, clamped to the axis's z range."""
    ox, oy, z_lo, z_hi = np.asarray(row, dtype=float)[:4].tolist()
    px, py, pz = np.asarray(ee_pos, dtype=float).tolist()
    return ox - px, oy - py, min(max(pz, z_lo), z_hi) - pz


def funnel_offsets(row: np.ndarray, ee_pos: np.ndarray, ee_quat: np.ndarray):
    """Lateral distance (m) of obstacle ``row``'s axis (at the EE's height, clamped to
    its z range) from the approach line (the EE z axis through the tool point), and how
    far (m) it lies behind the tool point along that axis. Scalar arithmetic: it runs
    in every NMPC step next to an object."""
    hx, hy, hz = kin.quat_z_axis(ee_quat).tolist()
    dx, dy, dz = _axis_offset(row, ee_pos)
    ahead = dx * hx + dy * hy + dz * hz
    lx, ly, lz = dx - ahead * hx, dy - ahead * hy, dz - ahead * hz
    return math.sqrt(lx * lx + ly * ly + lz * lz), -ahead


def slot_offset(row: np.ndarray, ee_pos: np.ndarray, ee_quat: np.ndarray) -> float:
    """Distance (m) of obstacle ``row``'s axis point (at the EE's height, clamped to its
    z range) from the hand's y-z plane through the tool point: its offset along the
    hand's x axis, from the slot between the thumb and the fingers."""
    w, x, y, z = np.asarray(ee_quat, dtype=float).tolist()
    dx, dy, dz = _axis_offset(row, ee_pos)
    return abs(dx * (1 - 2 * (y * y + z * z)) + dy * 2 * (x * y + w * z) + dz * 2 * (x * z - w * y))


class ObstacleHandling:
    """The obstacle and grasp-admission methods of the NMPC expert (a mixin).

    It uses the expert's ``config``, ``_spec`` (the obstacle slots), ``_buf`` (the
    parameters ``P`` and the measured EE pose) and ``_backend`` (``measure``), and
    keeps ``_observed_obstacles``, ``_person_rows``, ``_obstacles_observed``,
    ``_admitted`` and ``_fingers_max``.
    """

    @property
    def obstacle_slots(self) -> int:
        """How many obstacle capsules the problem holds (``config.obstacle_slots``, 0
        with ``obstacle_bound=False``)."""
        return self._spec.obstacles

    def set_obstacles(self, capsules, hand=None) -> None:
        """Keep the arm out of upright capsules (the objects on the table) from the next
        ``solve`` on; a parameter, no rebuild. Replaces the previous set.

        Args:
            capsules: (k, 5) array, one row per obstacle in the base frame: axis x, y
                (m), lowest and highest z of the axis (m), radius (m);
                ``config.obstacle_margin_m`` is added to the radius. ``k`` may be 0.
            hand: (k,) bools: True keeps the hand (palm, fingers, tips) out as well as
                the wrist and forearm, False only the wrist and forearm (the object the
                hand is to grasp). Default: all True.

        Raises:
            ValueError: more than ``obstacle_slots`` capsules, a wrong shape, NaN/inf,
                a negative radius or ``z_low > z_high``.
        """
        caps = np.asarray(capsules, dtype=float)
        if caps.size == 0:
            caps = caps.reshape(0, 5)
        if caps.ndim != 2 or caps.shape[1] != 5:
            raise ValueError(f"capsules must have shape (k, 5), got {caps.shape}")
        k = caps.shape[0]
        if k > self.obstacle_slots:
            raise ValueError(
                f"{k} obstacles but the NMPC has {self.obstacle_slots} obstacle slots "
                "(NMPCConfig.obstacle_slots, obstacle_bound)"
            )
        if not np.all(np.isfinite(caps)):
            raise ValueError("capsules must be finite")
        if np.any(caps[:, 4] < 0.0) or np.any(caps[:, 2] > caps[:, 3]):
            raise ValueError("capsules need radius >= 0 and z_low <= z_high")
        flags = np.ones(k) if hand is None else np.asarray(hand, dtype=bool).astype(float)
        if flags.shape != (k,):
            raise ValueError(f"hand must have shape ({k},), got {flags.shape}")
        self._observed_obstacles = np.zeros((0, 5))
        self._person_rows = np.zeros((0, 5))
        self._obstacles_observed = False
        block = self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH)
        block[:] = INACTIVE_OBSTACLE
        block[:k, :4] = caps[:, :4]
        block[:k, 4] = caps[:, 4] + self.config.obstacle_margin_m
        block[:k, 5] = flags

    def clear_obstacles(self) -> None:
        """No obstacles from the next ``solve`` on."""
        self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH)[:] = INACTIVE_OBSTACLE
        self._observed_obstacles = np.zeros((0, 5))
        self._person_rows = np.zeros((0, 5))
        self._obstacles_observed = False

    def observe_obstacles(self, rows) -> None:
        """Take the objects of an observation's ``obstacles`` entry
        (``jaco_env.obstacles``: rows of radius 0 are empty) as the obstacles of the
        next calls. Each ``solve`` then lets the hand close around the object it
        steers to (the capsule nearest its target, within the capsule's radius plus
        ``GOAL_CAPTURE_M``) and keeps the whole arm out of the others. With
        ``config.whole_arm_slots`` = w > 0 the entry's last w rows (a person's) go to
        the last w slots, where the whole arm's points are kept out of them, and are
        never the object the hand steers to.

        Raises:
            ValueError: not rows of 5 (flat or (k, 5)), NaN/inf, or more objects than
                obstacle slots.
        """
        r = obstacle_array(rows)
        if not np.all(np.isfinite(r)):
            raise ValueError("obstacles must be finite")
        tail = self._spec.whole_arm_slots  # a person's rows: the last slots, in place
        if tail and r.shape[0] >= tail:
            self._person_rows = r[-tail:].copy()
            r = r[:-tail]
        else:
            self._person_rows = np.zeros((0, 5))
        r = r[r[:, 4] > 0.0]
        if r.shape[0] + self._person_rows.shape[0] > self.obstacle_slots:
            if self.obstacle_slots == 0:
                r = r[:0]
            else:
                raise ValueError(
                    f"{r.shape[0]} obstacles but the NMPC has {self.obstacle_slots} slots"
                )
        self._observed_obstacles = r.copy()
        self._obstacles_observed = True

    def _flag_goal_obstacle(self, target_xyz: np.ndarray) -> None:
        """Write the observed obstacles: the one nearest ``target_xyz`` (if within its
        radius + ``GOAL_CAPTURE_M``) with its hand rows off while the grasp admission
        holds (``GRASP_*``; the EE pose from ``buffers.qpos``), every other one whole;
        the finger points count while the hand is open (``ocp.ARM_POINTS``)."""
        self._buf.P[P_LAYOUT["fingers_open"]] = float(self._fingers_max <= GRASP_FINGERS_OPEN_RAD)
        rows = self._observed_obstacles
        if rows.shape[0] == 0:
            self._admitted = None
            if self._obstacles_observed:  # an observation without objects: none left
                block = self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH)
                block[:] = INACTIVE_OBSTACLE
                self._write_person(block)
            return
        tx, ty = float(target_xyz[0]), float(target_xyz[1])  # scalar: a few rows, every step
        d = [math.hypot(x - tx, y - ty) for x, y in rows[:, :2].tolist()]
        i = d.index(min(d))
        hand = [True] * rows.shape[0]
        admitted = None
        if d[i] < rows[i, 4] + GOAL_CAPTURE_M:
            self._backend.measure()
            lateral, behind = funnel_offsets(rows[i], self._buf.ee_pos, self._buf.ee_quat)
            cone = GRASP_FUNNEL_SLOPE * min(max(-behind, 0.0), GRASP_FUNNEL_DEPTH_M)
            if self._admitted == i:
                closing = self._fingers_max > GRASP_FINGERS_OPEN_RAD
                reach = GRASP_KEEP_LATERAL_M if closing else GRASP_OPEN_KEEP_LATERAL_M + cone
                ok = lateral <= reach and behind <= GRASP_KEEP_BEHIND_M
            else:
                in_hand = (
                    lateral <= GRASP_ADMIT_LATERAL_M
                    and abs(behind) <= GRASP_IN_HAND_M
                    and self._fingers_max < GRASP_FIST_RAD
                )
                hand_open = self._fingers_max <= GRASP_FINGERS_OPEN_RAD
                ok = in_hand or (
                    hand_open
                    and lateral <= GRASP_ADMIT_LATERAL_M + cone
                    and behind <= GRASP_ADMIT_BEHIND_M
                )
            if (
                not ok
                and self.config.grasp_side_entry
                and self._fingers_max <= GRASP_FINGERS_OPEN_RAD
            ):
                side = GRASP_OPEN_KEEP_LATERAL_M if self._admitted == i else GRASP_ADMIT_LATERAL_M
                ok = (
                    -GRASP_SIDE_AHEAD_M <= behind <= GRASP_KEEP_BEHIND_M
                    and slot_offset(rows[i], self._buf.ee_pos, self._buf.ee_quat) <= side
                )
            if ok:
                admitted, hand[i] = i, False
        self._admitted = admitted
        block = self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH)
        k = rows.shape[0]
        block[:] = INACTIVE_OBSTACLE
        block[:k, :4] = rows[:, :4]
        block[:k, 4] = rows[:, 4] + self.config.obstacle_margin_m
        block[:k, 5] = hand
        self._write_person(block)

    def _write_person(self, block: np.ndarray) -> None:
        """Write the person's rows (``observe_obstacles``) to the last slots of the
        obstacle ``block``, whole (every arm point kept out), empty ones inactive."""
        person = self._person_rows  # set by clear_obstacles in the expert's __init__
        if person.shape[0] == 0:
            return
        n = block.shape[0]
        for i, row in enumerate(person, start=n - person.shape[0]):
            if row[4] > 0.0:
                block[i, :4] = row[:4]
                block[i, 4] = row[4] + self.config.obstacle_margin_m
                block[i, 5] = 1.0
            else:
                block[i] = INACTIVE_OBSTACLE

    def _forget_admission(self) -> None:
        """No object admitted, the hand taken as open (``GRASP_*``)."""
        self._admitted = None
        self._fingers_max = 0.0

    @property
    def grasp_admitted(self) -> int | None:
        """Index (in the observed ``obstacles`` rows) of the object the hand may take
        now (its hand rows off), or None (``GRASP_*``)."""
        return self._admitted

    @property
    def obstacles(self) -> np.ndarray:
        """The obstacle slots as set (MAX_OBSTACLES, 6): x, y, z_low, z_high, radius
        with margin, hand flag (a copy; unused slots at ``ocp.INACTIVE_OBSTACLE``)."""
        return self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH).copy()


__all__ = [
    "GOAL_CAPTURE_M",
    "GRASP_ADMIT_BEHIND_M",
    "GRASP_ADMIT_LATERAL_M",
    "GRASP_FINGERS_OPEN_RAD",
    "GRASP_FIST_RAD",
    "GRASP_FUNNEL_DEPTH_M",
    "GRASP_FUNNEL_SLOPE",
    "GRASP_IN_HAND_M",
    "GRASP_KEEP_BEHIND_M",
    "GRASP_KEEP_LATERAL_M",
    "GRASP_OPEN_KEEP_LATERAL_M",
    "GRASP_SIDE_AHEAD_M",
    "ObstacleHandling",
    "funnel_offsets",
    "slot_offset",
]
