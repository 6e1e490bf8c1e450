"""From an ``NMPCConfig`` to a ready QP back end: the problem resolved against the
MuJoCo model (actuator ranges, camera), compiled or loaded from the cache, and bound
to the core's buffers through the back end that ``qp_solver`` asks for."""

from __future__ import annotations

import ctypes
import warnings
from dataclasses import dataclass

import mujoco
import numpy as np

from jaco_env.robot import SCENE_XML, JacoRobot, load_model
from policies.nmpc import csource
from policies.nmpc.backend import QPBackend, RtiBuffers
from policies.nmpc.codegen import compile_functions
from policies.nmpc.condensed import CondensedBackend
from policies.nmpc.config import NMPCConfig
from policies.nmpc.ocp import DEFAULT_ARM_POINTS, NU, WHOLE_ARM_POINTS, Ocp, OcpSpec
from policies.nmpc.riccati import RiccatiBackend


@dataclass(frozen=True)
class RobotLimits:
    """What the NMPC reads from the MuJoCo scene."""

    joint_vel_low: np.ndarray
    """Lower joint-velocity bounds (6,), rad/s: the actuators', or the config's tighter."""
    joint_vel_high: np.ndarray
    """Upper joint-velocity bounds (6,), rad/s."""
    finger_vel_limit: float
    """|Finger velocity| limit (rad/s)."""
    joint_limited: np.ndarray
    """Which joints have position limits (6,), bool."""
    joint_pos_low: np.ndarray
    """Lower joint ranges of the model (6,), rad; -inf on the continuous joints."""
    joint_pos_high: np.ndarray
    """Upper joint ranges of the model (6,), rad; +inf on the continuous joints."""
    camera_pos_m: np.ndarray
    """Position of ``cfg.camera_name`` (3,), m: the default apex of the line of sight
    (a run-time parameter, ``NMPCExpert.set_camera_position``)."""


def robot_limits(cfg: NMPCConfig) -> RobotLimits:
    """The bounds and the camera of ``cfg.scene_xml`` (default: the ``jaco_env`` scene)."""
    model = load_model(cfg.scene_xml or SCENE_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    robot = JacoRobot(model, data)
    lo, hi = robot.joint_vel_low.copy(), robot.joint_vel_high.copy()
    if cfg.joint_velocity_limit_radps is not None:
        lim = np.broadcast_to(np.asarray(cfg.joint_velocity_limit_radps, float), (NU,))
        lo, hi = np.maximum(lo, -lim), np.minimum(hi, lim)
    limited = np.asarray(robot.joint_limited, bool).copy()
    return RobotLimits(
        joint_vel_low=lo,
        joint_vel_high=hi,
        finger_vel_limit=robot.finger_vel_high,
        joint_limited=limited,
        joint_pos_low=robot.joint_low.copy(),
        joint_pos_high=robot.joint_high.copy(),
        camera_pos_m=data.cam_xpos[model.camera(cfg.camera_name).id].copy(),
    )


def ocp_spec(cfg: NMPCConfig, limits: RobotLimits) -> OcpSpec:
    """The formulation the config asks for (switched-off constraints as None). The joint
    boxes are the config's intersected with the model's joint ranges shrunk by
    ``joint_margin_rad``: the thesis's 0.33 rad lower box of joint 3 lies 1.6 mrad
    outside the arm's 19 deg limit."""
    low = np.maximum(cfg.joint_low_rad, limits.joint_pos_low + cfg.joint_margin_rad)
    high = np.minimum(cfg.joint_high_rad, limits.joint_pos_high - cfg.joint_margin_rad)
    return OcpSpec(
        model=cfg.model,
        horizon=cfg.horizon,
        ts_s=cfg.ts_s,
        u_low=tuple(limits.joint_vel_low) if cfg.joint_velocity_bounds else None,
        u_high=tuple(limits.joint_vel_high) if cfg.joint_velocity_bounds else None,
        joint_low=tuple(low) if cfg.joint_position_bounds else None,
        joint_high=tuple(high) if cfg.joint_position_bounds else None,
        ee_speed_max_mps=cfg.speed_margin * cfg.ee_speed_max_mps if cfg.ee_speed_bound else None,
        ee_angular_speed_max_radps=(
            cfg.speed_margin * cfg.ee_angular_speed_max_radps
            if cfg.ee_angular_speed_bound
            else None
        ),
        ee_height_min_m=cfg.ee_height_min_m + cfg.ground_margin_m if cfg.ground_bound else None,
        occlusion_radius_m=cfg.occlusion_radius_m if cfg.occlusion_bound else None,
        occlusion_frames=tuple(cfg.occlusion_frames),
        slack_penalty=cfg.slack_penalty,
        slack_hessian=cfg.slack_hessian,
        speed_rows_stages=cfg.speed_rows_stages,
        obstacles=int(cfg.obstacle_slots) if cfg.obstacle_bound else 0,
        arm_points=DEFAULT_ARM_POINTS + (WHOLE_ARM_POINTS if cfg.whole_arm_slots else ()),
        whole_arm_slots=int(cfg.whole_arm_slots) if cfg.obstacle_bound else 0,
    )


def make_backend(cfg: NMPCConfig, built: Ocp, buffers: RtiBuffers) -> tuple[QPBackend, dict]:
    """Compile (or load) the solver library and bind the back end ``cfg.qp_solver``
    asks for (``"riccati"`` needs the compiled code; ``"auto"`` prefers it).

    Returns:
        ``(backend, info)``: ``info`` is ``codegen.compile_functions``'s plus
        ``condensing`` (``"c"`` or ``"casadi"``) and ``qp_solver``.
    """
    info = {"compiled": False, "cached": False, "path": None, "build_s": 0.0}
    lib = meas = None
    if cfg.compile:
        funcs, info = compile_functions(
            built.functions,
            f"nmpc_{cfg.model}_N{cfg.horizon}",
            compiler=cfg.compiler,
            flags=cfg.compile_flags,
            directory=cfg.cache_dir,
            extra_source=csource.source(built),
        )
        if info["compiled"]:
            meas = funcs[-1]  # nmpc_meas; everything else is called from C
            lib = ctypes.CDLL(info["path"])
    info["condensing"] = "c" if lib is not None else "casadi"
    want = cfg.qp_solver
    if want == "auto":
        want = "riccati" if lib is not None else "condensed"
    if want == "riccati" and lib is None:
        if cfg.qp_solver == "riccati":
            warnings.warn(
                "qp_solver='riccati' needs the compiled solver: using 'condensed'",
                RuntimeWarning,
                stacklevel=3,
            )
        want = "condensed"
    info["qp_solver"] = want
    if want == "riccati":
        return RiccatiBackend(buffers, built, lib, meas), info
    return CondensedBackend(buffers, built, lib, meas, cfg.qp_max_iterations), info
