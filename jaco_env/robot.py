"""The one place that reads and writes MuJoCo data for the Jaco arm.

Dimensions and limits are read from the compiled model (``jaco_env/assets``), never
typed here; joints, actuators and sites are found by name.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
SCENE_XML = ASSETS_DIR / "scene.xml"

ARM_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
FINGER_JOINTS = ("finger1", "finger2", "finger3")
EE_SITE = "ee"
SCENE_CAMERA = "scene_camera"
_SITE = mujoco.mjtObj.mjOBJ_SITE

#: Layout of the robot-state vector returned by ``JacoRobot.state_vector``:
#: name -> slice. Environments put it first in their ``observation`` entry.
STATE_LAYOUT = {
    "qpos": slice(0, 6),
    "qvel": slice(6, 12),
    "finger_qpos": slice(12, 15),
    "ee_pos": slice(15, 18),
    "ee_quat": slice(18, 22),
    "ee_twist": slice(22, 28),
}
STATE_DIM = 28
#: The EE pose inside the state vector: ``ee_pos`` then ``ee_quat`` (7,), the
#: environments' ``achieved_goal``.
STATE_EE_POSE = slice(STATE_LAYOUT["ee_pos"].start, STATE_LAYOUT["ee_quat"].stop)

#: Finite observation bounds (generous physical envelopes, not limits): rad for a
#: continuous joint after many turns, rad/s, m, m/s and rad/s.
_BOUND_JOINT_RAD = 8 * np.pi
_BOUND_JOINT_VEL = 50.0
_BOUND_POS_M = 3.0
_BOUND_LIN_VEL = 20.0
_BOUND_ANG_VEL = 100.0


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """A slice equal to a run of consecutive indices, else the index array itself."""
    if idx.size and np.all(np.diff(idx) == 1):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


class _DataCopy:
    """A named accessor (as dm_control's ``physics.named.data``): the property
    ``robot.<name>`` is a copy of ``robot.data.<field>[robot.<index>]``."""

    def __init__(self, field: str, index: str, doc: str):
        self.field, self.index, self.__doc__ = field, index, doc

    def __get__(self, robot: JacoRobot | None, owner: type | None = None):
        if robot is None:
            return self
        return getattr(robot.data, self.field)[getattr(robot, self.index)].copy()


def home_error(qpos: np.ndarray, joint_limited: np.ndarray) -> np.ndarray:
    """``HOME_QPOS - qpos`` (rad), wrapped to [-pi, pi) on the continuous joints."""
    from jaco_env import HOME_QPOS

    err = HOME_QPOS - np.asarray(qpos, dtype=float)
    wrapped = np.remainder(err + np.pi, 2.0 * np.pi) - np.pi
    return np.where(joint_limited, err, wrapped)


def load_model(xml_path: str | Path = SCENE_XML) -> mujoco.MjModel:
    """Compile the scene (default) or another MJCF file that includes the arm."""
    return mujoco.MjModel.from_xml_path(str(xml_path))


class JacoRobot:
    """Typed access to the arm inside an ``MjModel``/``MjData`` pair.

    Args:
        model: compiled model containing the arm (joint, actuator and site names as
            in ``jaco_j2n6s300.xml``).
        data: its data.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model = model
        self.data = data
        arm_j = [model.joint(n) for n in ARM_JOINTS]
        fin_j = [model.joint(n) for n in FINGER_JOINTS]
        self.qpos_adr = np.array([j.qposadr[0] for j in arm_j])
        self.dof_adr = np.array([j.dofadr[0] for j in arm_j])
        self.finger_qpos_adr = np.array([j.qposadr[0] for j in fin_j])
        self.finger_dof_adr = np.array([j.dofadr[0] for j in fin_j])
        self.arm_actuators = np.array([model.actuator(n).id for n in ARM_JOINTS])
        self.finger_actuators = np.array([model.actuator(n).id for n in FINGER_JOINTS])
        self.ee_site = model.site(EE_SITE).id
        self.camera = model.camera(SCENE_CAMERA).id
        self.n_joints = len(ARM_JOINTS)

        ctrl = model.actuator_ctrlrange
        #: Joint velocity command bounds (rad/s), from the actuators.
        self.joint_vel_low = ctrl[self.arm_actuators, 0].copy()
        self.joint_vel_high = ctrl[self.arm_actuators, 1].copy()
        #: Finger velocity command bounds (rad/s), one command for all three fingers.
        self.finger_vel_low = float(ctrl[self.finger_actuators, 0].max())
        self.finger_vel_high = float(ctrl[self.finger_actuators, 1].min())
        #: Actuator torque limits (N m).
        self.joint_torque_limit = model.actuator_forcerange[self.arm_actuators, 1].copy()
        limited = np.array([model.jnt_limited[j.id] for j in arm_j], dtype=bool)
        rng = np.array([model.jnt_range[j.id] for j in arm_j])
        #: Joint position limits (rad); +-inf for continuous joints.
        self.joint_low = np.where(limited, rng[:, 0], -np.inf)
        self.joint_high = np.where(limited, rng[:, 1], np.inf)
        self.joint_limited = limited
        self.finger_low = float(model.jnt_range[fin_j[0].id, 0])
        self.finger_high = float(model.jnt_range[fin_j[0].id, 1])
        self._quat = np.empty(4)
        self._vel = np.empty(6)
        # Slices (faster than index arrays) when the joints are contiguous, as in the MJCF.
        self._qpos_idx = _as_slice(self.qpos_adr)
        self._dof_idx = _as_slice(self.dof_adr)
        self._finger_idx = _as_slice(self.finger_qpos_adr)
        self._arm_ctrl = _as_slice(self.arm_actuators)
        self._finger_ctrl = _as_slice(self.finger_actuators)
        self._limited_bounds = [
            (i, float(self.joint_low[i]), float(self.joint_high[i]))
            for i in np.flatnonzero(limited)
        ]

    # -- reading (each a copy) -----------------------------------------------------
    qpos = _DataCopy("qpos", "_qpos_idx", "Arm joint positions (6,), rad.")
    qvel = _DataCopy("qvel", "_dof_idx", "Arm joint velocities (6,), rad/s.")
    finger_qpos = _DataCopy("qpos", "_finger_idx", "Finger positions (3,), rad; larger is closed.")
    ee_pos = _DataCopy("site_xpos", "ee_site", "EE (DH tool frame) position (3,), m, base frame.")

    @property
    def ee_rot(self) -> np.ndarray:
        """End-effector rotation matrix (3, 3), base frame."""
        return self.data.site_xmat[self.ee_site].reshape(3, 3).copy()

    @property
    def ee_quat(self) -> np.ndarray:
        """End-effector orientation as a unit quaternion (w, x, y, z), w >= 0."""
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, self.data.site_xmat[self.ee_site])
        return q if q[0] >= 0 else -q

    @property
    def ee_twist(self) -> np.ndarray:
        """End-effector twist (6,) = [linear m/s; angular rad/s] in the base frame."""
        vel = self._vel
        mujoco.mj_objectVelocity(self.model, self.data, _SITE, self.ee_site, vel, 0)
        return np.concatenate([vel[3:], vel[:3]])

    def ee_jacobian(self) -> np.ndarray:
        """MuJoCo's site Jacobian (6, 6) of the arm joints, rows [v; w]."""
        jp = np.zeros((3, self.model.nv))
        jr = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jp, jr, self.ee_site)
        return np.vstack([jp[:, self.dof_adr], jr[:, self.dof_adr]])

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and rotation (3, 3) of ``scene_camera`` in the base frame.

        The camera looks along its -z axis (MuJoCo convention).
        """
        return (
            self.data.cam_xpos[self.camera].copy(),
            self.data.cam_xmat[self.camera].reshape(3, 3).copy(),
        )

    def state_vector(self) -> np.ndarray:
        """Robot state (28,) laid out as ``STATE_LAYOUT`` (a new array)."""
        d = self.data
        q = self._quat
        mujoco.mju_mat2Quat(q, d.site_xmat[self.ee_site])
        if q[0] < 0:
            q *= -1.0
        vel = self._vel
        mujoco.mj_objectVelocity(self.model, d, _SITE, self.ee_site, vel, 0)
        return np.concatenate(
            (
                d.qpos[self._qpos_idx],
                d.qvel[self._dof_idx],
                d.qpos[self._finger_idx],
                d.site_xpos[self.ee_site],
                q,
                vel[3:],
                vel[:3],
            )
        )

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite low/high bounds of ``state_vector`` for observation spaces."""
        high = np.concatenate(
            [
                np.where(self.joint_limited, self.joint_high, _BOUND_JOINT_RAD),
                np.full(6, _BOUND_JOINT_VEL),
                np.full(3, self.finger_high + 0.2),
                np.full(3, _BOUND_POS_M),
                np.ones(4),
                np.full(3, _BOUND_LIN_VEL),
                np.full(3, _BOUND_ANG_VEL),
            ]
        )
        low = -high
        low[STATE_LAYOUT["qpos"]] = np.where(self.joint_limited, self.joint_low, -_BOUND_JOINT_RAD)
        low[STATE_LAYOUT["finger_qpos"]] = self.finger_low - 0.2
        return low, high

    # -- writing -------------------------------------------------------------------
    def command(self, joint_vel: np.ndarray, finger_vel: float = 0.0) -> None:
        """Set the velocity-servo targets: six joint velocities and one finger velocity.

        Values are clipped to the actuators' control ranges.
        """
        self.set_ctrl(
            np.clip(joint_vel, self.joint_vel_low, self.joint_vel_high),
            min(max(float(finger_vel), self.finger_vel_low), self.finger_vel_high),
        )

    def set_ctrl(self, joint_vel: np.ndarray, finger_vel: float) -> None:
        """Write the velocity-servo targets as given: no clipping, no checks.

        For callers that validated the values already (the environments' action
        contract); :meth:`command` is the checked setter.

        Args:
            joint_vel: six joint velocities (rad/s).
            finger_vel: one velocity for all three fingers (rad/s, positive closes).
        """
        ctrl = self.data.ctrl
        ctrl[self._arm_ctrl] = joint_vel
        ctrl[self._finger_ctrl] = finger_vel

    def set_state(
        self,
        qpos: np.ndarray,
        qvel: np.ndarray | None = None,
        finger_qpos: float | np.ndarray | None = None,
    ) -> None:
        """Write joint positions (and optionally velocities, fingers), then run forward
        kinematics so every derived quantity is current.

        Raises:
            ValueError: ``qpos`` (or ``qvel``) is missing, not six values, or not
                finite; the simulation is untouched.
        """
        for name, value in (("qpos", qpos), ("qvel", qvel)):
            if value is None and name == "qvel":
                continue
            arr = None if value is None else np.asarray(value, dtype=float)
            if arr is None or arr.shape != (len(self.qpos_adr),) or not np.all(np.isfinite(arr)):
                raise ValueError(
                    f"{name} must be {len(self.qpos_adr)} finite joint values, got {value!r}"
                )
            if np.any(np.abs(arr) > _BOUND_JOINT_RAD):
                raise ValueError(
                    f"{name} must lie within +-{_BOUND_JOINT_RAD:.4g} "
                    f"({'rad' if name == 'qpos' else 'rad/s'}), got {value!r}"
                )
        if finger_qpos is not None:
            f = np.asarray(finger_qpos, dtype=float)
            lo, hi = self.finger_low - 0.2, self.finger_high + 0.2
            if f.size not in (1, 3) or not np.all(np.isfinite(f)) or f.min() < lo or f.max() > hi:
                raise ValueError(
                    f"finger_qpos must be 1 or 3 finite values in [{lo:.3g}, {hi:.3g}] rad, "
                    f"got {finger_qpos!r}"
                )
        self.data.qpos[self.qpos_adr] = qpos
        self.data.qvel[self.dof_adr] = 0.0 if qvel is None else qvel
        if finger_qpos is not None:
            self.data.qpos[self.finger_qpos_adr] = finger_qpos
            self.data.qvel[self.finger_dof_adr] = 0.0
        self.data.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def joint_limit_violation(self, qpos=None, tol: float = 1e-3) -> bool:
        """Whether any limited arm joint is outside its range by more than ``tol`` rad."""
        q = self.data.qpos[self._qpos_idx] if qpos is None else qpos
        return any(not low - tol <= q[i] <= high + tol for i, low, high in self._limited_bounds)
