"""Pick-up: grasp an object and hold it ``lift_height_m`` up for ``hold_time_s``, in the
free-object scene with the worm-gear hand (:mod:`jaco_env.tasks.pickup_scene`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from jaco_env.checks import finite_number
from jaco_env.envs.scene import OBJECT_NAMES
from jaco_env.robot import STATE_EE_POSE
from jaco_env.tasks.base import Task
from jaco_env.tasks.pickup_scene import (
    PICKUP_SCENE_XML,
    PickUpScene,
    PickUpTracker,
    WormGearHand,
    as_infos,
    check_pickup_keywords,
    configure_hand,
    settle_objects,
)


class PickUpTask(Task):
    """Grasp the goal object and lift it (``jaco_env.envs.pickup`` documents the
    rules, the reward and the ``info`` entries).

    Args:
        reward_type: ``"dense"`` or ``"sparse"`` (one known target).
        orientation_weight: metres of position error worth one radian (dense reward).
        lift_height_m: lift above the rest height that counts (m).
        hold_time_s: how long the lifted object must be held (s).
        drop_height_m: height above rest from which leaving the grasp is a drop (m).
        settle_steps: physics steps at reset that let the placed objects settle.
    """

    name = "pickup"
    scene_xml = PICKUP_SCENE_XML
    scene_class = PickUpScene
    objects_move = True
    needs_grasp = True

    def __init__(
        self,
        reward_type: str = "dense",
        orientation_weight: float = 0.1,
        lift_height_m: float = 0.10,
        hold_time_s: float = 1.0,
        drop_height_m: float = 0.02,
        settle_steps: int = 20,
    ):
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type must be 'dense' or 'sparse', got {reward_type!r}")
        check_pickup_keywords(lift_height_m, hold_time_s, drop_height_m, settle_steps)
        finite_number("orientation_weight", orientation_weight, 0.0)
        self.reward_type = reward_type
        self.orientation_weight = float(orientation_weight)
        self.lift_height_m = float(lift_height_m)
        self.hold_time_s = float(hold_time_s)
        self.drop_height_m = float(drop_height_m)
        self.settle_steps = int(settle_steps)
        self.tracker: PickUpTracker | None = None
        self.hand = WormGearHand()

    def bind(self, env) -> None:
        super().bind(env)
        configure_hand(env.model)
        self.tracker = PickUpTracker(
            env.model,
            env.data,
            env.scene,
            self.lift_height_m,
            self.hold_time_s,
            self.drop_height_m,
        )

    # -- reset ---------------------------------------------------------------------
    def place(self, n_objects: int, n_checked: int | None) -> tuple[list[str], np.ndarray]:
        env = self.env
        objects, _ = env.sample_scene(n_objects, n_checked)
        settle_objects(env.robot, self.settle_steps)
        # Grasp poses of the settled objects, with the approach sides the sample drew.
        yaw = env.scene.approach_yaw_rad
        poses = np.array([env.grasp_pose(n, yaw[n]) for n in objects])
        self.tracker.reset(objects)
        self.hand.reset()
        return objects, poses

    def check_options(self, options: dict | None) -> None:
        goal = None if options is None else options.get("goal_object")
        if goal is not None and goal not in OBJECT_NAMES:
            raise ValueError(f"goal_object must be one of {OBJECT_NAMES}, got {goal!r}")

    def apply_options(self, options: dict | None) -> None:
        self.env.scene.goal_object = None if options is None else options.get("goal_object")

    def clear_options(self) -> None:
        self.env.scene.goal_object = None

    # -- the step ------------------------------------------------------------------
    def command_fingers(self, finger_command: float) -> float:
        return self.hand.command(finger_command)

    def update(self, dt: float) -> None:
        self.tracker.update(dt)

    # -- one known target ----------------------------------------------------------
    def target_spaces(self) -> dict[str, spaces.Space]:
        pose = self.env.pose_space()
        return {
            **super().target_spaces(),
            "object_pose": pose,
            "object_lift_m": spaces.Box(-3.0, 3.0, (1,), dtype=np.float64),
            "finger_contacts": spaces.Box(0.0, 1.0, (3,), dtype=np.float64),
        }

    def target_obs(self, state: np.ndarray) -> dict[str, np.ndarray]:
        name = self.env.target_object
        return {
            **super().target_obs(state),
            "object_pose": self.env.scene.object_pose(name),
            "object_lift_m": np.array([self.tracker.lift_m(name)]),
            "finger_contacts": self.tracker.contacts[OBJECT_NAMES.index(name)].astype(float),
        }

    def target_outcome(self, state: np.ndarray) -> dict[str, Any]:
        env = self.env
        pos, ori = env.pose_errors(state[STATE_EE_POSE], env.goal)
        outcome = self.tracker.outcome(env.target_object)
        return {**outcome, "position_error_m": pos, "orientation_error_rad": ori}

    def target_reward_terms(self, state: np.ndarray, outcome: dict[str, Any]) -> dict[str, float]:
        return self.terms(
            outcome["position_error_m"],
            outcome["orientation_error_rad"],
            outcome["is_grasped"],
            outcome["object_lift_m"],
            outcome["is_success"],
        )

    def terms(self, pos_err, ori_err, grasped, lift, success) -> dict[str, Any]:
        """Reward terms (floats or arrays): module docstring of ``jaco_env.envs.pickup``."""
        if self.reward_type == "sparse":
            if np.ndim(success):
                return {"success": np.where(success, 0.0, -1.0)}
            return {"success": 0.0 if success else -1.0}
        if np.ndim(grasped) or np.ndim(pos_err):
            g = np.asarray(grasped, dtype=bool)
            free = np.where(g, 0.0, 1.0)
            lifted = np.clip(np.asarray(lift, dtype=float), 0.0, self.lift_height_m)
            return {
                "position": -free * pos_err,
                "orientation": -free * self.orientation_weight * ori_err,
                "grasp": np.where(g, 0.5, 0.0),
                "lift": np.where(g, 5.0 * lifted, 0.0),
            }
        if grasped:
            return {
                "position": 0.0,
                "orientation": 0.0,
                "grasp": 0.5,
                "lift": 5.0 * min(max(lift, 0.0), self.lift_height_m),
            }
        return {
            "position": -pos_err,
            "orientation": -self.orientation_weight * ori_err,
            "grasp": 0.0,
            "lift": 0.0,
        }

    def carry_terms(self, pos_err, ori_err, grasped, placed, place_err, success) -> dict:
        """Reward terms (floats or arrays) of a task that carries the grasped object
        somewhere (place, drink). Dense: ``reach`` = -(position error +
        ``orientation_weight`` x orientation error) to the grasp pose until the object
        is grasped or placed; ``grasp`` = +0.5 while grasped; ``carry`` = -the
        carry's error ``place_err`` (m: the object from the spot, the rim from the
        mouth) while grasped; ``success`` = +1 on success. Sparse: ``success`` = -1
        until success, then 0."""
        if not any(np.ndim(v) for v in (pos_err, ori_err, grasped, placed, place_err, success)):
            return self._scalar_carry_terms(pos_err, ori_err, grasped, placed, place_err, success)
        success = np.asarray(success, dtype=bool)
        if self.reward_type == "sparse":
            value = np.where(success, 0.0, -1.0)
            return {"success": value if value.ndim else float(value)}
        g = np.asarray(grasped, dtype=bool)
        free = ~(g | np.asarray(placed, dtype=bool))
        terms = {
            "reach": np.where(free, -(pos_err + self.orientation_weight * ori_err), 0.0),
            "grasp": np.where(g, 0.5, 0.0),
            "carry": np.where(g, -np.asarray(place_err, dtype=float), 0.0),
            "success": np.where(success, 1.0, 0.0),
        }
        return terms

    def _scalar_carry_terms(self, pos_err, ori_err, grasped, placed, place_err, success) -> dict:
        """:meth:`carry_terms` of one step."""
        if self.reward_type == "sparse":
            return {"success": 0.0 if success else -1.0}
        free = not (grasped or placed)
        return {
            "reach": -(float(pos_err) + self.orientation_weight * float(ori_err)) if free else 0.0,
            "grasp": 0.5 if grasped else 0.0,
            "carry": -float(place_err) if grasped else 0.0,
            "success": 1.0 if success else 0.0,
        }

    def reward_terms(self, achieved_goal, desired_goal, info) -> dict[str, Any]:
        """Named reward terms of (batches of) achieved and desired goals (7,) and the
        ``info`` (one dict or a sequence of them) of the same steps."""
        fields = (("is_grasped", bool), ("object_lift_m", float), ("is_success", bool))
        return self.info_reward_terms(achieved_goal, desired_goal, info, self.terms, fields)

    def info_reward_terms(self, achieved_goal, desired_goal, info, terms, fields) -> dict:
        """``terms(pos_err, ori_err, *values)``: the pose errors of the goals and the
        ``info`` entries ``fields`` ((key, type) pairs, in order) of one step (one
        dict) or of a batch (a sequence of dicts, the values as arrays of the errors'
        shape)."""
        env = self.env
        achieved_goal = np.asarray(achieved_goal, dtype=float)
        desired_goal = np.asarray(desired_goal, dtype=float)
        if isinstance(info, Mapping):
            pos, ori = env.pose_errors(achieved_goal, desired_goal)
            return terms(pos, ori, *(kind(info[key]) for key, kind in fields))
        infos = as_infos(info)
        pos, ori = env.goal_errors(achieved_goal, desired_goal)
        shape = np.shape(pos)
        values = (
            np.array([i[key] for i in infos], dtype=kind).reshape(shape) for key, kind in fields
        )
        return terms(pos, ori, *values)

    def compute_reward(self, achieved_goal, desired_goal, info) -> Any:
        """Reward of (batches of) achieved and desired goals with their steps' ``info``,
        equal to ``step``'s."""
        return sum(self.reward_terms(achieved_goal, desired_goal, info).values())

    # -- candidates ------------------------------------------------------------------
    def candidate_spaces(self, n: int) -> dict[str, spaces.Space]:
        return {
            "candidate_contacts": spaces.Box(0.0, 1.0, (3 * n,), dtype=np.float64),
            "candidate_lift_m": spaces.Box(-3.0, 3.0, (n,), dtype=np.float64),
        }

    def candidate_obs(self) -> dict[str, np.ndarray]:
        objects, tracker = self.env.objects, self.tracker
        rows = [OBJECT_NAMES.index(n) for n in objects]
        return {
            "candidate_contacts": tracker.contacts[rows].astype(float).ravel(),
            "candidate_lift_m": np.array([tracker.lift_m(n) for n in objects]),
        }

    def candidates_done(self, state: np.ndarray, errors) -> list:
        return [self.tracker.lifted(n) for n in self.env.objects]

    def candidate_info(self, goal: int) -> dict[str, Any]:
        out = self.tracker.outcome(self.env.objects[goal])
        del out["is_success"]  # the episode's own, from the operator
        return out

    def user_view_extras(self) -> dict[str, Any]:
        held = self.tracker.in_hand()
        return {
            "task": "pickup",
            "held_lift_m": None if held is None else self.tracker.lift_m(held),
            "lift_height_m": self.tracker.lift_height_m,
            "held_index": None if held is None else self.env.objects.index(held),
        }


__all__ = ["PickUpTask"]
