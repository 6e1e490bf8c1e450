"""Place: pick the goal object up, set it down upright on a marked spot of the table,
open the hand and withdraw (``JacoPlace-v0``; ``task="place"`` of the joystick envs).

The scene is the pick-up's (free objects, the worm-gear hand,
:mod:`jaco_env.tasks.pickup_scene`) with a target spot: a disc marked on the table
(the site ``place_target`` of ``scene_place.xml``, no collision). At reset the objects
are placed and settled as in the pick-up (same draws from the seed), then the spot is
drawn from the same generator: on the table's workspace, at least
``spot_clearance_m`` from every other placed object's centre and, in the first 400
draws, the workspace's ``min_azimuth_separation_rad`` apart from them in azimuth (no
object in the arm's sweep to the spot; a table crowded with five objects may have no
such spot, and the next 200 draws drop the rule), at least ``spot_min_travel_m`` from
the goal object, and with the goal object's grasp over it and 0.32 m above it reachable
(IK-checked); a scene without a spot in 600 draws is drawn again.

Placed (:meth:`PlaceTask.placement`): an object is *placed* when its centre is within
``place_tolerance_m`` of the spot in the table plane, it stands within
``tilt_tolerance_deg`` of upright with its base on the table (its height within 1 cm
of its rest height) and moves slower than ``rest_speed_mps`` (its centre's net
displacement over the last :data:`REST_WINDOW_S` = 0.25 s); *released* when no finger
touches it; the hand is *clear* when no hand or finger geom is within ``clearance_m``
of it (``mj_geomDistance``). Success: placed, released and clear, now.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from jaco_env.checks import positive_numbers
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.robot import ASSETS_DIR, FINGER_JOINTS, STATE_EE_POSE
from jaco_env.tasks.pickup import PickUpTask

#: The place scene: ``scene_pickup.xml`` and the target spot's site.
PLACE_SCENE_XML: Path = ASSETS_DIR / "scene_place.xml"
#: Bodies whose geoms count for the hand's clearance from the placed object.
HAND_BODIES = ("hand", *(f"{j}{s}" for j in FINGER_JOINTS for s in ("", "_tip")))
#: The spot's marker sits this high above the table top (m): visible, never touched.
_MARK_Z = 0.0005
#: The pose this high over the place pose (m) must be reachable too: the carry's
#: greatest height (:class:`policies.assist.placing.PlaceConfig`).
_ABOVE_M = 0.32
#: The window of a placed object's rest test (s): its net displacement over it. A
#: cylinder resting on its base can wobble on its rim in the soft contact, a millimetre
#: back and forth each step, for as long as the episode lasts (a can, 0.6 deg tilt,
#: 2.2 cm/s step to step; seed 300011, coloured_noise user): that is not a motion.
REST_WINDOW_S = 0.25
#: Scenes drawn at most per reset until one has a spot.
_SCENE_TRIES = 20


class PlaceTask(PickUpTask):
    """Pick the goal object, set it on the spot upright, release it and withdraw (the
    module docstring gives the rules).

    Args:
        reward_type: ``"dense"`` or ``"sparse"``.
        orientation_weight: metres of position error worth one radian (dense reward).
        place_tolerance_m: largest distance of the object's centre from the spot in
            the table plane (m).
        tilt_tolerance_deg: largest tilt from upright of a placed object (deg).
        clearance_m: the hand's smallest distance from the released object (m).
        rest_speed_mps: a placed object moves slower than this (m/s).
        spot_clearance_m: the spot's smallest distance from any placed object (m).
        spot_min_travel_m: the spot's smallest distance from the goal object (m).
        drop_height_m, settle_steps: as :class:`PickUpTask`.
    """

    name = "place"
    scene_xml = PLACE_SCENE_XML

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        place_tolerance_m: float = 0.03,
        tilt_tolerance_deg: float = 10.0,
        clearance_m: float = 0.05,
        rest_speed_mps: float = 0.02,
        spot_clearance_m: float = 0.16,
        spot_min_travel_m: float = 0.20,
        drop_height_m: float = 0.02,
        settle_steps: int = 20,
    ):
        super().__init__(
            reward_type, orientation_weight, drop_height_m=drop_height_m, settle_steps=settle_steps
        )
        positive_numbers(
            place_tolerance_m=place_tolerance_m,
            tilt_tolerance_deg=tilt_tolerance_deg,
            clearance_m=clearance_m,
            rest_speed_mps=rest_speed_mps,
            spot_clearance_m=spot_clearance_m,
            spot_min_travel_m=spot_min_travel_m,
        )
        self.place_tolerance_m = float(place_tolerance_m)
        self.tilt_tolerance_rad = math.radians(float(tilt_tolerance_deg))
        self.clearance_m = float(clearance_m)
        self.rest_speed_mps = float(rest_speed_mps)
        self.spot_clearance_m = float(spot_clearance_m)
        self.spot_min_travel_m = float(spot_min_travel_m)
        self.spot = np.zeros(3)
        """The target spot (3,): its centre on the table top (m, base frame)."""
        self.place_pose = np.zeros(7)
        """The EE pose (7,) that sets the goal object on the spot (its grasp over it)."""
        self._cache: dict[str, dict[str, Any]] = {}
        self._history: deque[np.ndarray] = deque(maxlen=1)  # the centres, oldest first
        self._dt = 0.0

    def bind(self, env) -> None:
        super().bind(env)
        m = env.model
        self._site = int(m.site("place_target").id)
        hand = {int(m.body(b).id) for b in HAND_BODIES}
        self._hand_geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in hand]
        self._body_ids = np.array([int(m.body(n).id) for n in OBJECT_NAMES])
        self._object_geoms = {
            n: [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == int(m.body(n).id)]
            for n in OBJECT_NAMES
        }

    # -- reset ---------------------------------------------------------------------
    def place(self, n_objects: int, n_checked: int | None) -> tuple[list[str], np.ndarray]:
        for _ in range(_SCENE_TRIES):
            objects, poses = super().place(n_objects, n_checked)
            drawn = self._draw_spot(objects, poses[0])
            if drawn is not None:
                break
        else:  # pragma: no cover - one scene in a few has a spot
            raise RuntimeError(f"no scene with a reachable place spot in {_SCENE_TRIES} draws")
        self.spot, self.place_pose = drawn
        self.env.model.site_pos[self._site] = (self.spot[0], self.spot[1], _MARK_Z)
        self.env.data.site_xpos[self._site] = self.env.model.site_pos[self._site]
        self._cache.clear()
        return objects, poses

    def _draw_spot(self, objects: list[str], grasp: np.ndarray, tries: int = 600):
        """A spot for the goal object (``objects[0]``, grasp pose ``grasp``) and the EE
        pose that sets it there (module docstring); None if ``tries`` draws find none."""
        env, ws = self.env, self.env.scene.workspace
        rng = env.np_random
        centres = [env.scene.object_position(n)[:2] for n in objects]
        yaw_offset = env.scene.approach_yaw_rad.get(objects[0], 0.0)
        for k in range(tries):
            xy = np.array([rng.uniform(*ws.x_range_m), rng.uniform(*ws.y_range_m)])
            if not ws.radius_range_m[0] <= float(np.hypot(*xy)) <= ws.radius_range_m[1]:
                continue
            if float(np.linalg.norm(xy - centres[0])) < self.spot_min_travel_m:
                continue
            az = math.atan2(xy[1], xy[0])
            strict = k < 2 * tries // 3  # then without the azimuth rule (crowded tables)
            if any(
                float(np.linalg.norm(xy - c)) < self.spot_clearance_m
                or (
                    strict
                    and abs(math.remainder(az - math.atan2(c[1], c[0]), math.tau))
                    < ws.min_azimuth_separation_rad
                )
                for c in centres[1:]
            ):
                continue
            pose = _grasp_over(xy, float(grasp[2]), az + yaw_offset)
            above = pose.copy()
            above[2] += _ABOVE_M
            if env.solve_ik(pose) is not None and env.solve_ik(above) is not None:
                return np.array([xy[0], xy[1], 0.0]), pose
        return None

    # -- the step ------------------------------------------------------------------
    def update(self, dt: float) -> None:
        super().update(dt)
        self._cache.clear()
        now = self.env.data.xpos[self._body_ids].copy()
        if dt <= 0:  # reset: the window starts again
            self._history = deque([now], maxlen=1)
            return
        if self._dt != dt or self._history.maxlen == 1:
            steps = max(1, round(REST_WINDOW_S / dt))
            self._history = deque(self._history, maxlen=steps + 1)
        self._dt = dt
        self._history.append(now)

    def _speed(self, name: str) -> float:
        """The object's centre speed (m/s): its net displacement over the last
        :data:`REST_WINDOW_S` (fewer steps after a reset) over that time; 0 at reset."""
        steps = len(self._history) - 1
        if steps < 1 or self._dt <= 0:
            return 0.0
        i = OBJECT_NAMES.index(name)
        moved = np.linalg.norm(self._history[-1][i] - self._history[0][i])
        return float(moved) / (steps * self._dt)

    def placement(self, name: str) -> dict[str, Any]:
        """The placement entries of object ``name`` now (computed once per step)."""
        if name in self._cache:
            return self._cache[name]
        scene, tracker = self.env.scene, self.tracker
        pos = scene.object_position(name)
        error = float(np.linalg.norm(pos[:2] - self.spot[:2]))
        tilt = float(scene.tilt_rad(name))
        on_table = abs(float(pos[2] - tracker.rest_pose[name][2])) < 0.01
        placed = (
            error < self.place_tolerance_m
            and tilt < self.tilt_tolerance_rad
            and on_table
            and self._speed(name) < self.rest_speed_mps
        )
        released = not bool(tracker.contacts[OBJECT_NAMES.index(name)].any())
        clearance = self._clearance(name) if placed and released else 0.0
        out = {
            "placement_error_m": error,
            "object_tilt_rad": tilt,
            "is_placed": placed,
            "is_released": released,
            "hand_clearance_m": clearance,
            "is_success": placed and released and clearance >= self.clearance_m,
        }
        self._cache[name] = out
        return out

    def _clearance(self, name: str) -> float:
        """Smallest distance (m) of a hand geom from object ``name``, capped at twice
        the clearance asked for."""
        m, d = self.env.model, self.env.data
        cap = 2.0 * self.clearance_m
        fromto = np.zeros(6)
        best = cap
        for g in self._hand_geoms:
            for o in self._object_geoms[name]:
                best = min(best, float(mujoco.mj_geomDistance(m, d, g, o, cap, fromto)))
        return best

    # -- one known target ----------------------------------------------------------
    def target_spaces(self) -> dict[str, spaces.Space]:
        return {**super().target_spaces(), "place_target": _spot_space(1)}

    def target_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return {**super().target_obs(state), "place_target": self.spot.copy()}

    def target_outcome(self, state: np.ndarray) -> dict[str, Any]:
        env = self.env
        pos, ori = env.pose_errors(state[STATE_EE_POSE], env.goal)
        name = env.target_object
        outcome = self.tracker.outcome(name)
        del outcome["lift_held_s"]
        return {
            **outcome,
            **self.placement(name),
            "position_error_m": pos,
            "orientation_error_rad": ori,
        }

    def target_reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self.carry_terms(
            outcome["position_error_m"],
            outcome["orientation_error_rad"],
            outcome["is_grasped"],
            outcome["is_placed"],
            outcome["placement_error_m"],
            outcome["is_success"],
        )

    def target_info(self, state: np.ndarray) -> dict[str, Any]:
        return {"place_target": self.spot.copy()}

    def reward_terms(self, achieved_goal, desired_goal, info) -> dict[str, Any]:
        """Named reward terms of (batches of) achieved and desired goals (7,) and the
        ``info`` (one dict or a sequence of them) of the same steps."""
        fields = (
            ("is_grasped", bool),
            ("is_placed", bool),
            ("placement_error_m", float),
            ("is_success", bool),
        )
        return self.info_reward_terms(achieved_goal, desired_goal, info, self.carry_terms, fields)

    # -- candidates ------------------------------------------------------------------
    def candidate_spaces(self, n: int) -> dict[str, spaces.Space]:
        return {**super().candidate_spaces(n), "place_target": _spot_space(1)}

    def candidate_obs(self) -> dict[str, np.ndarray]:
        return {**super().candidate_obs(), "place_target": self.spot.copy()}

    def candidates_done(self, state: np.ndarray, errors) -> list:
        return [self.placement(n)["is_success"] for n in self.env.objects]

    def candidate_info(self, goal: int) -> dict[str, Any]:
        name = self.env.objects[goal]
        out = {**self.tracker.outcome(name), **self.placement(name)}
        del out["is_success"], out["lift_held_s"]  # the episode's own, from the operator
        return {**out, "place_target": self.spot.copy()}

    def user_view_extras(self) -> dict[str, Any]:
        return {**super().user_view_extras(), "task": "place", "place_target": self.spot.copy()}


def _spot_space(n: int) -> spaces.Box:
    """Box of ``n`` spot positions (3 n,), within +-3 m."""
    return spaces.Box(-3.0, 3.0, (3 * n,), dtype=np.float64)


def _grasp_over(xy: np.ndarray, height: float, yaw: float) -> np.ndarray:
    """The side grasp (7,) at ``height`` over the table point ``xy`` with approach
    ``yaw`` (rad), as :meth:`jaco_env.envs.scene.TableScene.grasp_pose` makes it."""
    from jaco_env.envs.scene import side_grasp_rotation
    from jaco_env.kinematics import mat_to_quat

    return np.concatenate([[xy[0], xy[1], height], mat_to_quat(side_grasp_rotation(yaw))])


__all__ = ["HAND_BODIES", "PLACE_SCENE_XML", "PlaceTask"]
