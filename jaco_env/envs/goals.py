"""Where an environment's observed goals come from: ``gym.make(ID, goal_source=...)``.

``"ground_truth"`` (the default)
    The observation shows the scene's true grasp poses (:class:`TruthGoals`).
``"camera"``
    At every reset the simulated D435 on ``scene_camera`` captures the table once (the
    objects are static) and the thesis's chain (:func:`jaco_env.perception.perceive_grasps`)
    finds the objects and their grasps, mapped to the robot base frame through a
    calibration fixed at construction (:class:`CameraGoals`). The observed goals are
    those perceived grasps; success and the wrong-goal test stay judged against the
    true ones.

Seeding of the camera source: the calibration's clicks and depth noise come from
``numpy.random.default_rng([calibration_seed, CALIBRATION_STREAM])`` at construction (a
rig is calibrated once); each seeded reset draws the frame's depth noise and RANSAC
from ``default_rng([seed, PERCEPTION_STREAM])``, and unseeded resets continue that
generator; the env's ``np_random`` is never touched, so the scene, the goal and the
user are those of the ground-truth source under the same seed.

Which slot a perceived object fills: slot i holds the perceived grasp nearest the true
grasp of placed object i, within ``match_radius_m`` (greedy, nearest pairs first). The
truth orders the slots only, as the ground-truth source's slot order is the placement
order. An object without a match is *not found*: its slot holds the arm's end-effector
pose at reset (a NaN-free placeholder no user moves to), its mask entry is False, and
the episode runs on. The approach side of a grasp is the task's choice, not a property
of the object: a perceived grasp is turned about the vertical by the same seeded offset
from the radial approach as the true grasp of its object, so perceived and true goals
differ by the perception error alone.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from jaco_env.checks import integer, one_of
from jaco_env.kinematics import mat_to_quat
from jaco_env.perception.calibration import CameraCalibration
from jaco_env.perception.camera import D435Camera
from jaco_env.perception.grasp import quat_to_mat
from jaco_env.perception.pipeline import (
    METHODS,
    PerceptionConfig,
    PerceptionResult,
    perceive_grasps,
)
from jaco_env.robot import SCENE_CAMERA

#: ``goal_source`` choices.
GOAL_SOURCES = ("ground_truth", "camera")
#: Second word of the calibration generator's seed, ``[calibration_seed, this]``.
CALIBRATION_STREAM = 101
#: Second word of the perception generator's seed, ``[reset seed, this]``.
PERCEPTION_STREAM = 102
#: Largest distance (m) between a perceived and a true grasp point that still pairs them.
MATCH_RADIUS_M = 0.05


@dataclass(frozen=True)
class ObservedGoals:
    """What the policy is shown of the placed objects, slot i for object i."""

    poses: np.ndarray
    """(n, 7) goal poses, position (m) + quaternion (w first), base frame."""
    found: np.ndarray
    """(n,) bool, read-only: the object was perceived (always True for the truth)."""
    not_found: tuple[str, ...]
    """Names of the placed objects the camera did not find."""
    perceived: bool
    """True when ``poses`` come from the camera, False when they are the truth."""


def turn_about_vertical(goal: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Goal (7,) turned by ``yaw_rad`` (rad) about the base z axis through its point."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.concatenate([goal[:3], mat_to_quat(rz @ quat_to_mat(goal[3:7]))])


def match_goals(perceived: np.ndarray, truth: np.ndarray, radius_m: float) -> np.ndarray:
    """Index (n,) of the perceived goal (m, 7) paired with each true goal (n, 7), -1 for
    none: nearest pairs of grasp points first, each used once, none farther than
    ``radius_m`` (m)."""
    out = np.full(len(truth), -1)
    if len(perceived) == 0:
        return out
    d = np.linalg.norm(truth[:, None, :3] - perceived[None, :, :3], axis=-1)
    used: set[int] = set()
    for flat in np.argsort(d, axis=None, kind="stable"):
        i, j = divmod(int(flat), d.shape[1])
        if d[i, j] > radius_m:
            break
        if out[i] < 0 and j not in used:
            out[i] = j
            used.add(j)
    return out


class TruthGoals:
    """``goal_source="ground_truth"``: the observation shows the true grasp poses.

    Args:
        model: the compiled scene (for the MJCF camera position).
    """

    name = "ground_truth"
    perceived = False
    calibration: CameraCalibration | None = None
    last_result: PerceptionResult | None = None

    def __init__(self, model: mujoco.MjModel):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        self._camera_pos_m = data.cam_xpos[model.camera(SCENE_CAMERA).id].copy()

    @property
    def camera_position_m(self) -> np.ndarray:
        """Position (3,) of ``scene_camera`` in the base frame (m), from the MJCF."""
        return self._camera_pos_m.copy()

    @property
    def seeded(self) -> bool:
        """Always True: this source draws nothing."""
        return True

    def reseed(self, seed: int) -> None:
        """Nothing to seed."""

    def observe(self, data, names, true_poses, approach_yaw_rad, placeholder) -> ObservedGoals:
        """The true poses themselves (the same array, no copy)."""
        found = np.ones(len(names), dtype=bool)
        found.flags.writeable = False
        return ObservedGoals(true_poses, found, (), perceived=False)

    def close(self) -> None:
        """Nothing to release."""


def load_calibration(calibration: CameraCalibration | str | os.PathLike) -> CameraCalibration:
    """A :class:`CameraCalibration` as given, or read from a JSON file written by
    :meth:`CameraCalibration.save`."""
    if isinstance(calibration, CameraCalibration):
        return calibration
    if isinstance(calibration, (str, os.PathLike)):
        return CameraCalibration.load(Path(calibration))
    raise TypeError(
        "calibration must be a CameraCalibration or the path of its JSON file, got "
        f"{type(calibration).__name__}"
    )


class CameraGoals:
    """``goal_source="camera"``: goals perceived by the simulated D435 (module docstring).

    Args:
        model: the compiled scene.
        calibration: camera -> base calibration, or the path of its JSON file; None:
            run the four-point click calibration now, seeded by ``calibration_seed``.
        calibration_seed: seed of that calibration (non-negative int).
        method: grasp method of :func:`~jaco_env.perception.perceive_grasps`.
        noise: D435 depth noise on (False: an ideal depth camera).
        config: parameters of the perception chain (None: its defaults).
        match_radius_m: pairing radius of perceived and true grasp points (m).
        width: image width (px).
        height: image height (px).
    """

    name = "camera"
    perceived = True

    def __init__(
        self,
        model: mujoco.MjModel,
        calibration: CameraCalibration | str | os.PathLike | None = None,
        calibration_seed: int = 0,
        method: str = "refined",
        noise: bool = True,
        config: PerceptionConfig | None = None,
        match_radius_m: float = MATCH_RADIUS_M,
        width: int = 640,
        height: int = 480,
    ):
        if method not in METHODS:
            raise ValueError(f"perception_method must be one of {METHODS}, got {method!r}")
        self.model = model
        self.method = method
        self.noise = bool(noise)
        self.config = config
        self.match_radius_m = float(match_radius_m)
        self.width, self.height = int(width), int(height)
        self._camera: D435Camera | None = None
        if calibration is None:
            seed = int(calibration_seed)
            if seed < 0:
                raise ValueError(f"calibration_seed must be a non-negative int, got {seed}")
            rng = np.random.default_rng([seed, CALIBRATION_STREAM])
            calibration = CameraCalibration.calibrate(model, rng, self.camera)
        self.calibration = load_calibration(calibration)
        self._rng: np.random.Generator | None = None
        self.last_result: PerceptionResult | None = None
        """The latest reset's :class:`~jaco_env.perception.PerceptionResult`."""

    @property
    def camera(self) -> D435Camera:
        """The D435 (its renderer is created on first use, again after ``close``)."""
        if self._camera is None:
            self._camera = D435Camera(
                self.model,
                width=self.width,
                height=self.height,
                noise=self.noise,
                rgb=False,
                labels=False,
            )
        return self._camera

    @property
    def camera_position_m(self) -> np.ndarray:
        """Calibrated position (3,) of the camera's optical centre, base frame (m)."""
        return self.calibration.base_from_optical[:3, 3].copy()

    @property
    def seeded(self) -> bool:
        """Whether a reset has seeded the perception generator yet."""
        return self._rng is not None

    def reseed(self, seed: int) -> None:
        """Seed the perception generator from a reset's seed (-1, unknown: entropy)."""
        self._rng = np.random.default_rng([int(seed), PERCEPTION_STREAM] if seed >= 0 else None)

    def observe(
        self,
        data: mujoco.MjData,
        names: list[str],
        true_poses: np.ndarray,
        approach_yaw_rad: list[float],
        placeholder: np.ndarray,
    ) -> ObservedGoals:
        """Capture ``data`` once, perceive the grasps and fill one slot per placed object.

        Args:
            data: the simulation, objects placed.
            names: the placed objects, slot order.
            true_poses: (n, 7) their true grasp poses (pairing only).
            approach_yaw_rad: (n,) the task's approach offsets from the radial (rad).
            placeholder: (7,) pose of a slot whose object is not found.

        Raises:
            RuntimeError: the camera finds nothing on the table.
        """
        if self._rng is None:
            self.reseed(-1)
        frame = self.camera.capture(data, self._rng)
        where = f"goal_source='camera': the D435 on {self.camera.camera_name!r}"
        try:
            result = perceive_grasps(frame, self.calibration, self.method, self._rng, self.config)
        except ValueError as err:
            raise RuntimeError(f"{where} sees nothing to perceive ({err})") from err
        if not result.objects:
            raise RuntimeError(
                f"{where} found no object on the table (check the calibration and that "
                "objects are placed in its view)"
            )
        self.last_result = result
        perceived = result.goals()
        pair = match_goals(perceived, np.asarray(true_poses), self.match_radius_m)
        poses = np.empty((len(names), 7))
        for i, j in enumerate(pair.tolist()):
            ok = j >= 0 and bool(np.all(np.isfinite(perceived[j])))
            pair[i] = j if ok else -1
            poses[i] = turn_about_vertical(perceived[j], approach_yaw_rad[i]) if ok else placeholder
        found = pair >= 0
        found.flags.writeable = False
        missing = tuple(n for n, f in zip(names, found.tolist(), strict=True) if not f)
        return ObservedGoals(poses, found, missing, perceived=True)

    def close(self) -> None:
        """Release the camera's renderer."""
        if self._camera is not None:
            self._camera.close()
            self._camera = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_camera"] = None  # an OpenGL context does not pickle; made again on use
        return state


def make_goal_source(
    goal_source: str,
    model: mujoco.MjModel,
    calibration: CameraCalibration | str | os.PathLike | None = None,
    calibration_seed: int = 0,
    perception_method: str = "refined",
    camera_noise: bool = True,
) -> TruthGoals | CameraGoals:
    """The goal source named ``goal_source`` (one of :data:`GOAL_SOURCES`).

    Raises:
        ValueError: an unknown name, or a calibration given to the ground-truth source.
    """
    if goal_source not in GOAL_SOURCES:
        raise ValueError(f"goal_source must be one of {GOAL_SOURCES}, got {goal_source!r}")
    # checked whichever source is used: a typo must not pass silently with ground truth
    one_of("perception_method", perception_method, METHODS)
    integer("calibration_seed", calibration_seed, 0)
    if goal_source == "ground_truth":
        if calibration is not None:
            raise ValueError("calibration is only used with goal_source='camera'")
        return TruthGoals(model)
    return CameraGoals(
        model,
        calibration=calibration,
        calibration_seed=calibration_seed,
        method=perception_method,
        noise=camera_noise,
    )


__all__ = [
    "CALIBRATION_STREAM",
    "GOAL_SOURCES",
    "MATCH_RADIUS_M",
    "PERCEPTION_STREAM",
    "CameraGoals",
    "ObservedGoals",
    "TruthGoals",
    "load_calibration",
    "make_goal_source",
    "match_goals",
    "turn_about_vertical",
]
