"""The thesis NMPC (chapter 3.3, 4.5, appendix B) as a fast policy object.

``NMPCExpert`` solves, at every call, one Gauss-Newton real-time iteration (RTI) of

    min  sum_k ||h(x_k, u_k) - y_ref||^2_W + ||h_N(x_N) - y_N||^2_{W_N}
    s.t. x_0 = x_measured, x_{k+1} = RK4(x_k, u_k), constraints (softened, L1),

with ``h = [p_ee, dq, v_ee, w_ee, theta_dot]`` (18) and ``h_N = [p_ee, dq]`` (6),
multiple shooting, warm start and shifting. Two models share the API: ``"jacobian"``
(the thesis's 13 states, eq. 3.8) and ``"kinematic"`` (6 joint states, EE pose by
forward kinematics). Weight modes are run-time parameters: switching never rebuilds.

Speed: small CasADi-generated stage functions (dynamics + sensitivities, Gauss-Newton
blocks, constraints + Jacobians) are compiled with gcc together with two hand-written C
QP back ends and cached on disk (``policies._codegen``; build time independent of N),
called through ctypes on preallocated numpy arrays. The default, ``qp_solver="riccati"``
(``policies._riccati``), keeps the states and solves the multiple-shooting QP by a
Riccati recursion with warm-started active sets: O(N) per iteration, usually one
pass per call. ``"condensed"`` eliminates the states (``policies._condensing``) and
hot-starts a dense qpOASES instance owned by the controller (6N controls + 6 slacks,
``Function.buffer()`` call). Without a compiler, the condensing runs as one uncompiled
CasADi MX function with qpOASES (same QP as the compiled condensed path).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field, fields

import casadi as ca
import mujoco
import numpy as np

from jaco_env import kinematics as kin
from jaco_env.robot import (
    SCENE_CAMERA,
    SCENE_XML,
    STATE_LAYOUT,
    JacoRobot,
    home_error,
    load_model,
)
from jaco_env.users.joystick import COMMAND_DIM, COMMAND_LAYOUT
from policies import _condensing, _riccati
from policies import _nmpc_ocp as ocp
from policies._codegen import DEFAULT_FLAGS, compile_functions

__all__ = [
    "MODE_PRESETS",
    "ModeWeights",
    "NMPCConfig",
    "NMPCExpert",
    "NMPCRecord",
]

#: ``NMPCConfig.qp_solver`` choices.
QP_SOLVERS = ("auto", "condensed", "riccati")

#: Thesis joint boxes (section 4.5.1), rad.
THESIS_JOINT_LOW_RAD = (3.14, 2.50, 0.33, -6.28, -6.28, -6.28)
THESIS_JOINT_HIGH_RAD = (6.28, 5.46, 5.95, 6.28, 6.28, 6.28)
#: Upper bound of the distance from the shoulder (joint 2 axis) to the tool, m.
REACH_M = kin.D2 + kin.D3 + kin.D4 + kin.D5 + kin.D6 + kin.E2
_SHOULDER_M = (0.0, 0.0, kin.D1)


@dataclass(frozen=True)
class ModeWeights:
    """Diagonal weights of one mode: stage ``W_k`` (18,) and terminal ``W_N`` (6,).

    Block order (stage): EE position 3, quaternion error 3, EE linear velocity 3,
    EE angular velocity 3, joint velocities 6; terminal: position 3, quaternion error 3.
    """

    stage: tuple[float, ...]
    terminal: tuple[float, ...]

    def __post_init__(self):
        stage = tuple(float(w) for w in self.stage)
        terminal = tuple(float(w) for w in self.terminal)
        if len(stage) != ocp.NH or len(terminal) != ocp.NHN:
            raise ValueError(f"need {ocp.NH} stage and {ocp.NHN} terminal weights")
        if not all(math.isfinite(w) and w >= 0 for w in stage + terminal):
            raise ValueError("weights must be finite and non-negative")
        if max(stage + terminal) <= 0:
            raise ValueError("at least one weight must be positive")
        object.__setattr__(self, "stage", stage)
        object.__setattr__(self, "terminal", terminal)

    @classmethod
    def from_blocks(
        cls,
        pos: float,
        quat: float,
        lin_vel: float,
        ang_vel: float,
        joint_vel: float,
        pos_terminal: float,
        quat_terminal: float,
    ) -> ModeWeights:
        """Weights from the per-block scalars used in the thesis (eqs. 4.7-4.9)."""
        return cls(
            stage=(pos,) * 3 + (quat,) * 3 + (lin_vel,) * 3 + (ang_vel,) * 3 + (joint_vel,) * 6,
            terminal=(pos_terminal,) * 3 + (quat_terminal,) * 3,
        )


#: Named weight modes. The first three are the thesis values (FACTS section 1);
#: ``fingers`` holds the arm still; ``*_fast`` are tuned presets for this simulator
#: (20 Hz control), compared against the thesis values in ``benchmarks/nmpc_timing``.
MODE_PRESETS: dict[str, ModeWeights] = {
    "position": ModeWeights.from_blocks(5e-4, 5e-1, 5e4, 1e2, 1e-8, 1e-6, 1e-3),
    "orientation": ModeWeights.from_blocks(3e4, 5e-4, 1e2, 5e4, 1e-8, 1e-3, 1e-6),
    "autonomous": ModeWeights.from_blocks(5e-4, 5e-4, 1e-3, 5e-3, 1e-8, 1e-6, 1e-6),
    "fingers": ModeWeights.from_blocks(0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0),
    "autonomous_fast": ModeWeights.from_blocks(1.0, 1.0, 2e-2, 5e-3, 1e-4, 1.0, 1.0),
    "position_fast": ModeWeights.from_blocks(5e-4, 5e2, 5e4, 5e3, 1e-8, 1e-6, 1e-3),
}


@dataclass(frozen=True)
class NMPCConfig:
    """Build-time settings of ``NMPCExpert`` (changing one builds a new solver)."""

    horizon: int = 10
    """Number of shooting intervals N."""
    ts_s: float = 0.1
    """Shooting interval (s); the horizon spans ``horizon * ts_s``."""
    model: str = "jacobian"
    """``"jacobian"`` (thesis, 13 states, eq. 3.8) or ``"kinematic"`` (6 joint states)."""
    control_dt_s: float = 0.05
    """Time between two calls (s), used to shift the warm start; the env's control dt."""
    default_mode: str = "autonomous_fast"
    """Weight mode used until ``set_mode`` is called: the tuned autonomous preset, which
    reaches a grasp in ~3.3 s (the thesis ``autonomous`` weights need more than 15 s
    to get within 1 cm and 3 deg)."""
    joint_velocity_bounds: bool = True
    """Bound the joint velocities inside the QP (hard bounds)."""
    joint_velocity_limit_radps: float | tuple[float, ...] | None = None
    """Optional tighter |theta_dot| limit(s) (rad/s); default: the actuators' ranges."""
    joint_position_bounds: bool = True
    """Soft boxes on the joint angles along the horizon."""
    joint_low_rad: tuple[float, ...] = THESIS_JOINT_LOW_RAD
    """Lower joint boxes (rad), thesis section 4.5.1."""
    joint_high_rad: tuple[float, ...] = THESIS_JOINT_HIGH_RAD
    """Upper joint boxes (rad), thesis section 4.5.1."""
    ee_speed_bound: bool = True
    """Soft bound on the EE linear speed (Euclidean norm)."""
    ee_speed_max_mps: float = 0.4
    """EE linear speed limit (m/s)."""
    ee_angular_speed_bound: bool = True
    """Soft bound on the EE angular speed (Euclidean norm)."""
    ee_angular_speed_max_radps: float = 0.8
    """EE angular speed limit (rad/s)."""
    ground_bound: bool = True
    """Soft lower bound on the EE height."""
    ee_height_min_m: float = 0.05
    """Minimum EE height above the ground plane z = 0 (m)."""
    occlusion_bound: bool = True
    """Soft visual-occlusion constraint (eq. 4.4) for the frames in ``occlusion_frames``."""
    occlusion_radius_m: float = 0.03
    """Cone radius r at the target (m); the thesis code used 0.03."""
    occlusion_frames: tuple[int, ...] = (3, 5)
    """DH frames kept out of the line of sight (3 = elbow, 5 = wrist)."""
    camera_name: str = SCENE_CAMERA
    """Camera whose position (read from the model) is the apex of the line of sight."""
    scene_xml: str | None = None
    """MJCF scene for actuator ranges and the camera; default ``jaco_env`` scene."""
    slack_penalty: float = 1e3
    """L1 penalty per unit slack, relative to the largest weight of the mode."""
    slack_hessian: float = 1e-4
    """Small quadratic slack weight (relative), keeps the QP strictly convex."""
    levenberg_marquardt: float = 1e-5
    """Levenberg-Marquardt term added to the control Hessian (thesis: 1e-5)."""
    joint_accel_limit_radps2: float | None = 4.0
    """Bound on the change of the applied command between calls (rad/s^2, hard, in
    the QP); smooths servo transients that would overshoot the EE speed limits."""
    speed_rows_stages: int | None = 1
    """Put the EE speed rows only on the first stages k < this (None: all N). The
    applied command is checked against the limits anyway (``_speed_filter``). Fewer
    rows make the condensed back end's qpOASES hot starts much cheaper while the arm
    accelerates (the Riccati back end costs the same either way). With rows on every
    stage, 50 reaches in ``JacoReach-v0`` had 11 steps over the speed limit's 2 %
    tolerance (measured 0.409 m/s), none with 1."""
    speed_margin: float = 0.95
    """Factor on the EE speed limits inside the NMPC, so the measured speed (servo
    lag, linearisation) stays under the nominal limits."""
    approach_offset_m: float = 0.12
    """``predict`` approaches a grasp pose along its hand z axis from this far back
    (0 disables), so the hand does not sweep through the object it is reaching."""
    approach_gain: float = 1.5
    """Depth (m) the approach reference advances per metre of lateral alignment error
    removed: the reference slides into the target as the EE reaches the approach line."""
    joystick_modes: tuple[str, str, str] = ("position", "orientation", "fingers")
    """Weight modes ``predict`` uses for joystick modes 1, 2, 3 (``user_command``); the
    thesis weights by default (e.g. ``("position_fast", "orientation", "fingers")``)."""
    teleop_max_lead_m: float = 0.05
    """Pure teleoperation: the integrated reference position stays within this
    distance of the measured EE position (m), so it cannot run away from the arm."""
    teleop_max_lead_rad: float = 0.15
    """Pure teleoperation: the same for the reference orientation (rad)."""
    home_gain_per_s: float = 1.5
    """Proportional gain of the joint-space homing motion on a home request (1/s)."""
    cold_start_iterations: int = 3
    """RTI iterations at the first call or after a reset (1 afterwards)."""
    qp_solver: str = "auto"
    """QP solver of each real-time iteration: ``"riccati"`` (sparse multiple-shooting
    QP: Riccati recursion + warm-started active sets, ``policies._riccati``; cost ~N,
    needs the compiled code; one L1 slack per constraint row), ``"condensed"`` (states
    eliminated, hot-started dense qpOASES; cost ~N^3; one slack per constraint group)
    or ``"auto"`` (``"riccati"`` when compiled, else ``"condensed"``). Both solve the
    same QP whenever no soft constraint is violated."""
    qp_max_iterations: int | None = None
    """Maximum working-set changes of qpOASES per call (nWSR); None: ``max(200, 3 nz)``
    with nz = 6N + 6 QP variables (a cold start at N = 40 needs up to ~200)."""
    deceleration_factor: float = 0.5
    """On solver failure the last command is multiplied by this factor."""
    compile: bool = True
    """Compile the generated C code (False: CasADi virtual machine, slow)."""
    compiler: str = "gcc"
    """C compiler executable."""
    compile_flags: tuple[str, ...] = DEFAULT_FLAGS
    """Compiler flags (must build a shared library)."""
    cache_dir: str | None = None
    """Compile cache directory; default ``$JACO_ENV_CACHE`` or ``~/.cache/jaco_env``."""

    def __post_init__(self):
        if self.model not in ("jacobian", "kinematic"):
            raise ValueError(f"model must be 'jacobian' or 'kinematic', got {self.model!r}")
        if self.horizon < 1 or self.ts_s <= 0 or self.control_dt_s <= 0:
            raise ValueError("horizon, ts_s and control_dt_s must be positive")
        if len(self.joint_low_rad) != 6 or len(self.joint_high_rad) != 6:
            raise ValueError("joint boxes need six entries")
        if len(self.joystick_modes) != 3:
            raise ValueError("joystick_modes needs three mode names (modes 1, 2, 3)")
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {QP_SOLVERS}, got {self.qp_solver!r}")


@dataclass
class NMPCRecord:
    """What one call of ``solve`` did."""

    status: str
    """``ok``, ``slack_active``, ``target_unreachable``, ``solver_failed`` or
    ``homing`` (joystick home request, joint-space motion, no NMPC solve)."""
    success: bool
    """Whether the QP solver succeeded (a command from the NMPC was applied)."""
    command: np.ndarray
    """Applied joint velocities (6,), rad/s."""
    states: np.ndarray
    """Predicted states (N+1, nx) after the iteration."""
    controls: np.ndarray
    """Predicted controls (N, 6), rad/s."""
    rti_iterations: int
    """Real-time iterations done in this call."""
    qp_status: int
    """Return flag of the last QP: qpOASES's (0 = success) or the Riccati solver's
    (0 = converged, 1 = pass limit, feasible iterate applied, 2 = failed)."""
    slack: dict[str, float]
    """L1 slack per constraint group (0 when the constraint holds)."""
    preparation_s: float
    """Linearisation, condensing, shift and warm start (s)."""
    feedback_s: float
    """Initial-value embedding and QP solution (s)."""
    mode: str
    """Weight mode used."""
    pos_error_m: float
    """Distance of the current EE position from the target (m)."""
    ang_error_rad: float
    """Angle between the current EE orientation and the target (rad)."""
    qp_iterations: int | None = field(default=None)
    """QP iterations of the last QP, when available (qpOASES working-set changes or
    Riccati active-set passes)."""
    qp_restarted: bool = False
    """The hot-started QP failed and was solved again from a fresh (cold) qpOASES."""


def _ptrs(*arrays: np.ndarray) -> list[ctypes.c_void_p]:
    """Data pointers of preallocated numpy arrays, bound once into the C calls."""
    return [ctypes.c_void_p(a.ctypes.data) for a in arrays]


_LIBC = ctypes.CDLL(ctypes.util.find_library("c") or None)


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (qpOASES prints a banner on first use)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                _LIBC.fflush(None)
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _finite(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        arr = arr.reshape(shape) if arr.size == math.prod(shape) else arr
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {np.shape(value)}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf: {arr}")
    return arr


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical interpolation from ``q0`` (t = 0) to ``q1`` (t = 1), shortest way."""
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + t * (q1 - q0)
    else:
        ang = math.acos(dot)
        q = (math.sin((1 - t) * ang) * q0 + math.sin(t * ang) * q1) / math.sin(ang)
    return q / np.linalg.norm(q)


class _HoldReference:
    """Goal-free teleoperation target: a latched EE pose advanced by the user twist.

    The pose is latched (set to the measured EE pose) at the first call, when the
    joystick mode changes and when the user starts moving; while the user moves it
    is advanced by integrating the twist reference (base frame) over the control
    period, and kept within ``max_lead_m`` / ``max_lead_rad`` of the measured pose.
    """

    def __init__(self, dt_s: float, max_lead_m: float, max_lead_rad: float):
        self.dt_s, self.max_lead_m, self.max_lead_rad = dt_s, max_lead_m, max_lead_rad
        self.reset()

    def reset(self) -> None:
        self.pose: np.ndarray | None = None
        self.mode = -1
        self.moving = False

    def save(self) -> tuple:
        return (None if self.pose is None else self.pose.copy(), self.mode, self.moving)

    def load(self, saved: tuple) -> None:
        pose, self.mode, self.moving = saved
        self.pose = None if pose is None else pose.copy()

    def __call__(self, ee_pos, ee_quat, twist, mode: int) -> np.ndarray:
        ee_pos = np.asarray(ee_pos, dtype=float)
        ee_quat = np.asarray(ee_quat, dtype=float) / np.linalg.norm(ee_quat)
        moving = twist is not None and bool(np.any(np.abs(twist) > 1e-9))
        if self.pose is None or mode != self.mode or (moving and not self.moving):
            self.pose = np.concatenate([ee_pos, ee_quat])
        self.mode, self.moving = mode, moving
        if moving:
            p, dt = self.pose[0:3], self.dt_s
            p += dt * twist[0:3]
            lead = p - ee_pos
            dist = float(np.linalg.norm(lead))
            if dist > self.max_lead_m:
                p[:] = ee_pos + lead * (self.max_lead_m / dist)
            w = twist[3:6]
            ang = float(np.linalg.norm(w)) * dt
            q = self.pose[3:7]
            if ang > 0:
                axis = w / np.linalg.norm(w)
                dq = np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * axis])
                q[:] = _quat_mul(dq, q)  # base-frame angular velocity
                q /= np.linalg.norm(q)
            err = 2.0 * math.acos(min(abs(float(q @ ee_quat)), 1.0))
            if err > self.max_lead_rad:
                q[:] = _slerp(ee_quat, q, self.max_lead_rad / err)
        return self.pose.copy()


class NMPCExpert:
    """The thesis NMPC as a policy: ``solve`` for joint velocities, ``predict`` for SB3.

    Args:
        config: build settings; ``NMPCConfig()`` by default.

    Attributes:
        config: the settings.
        last_record: ``NMPCRecord`` of the latest call (None before the first).
        build_info: compile-cache information (``compiled``, ``cached``, ``path``,
            ``build_s``, ``construct_s``).
    """

    def __init__(self, config: NMPCConfig | None = None):
        t_start = time.perf_counter()
        cfg = config if config is not None else NMPCConfig()
        self.config = cfg
        model = load_model(cfg.scene_xml or SCENE_XML)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        robot = JacoRobot(model, data)
        cam = data.cam_xpos[model.camera(cfg.camera_name).id].copy()
        self.camera_pos_m = cam
        lo, hi = robot.joint_vel_low.copy(), robot.joint_vel_high.copy()
        if cfg.joint_velocity_limit_radps is not None:
            lim = np.broadcast_to(np.asarray(cfg.joint_velocity_limit_radps, float), (6,))
            lo, hi = np.maximum(lo, -lim), np.minimum(hi, lim)
        #: Bounds every applied command satisfies (rad/s).
        self.joint_vel_low = lo
        self.joint_vel_high = hi
        self.finger_vel_limit = robot.finger_vel_high
        self._joint_limited = np.asarray(robot.joint_limited, bool).copy()
        self._hold = _HoldReference(
            cfg.control_dt_s, cfg.teleop_max_lead_m, cfg.teleop_max_lead_rad
        )
        spec = ocp.OcpSpec(
            model=cfg.model,
            horizon=cfg.horizon,
            ts_s=cfg.ts_s,
            u_low=tuple(lo) if cfg.joint_velocity_bounds else None,
            u_high=tuple(hi) if cfg.joint_velocity_bounds else None,
            joint_low=tuple(cfg.joint_low_rad) if cfg.joint_position_bounds else None,
            joint_high=tuple(cfg.joint_high_rad) if cfg.joint_position_bounds else None,
            ee_speed_max_mps=cfg.speed_margin * cfg.ee_speed_max_mps
            if cfg.ee_speed_bound
            else None,
            ee_angular_speed_max_radps=(
                cfg.speed_margin * cfg.ee_angular_speed_max_radps
                if cfg.ee_angular_speed_bound
                else None
            ),
            ee_height_min_m=cfg.ee_height_min_m if cfg.ground_bound else None,
            occlusion_radius_m=cfg.occlusion_radius_m if cfg.occlusion_bound else None,
            occlusion_frames=tuple(cfg.occlusion_frames),
            camera_pos_m=tuple(float(c) for c in cam),
            slack_penalty=cfg.slack_penalty,
            slack_hessian=cfg.slack_hessian,
            speed_rows_stages=cfg.speed_rows_stages,
        )
        self._spec = spec
        built = ocp.build(spec)
        self._built = built
        self.nx, self.nz, self.nr, self.ns = built["nx"], built["nz"], built["nr"], built["ns"]
        info = {"compiled": False, "cached": False, "path": None, "build_s": 0.0}
        self._lib = None
        fb = built["fb"]
        if cfg.compile:
            tag = f"nmpc_{cfg.model}_N{cfg.horizon}"
            funcs, info = compile_functions(
                _condensing.stage_functions(built),
                tag,
                compiler=cfg.compiler,
                flags=cfg.compile_flags,
                directory=cfg.cache_dir,
                extra_source=_condensing.source(built, spec) + _riccati.source(built, spec),
            )
            if info["compiled"]:
                fb = funcs[-1]  # nmpc_meas; the rest of the feedback is in C
                self._lib = ctypes.CDLL(info["path"])
        if self._lib is not None:
            lib = self._lib
            lib.nmpc_work_size.restype = ctypes.c_long
            lib.nmpc_prep.restype = ctypes.c_int
            lib.nmpc_prep.argtypes = [ctypes.c_void_p] * 15
            lib.nmpc_apply.restype = None
            lib.nmpc_apply.argtypes = [ctypes.c_void_p] * 6
            lib.nmpc_feedback.restype = None
            lib.nmpc_feedback.argtypes = [ctypes.c_void_p] * 11
            prep = lib.nmpc_prep
            info["condensing"] = "c"
            vp = ctypes.c_void_p
            lib.nmpc_sp_work_size.restype = ctypes.c_long
            lib.nmpc_sp_prep.restype = ctypes.c_int
            lib.nmpc_sp_prep.argtypes = [vp] * 7
            lib.nmpc_sp_solve.restype = ctypes.c_int
            lib.nmpc_sp_solve.argtypes = [vp] * 10
            lib.nmpc_sp_apply.restype = None
            lib.nmpc_sp_apply.argtypes = [vp] * 4
            lib.nmpc_sp_invalidate.restype = None
            lib.nmpc_sp_invalidate.argtypes = [vp]
        else:
            prep = built["make_prep"]()  # uncompiled CasADi (MX) condensing
            info["condensing"] = "casadi"
        want = cfg.qp_solver
        if want == "auto":
            want = "riccati" if self._lib is not None else "condensed"
        if want == "riccati" and self._lib is None:
            if cfg.qp_solver == "riccati":
                warnings.warn(
                    "qp_solver='riccati' needs the compiled solver: using 'condensed'",
                    RuntimeWarning,
                    stacklevel=2,
                )
            want = "condensed"
        #: QP solver in use: ``"condensed"`` (qpOASES) or ``"riccati"``.
        self.qp_solver = want
        info["qp_solver"] = want
        self._prep_fn, self._fb_fn = prep, fb
        self._setup_buffers()
        self._modes: dict[str, ModeWeights] = dict(MODE_PRESETS)
        self._mode = ""
        self.set_mode(cfg.default_mode)
        self._shift = self._shift_matrices()
        self.last_record: NMPCRecord | None = None
        self._last_command = np.zeros(6)
        self._batch_memory: dict[int, tuple] = {}
        acc = cfg.joint_accel_limit_radps2
        self._du_max = None if acc is None else acc * cfg.control_dt_s
        self.reset()
        info["construct_s"] = time.perf_counter() - t_start
        self.build_info = info

    # -- setup ---------------------------------------------------------------------
    def _setup_buffers(self) -> None:
        N, nx, nz, nr = self.config.horizon, self.nx, self.nz, self.nr
        nw = 6 * N + nx
        self._nu_total = 6 * N
        self._X = np.zeros((N + 1, nx))
        self._U = np.zeros((N, 6))
        self._X_tmp = np.zeros((N + 1, nx))
        self._U_tmp = np.zeros((N, 6))
        self._weight_cache: dict[ModeWeights, np.ndarray] = {}
        self._P = np.zeros(ocp.NP)
        self._H = np.zeros(nz * nz)
        self._g0 = np.zeros(nz)
        self._Ge = np.zeros((nx, nz))
        self._A = np.zeros((nz, nr))
        self._lbA0 = np.zeros(nr)
        self._ubA0 = np.zeros(nr)
        self._Ae = np.zeros((nx, nr))
        self._lbz = np.zeros(nz)
        self._ubz = np.zeros(nz)
        self._Gam = np.zeros((nw, (N + 1) * nx))
        self._d = np.zeros((N + 1, nx))
        self._qpos = np.zeros(6)
        self._g = np.zeros(nz)
        self._lbA = np.zeros(nr)
        self._ubA = np.zeros(nr)
        self._e0 = np.zeros(nx)
        self._xmeas = np.zeros(nx)
        self._pee = np.zeros(3)
        self._qee = np.zeros(4)
        self._Jt = np.zeros((6, 6))  # Jacobian at the measured joints, transposed
        self._dz = np.zeros(nz)
        self._w = np.zeros(nw)
        self._zeros_z = np.zeros(nz)
        # CasADi's qpOASES interface cannot hot-start a QP without constraint rows (it
        # re-initialises at every call, ~5x slower): keep one inactive dummy row then.
        nr_qp = max(nr, 1)
        if nr:
            qp_a, qp_lba, qp_uba = self._A, self._lbA, self._ubA
        else:
            qp_a, qp_lba, qp_uba = np.zeros((nz, 1)), np.full(1, -1e20), np.full(1, 1e20)
        self._zeros_r = np.zeros(nr_qp)
        self._qp_dummy = [np.zeros(1), np.zeros(nr_qp), np.zeros(nz)]

        def bind(fn, args, res):
            buf, ev = fn.buffer()
            for i, a in enumerate(args):
                buf.set_arg(i, memoryview(a.reshape(-1)))
            for i, r in enumerate(res):
                buf.set_res(i, memoryview(r.reshape(-1)))
            return buf, ev

        prep_out = [
            self._H,
            self._g0,
            self._Ge,
            self._A,
            self._lbA0,
            self._ubA0,
            self._Ae,
            self._lbz,
            self._ubz,
            self._Gam,
            self._d,
        ]
        if self._lib is not None:  # hand-written C condensing, called through ctypes
            self._work = np.zeros(int(self._lib.nmpc_work_size()))

            self._prep_buf = None
            self._prep_eval = functools.partial(
                self._prep_fn, *_ptrs(self._X, self._U, self._P, *prep_out, self._work)
            )
            self._apply_c = functools.partial(
                self._lib.nmpc_apply,
                *_ptrs(self._dz, self._e0, self._Gam, self._d, self._X, self._U),
            )
            self._meas_buf, meas_eval = bind(
                self._fb_fn, [self._qpos], [self._xmeas, self._pee, self._qee, self._Jt]
            )
            self._meas_eval = meas_eval  # measured state only (the Riccati feedback)
            fb_c = functools.partial(
                self._lib.nmpc_feedback,
                *_ptrs(
                    self._xmeas,
                    self._X,
                    self._g0,
                    self._Ge,
                    self._lbA0,
                    self._ubA0,
                    self._Ae,
                    self._g,
                    self._lbA,
                    self._ubA,
                    self._e0,
                ),
            )

            def fb_eval() -> None:
                meas_eval()
                fb_c()

            self._fb_buf, self._fb_eval = None, fb_eval
        else:
            self._apply_c = None
            self._prep_buf, self._prep_eval = bind(
                self._prep_fn, [self._X, self._U, self._P], prep_out
            )
        if self._lib is None:
            self._fb_buf, self._fb_eval = bind(
                self._fb_fn,
                [self._qpos, self._X[0], self._g0, self._Ge, self._lbA0, self._ubA0, self._Ae],
                [
                    self._g,
                    self._lbA,
                    self._ubA,
                    self._e0,
                    self._xmeas,
                    self._pee,
                    self._qee,
                    self._Jt,
                ],
            )
        self._sparse = self.qp_solver == "riccati"
        if self._sparse:
            self._setup_sparse()
            return
        self._qp_opts = {
            "printLevel": "none",
            "error_on_fail": False,
            "sparse": False,
            "nWSR": (
                max(200, 3 * nz)
                if self.config.qp_max_iterations is None
                else self.config.qp_max_iterations
            ),
            "enableRegularisation": True,
            # Full linear-independence tests: without them the hot starts of this QP
            # (many simple bounds and slack-coupled rows active together) end in
            # "abnormal termination due to TQ factorisation" about once per 50 calls.
            "enableFullLITests": True,
            "hessian_type": "posdef",  # LM and slack terms make H positive definite
        }
        self._qp_sparsity = {"h": ca.Sparsity.dense(nz, nz), "a": ca.Sparsity.dense(nr_qp, nz)}
        self._qp_args = [
            self._H,
            self._g,
            qp_a,
            qp_lba,
            qp_uba,
            self._lbz,
            self._ubz,
            self._zeros_z,
            self._zeros_z,
            self._zeros_r,
        ]
        self._bind = bind
        self._qp_buf = None
        self._qp_restarts = 0
        self._qp_restarted = False
        self._new_qp_memory()

    def _setup_sparse(self) -> None:
        """Bind the sparse Riccati solver (``policies._riccati``) on the same buffers."""
        N, nx, lib = self.config.horizon, self.nx, self._lib
        self._sp_work = np.zeros(int(lib.nmpc_sp_work_size()))
        self._sp_state = np.zeros(6 * N + self.nr, dtype=np.int32)
        self._sp_y = np.zeros(max(self.nr, 1))  # row multiplier estimates
        self._sp_info = np.zeros(3, dtype=np.int32)
        self._dX = np.zeros((N + 1) * nx)

        self._prep_eval = functools.partial(
            lib.nmpc_sp_prep,
            *_ptrs(self._X, self._U, self._P, self._lbz, self._ubz, self._sp_state, self._sp_work),
        )
        sp_solve = functools.partial(
            lib.nmpc_sp_solve,
            *_ptrs(
                self._xmeas,
                self._X,
                self._lbz,
                self._ubz,
                self._sp_state,
                self._sp_y,
                self._dz,
                self._dX,
                self._sp_work,
                self._sp_info,
            ),
        )
        self._fb_eval = self._meas_eval  # the QP itself is solved in _solve_qp
        self._sp_solve = sp_solve
        self._apply_c = functools.partial(
            lib.nmpc_sp_apply, *_ptrs(self._dz, self._dX, self._X, self._U)
        )
        self._qp_restarts = 0
        self._qp_restarted = False
        self._qp_flag = 0
        self._new_qp_memory()

    def _new_qp_memory(self) -> None:
        """Replace the QP solver by a fresh qpOASES instance (next solve: cold init).

        qpOASES hot-starts from its own memory; once a hot start fails, that memory
        holds an unsolved QP and every later hot start fails too ("previous QP is not
        solved"). CasADi recycles released memory objects, so a new buffer on the same
        function could get the broken one back: a new ``conic`` is built (~0.6 ms).
        """
        if self._sparse:  # forget the active set (every bound and row inactive)
            self._sp_state[:] = 0
            self._sp_y[:] = 0.0
            self._lib.nmpc_sp_invalidate(self._sp_work.ctypes.data)
            self._qp_first = True
            return
        self._qp_buf = self._qp_eval = None
        with _quiet_stdout():
            self._qp = ca.conic("nmpc_qp", "qpoases", self._qp_sparsity, self._qp_opts)
            self._qp_buf, self._qp_eval = self._bind(
                self._qp, self._qp_args, [self._dz, *self._qp_dummy]
            )
        self._qp_first = True

    def _shift_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear-interpolation matrices that advance X and U by ``control_dt_s``."""
        N = self.config.horizon
        m = self.config.control_dt_s / self.config.ts_s

        def mat(n):
            s = np.zeros((n, n))
            for k in range(n):
                t = min(k + m, n - 1)
                j = math.floor(t)
                a = t - j
                s[k, j] += 1 - a
                if a > 0:
                    s[k, j + 1] += a
            return s

        return mat(N + 1), mat(N)

    # -- modes ---------------------------------------------------------------------
    @property
    def mode(self) -> str:
        """Name of the current weight mode."""
        return self._mode

    @property
    def modes(self) -> dict[str, ModeWeights]:
        """All known weight modes (a copy)."""
        return dict(self._modes)

    def register_mode(self, name: str, weights: ModeWeights) -> None:
        """Add (or replace) a named weight mode; takes effect without rebuilding."""
        if not isinstance(weights, ModeWeights):
            raise TypeError("weights must be a ModeWeights")
        self._modes[name] = weights

    def set_mode(self, name: str) -> None:
        """Switch the weights to the mode ``name`` (parameters only)."""
        if name not in self._modes:
            raise KeyError(f"unknown mode {name!r}; known: {sorted(self._modes)}")
        self._mode = name

    def reset(self) -> None:
        """Forget the warm start: the next call starts cold, with a fresh QP solver."""
        self._cold = True
        self._last_command[:] = 0.0
        self._hold.reset()
        if not self._qp_first:
            self._new_qp_memory()

    def forget_warm_start(self, joint_velocities=None) -> None:
        """Soft reset: the next call starts cold from the measured state, with no memory
        of earlier calls (RTI guess, teleoperation hold pose), but keeps the QP solver,
        which warm-starts from its previous active set (the QP is strictly convex, so
        the solution is the same as after ``reset``, only cheaper).

        Args:
            joint_velocities: the measured joint velocities (6,), rad/s, taken as the
                last command that the joint-acceleration limit refers to; zero if None
                (as after ``reset``).
        """
        self._cold = True
        if joint_velocities is None:
            self._last_command[:] = 0.0
        else:
            self._last_command[:] = _finite("joint_velocities", joint_velocities, (6,))
        self._hold.reset()

    # -- solving -------------------------------------------------------------------
    def _scaled_weights(self, weights: ModeWeights) -> np.ndarray:
        """Stage + terminal weights and LM term divided by the largest weight.

        Scaling the whole cost leaves the minimiser unchanged and keeps the QP well
        conditioned, so one slack penalty suits every mode.
        """
        cached = self._weight_cache.get(weights)
        if cached is None:
            w = np.array(weights.stage + weights.terminal + (self.config.levenberg_marquardt,))
            cached = w / max(max(weights.stage), max(weights.terminal))
            self._weight_cache[weights] = cached
        return cached

    def _set_parameters(self, target_pose, twist_ref, weights: ModeWeights) -> None:
        tgt = _finite("target_pose", target_pose, (7,))
        p = self._P
        p[0:7] = tgt
        nq = math.sqrt(p[3] * p[3] + p[4] * p[4] + p[5] * p[5] + p[6] * p[6])
        if nq < 1e-9:
            raise ValueError("target_pose quaternion has zero norm")
        p[3:7] /= nq
        if twist_ref is None:
            p[7:13] = 0.0
        else:
            p[7:13] = _finite("twist_ref", twist_ref, (6,))
        p[13:] = self._scaled_weights(weights)

    def _apply_step(self) -> None:
        """Move the guess by the QP step: X += Gam [dU; e0] + d, U += dU."""
        if self._apply_c is not None:
            self._apply_c()
            return
        n = self._nu_total
        self._w[:n] = self._dz[:n]
        self._w[n:] = self._e0
        self._X += (self._w @ self._Gam).reshape(self._X.shape)
        self._X += self._d
        self._U += self._dz[:n].reshape(self._U.shape)

    def _shift_guess(self) -> None:
        sx, su = self._shift
        np.matmul(sx, self._X, out=self._X_tmp)
        self._X[:] = self._X_tmp
        np.matmul(su, self._U, out=self._U_tmp)
        self._U[:] = self._U_tmp

    def _solve_qp(self) -> bool:
        if self._sparse:
            self._qp_first = False
            self._qp_flag = int(self._sp_solve())
            if self._qp_flag == 1:
                # pass limit: a stale active set (e.g. rows left violated by earlier
                # QPs) can keep every later QP from settling; start this one again
                # from an empty set. If that also stops at the limit, its last iterate
                # (bound-feasible, cost decreased) is applied.
                self._new_qp_memory()
                self._qp_first = False
                self._qp_restarts += 1
                self._qp_restarted = True
                self._qp_flag = int(self._sp_solve())
            return self._qp_flag in (0, 1) and bool(np.isfinite(self._dz).all())
        if self._qp_first:
            with _quiet_stdout():
                self._qp_eval()
            self._qp_first = False
        else:
            self._qp_eval()
        self._qp_flag = self._qp_buf.ret()
        return self._qp_flag == 0 and bool(np.isfinite(self._dz).all())

    def _feedback(self) -> bool:
        """Embed the measurement and solve the QP; on a failed hot start, retry once
        from a fresh (cold) qpOASES instance, so a failure never persists."""
        self._fb_eval()
        self._qp_restarted = False
        was_cold = self._qp_first
        if self._solve_qp():
            return True
        self._new_qp_memory()  # never hot-start from a failed QP
        if was_cold:
            return False
        self._qp_restarts += 1
        self._qp_restarted = True
        if self._solve_qp():
            return True
        self._new_qp_memory()
        return False

    def _speed_filter(self, u: np.ndarray) -> None:
        """Scale ``u`` down (in place, direction kept) so that the EE speeds it gives
        at the measured joints respect the limits exactly; the QP's RTI linearisation
        of the norms alone can overshoot them by a few cm/s."""
        sp = self._spec
        if sp.ee_speed_max_mps is None and sp.ee_angular_speed_max_radps is None:
            return
        tw = u @ self._Jt
        scale = 1.0
        if sp.ee_speed_max_mps is not None:
            v = math.sqrt(float(tw[0:3] @ tw[0:3]))
            if v > sp.ee_speed_max_mps:
                scale = sp.ee_speed_max_mps / v
        if sp.ee_angular_speed_max_radps is not None:
            w = math.sqrt(float(tw[3:6] @ tw[3:6]))
            if w * scale > sp.ee_angular_speed_max_radps:
                scale = sp.ee_angular_speed_max_radps / w
        if scale < 1.0:
            u *= scale

    def _limit_rate(self) -> None:
        """Intersect the bounds of the first control with last command +- a_max dt."""
        du = self._du_max
        rel = self._last_command - self._U[0]
        lo, hi = self._lbz[0:6], self._ubz[0:6]
        np.maximum(lo, np.minimum(rel - du, hi), out=lo)
        np.minimum(hi, np.maximum(rel + du, lo), out=hi)

    def prepare(self) -> None:
        """Preparation phase alone: shift the warm start and linearise/condense.

        ``solve`` calls it; it is public for timing studies (requires a previous
        ``solve`` for the parameters and the warm start).
        """
        self._shift_guess()
        self._prep_eval()

    def solve(
        self,
        qpos,
        target_pose,
        twist_ref=None,
        mode: str | None = None,
        weights: ModeWeights | None = None,
    ) -> np.ndarray:
        """One RTI step: joint velocities (6,) in rad/s for the measured joints.

        Args:
            qpos: measured joint angles (6,), rad.
            target_pose: target EE pose (7,) = position (m) + quaternion (w, x, y, z).
            twist_ref: reference EE twist (6,) = [linear m/s; angular rad/s] (user
                input); zero if None.
            mode: weight mode for this call only (default: the current mode).
            weights: explicit weights for this call only (overrides ``mode``).

        Returns:
            Joint velocity command (6,), always within ``joint_vel_low/high``.

        Raises:
            ValueError: NaN/inf or badly shaped inputs.
            KeyError: unknown mode.
        """
        t0 = time.perf_counter()
        qpos = _finite("qpos", qpos, (6,))
        if weights is None:
            mode_name = self._mode if mode is None else mode
            try:
                weights = self._modes[mode_name]
            except KeyError:
                raise KeyError(f"unknown mode {mode_name!r}") from None
        else:
            mode_name = "custom"
        self._set_parameters(target_pose, twist_ref, weights)
        self._qpos[:] = qpos
        t_prep = t_fb = 0.0
        if self._cold:
            self._fb_eval()  # x_meas from qpos
            self._X[:] = self._xmeas
            self._U[:] = 0.0
            iterations = max(1, self.config.cold_start_iterations)
        else:
            iterations = 1
            self._shift_guess()
        ok = True
        for it in range(iterations):
            if it > 0:
                t0 = time.perf_counter()
            self._prep_eval()
            if self._du_max is not None:
                self._limit_rate()
            t1 = time.perf_counter()
            ok = self._feedback()
            t2 = time.perf_counter()
            t_prep += t1 - t0
            t_fb += t2 - t1
            if not ok:
                break
            self._apply_step()
        if ok:
            u = self._U[0].copy()
            np.clip(u, self.joint_vel_low, self.joint_vel_high, out=u)
            self._speed_filter(u)
            self._cold = False
        else:
            u = np.clip(
                self.config.deceleration_factor * self._last_command,
                self.joint_vel_low,
                self.joint_vel_high,
            )
            self._cold = True
            self._dz[:] = 0.0
        self._last_command[:] = u
        self.last_record = self._make_record(ok, u, mode_name, iterations, t_prep, t_fb)
        return u

    def _make_record(self, ok, u, mode_name, iterations, t_prep, t_fb) -> NMPCRecord:
        slack = self._dz[self._nu_total :].tolist()
        pee, p = self._pee, self._P
        pos_err = math.dist(pee.tolist(), p[0:3].tolist())
        dot = abs(float(self._qee @ p[3:7]))
        ang_err = 2.0 * math.acos(min(dot, 1.0))
        if not ok:
            status = "solver_failed"
        elif self._unreachable():
            status = "target_unreachable"
        elif max(slack, default=0.0) > 1e-6:
            status = "slack_active"
        else:
            status = "ok"
        return NMPCRecord(
            status=status,
            success=ok,
            command=u.copy(),
            states=self._X.copy(),
            controls=self._U.copy(),
            rti_iterations=iterations,
            qp_status=int(self._qp_flag),
            slack=dict(zip(ocp.SLACK_GROUPS, slack, strict=True)),
            preparation_s=t_prep,
            feedback_s=t_fb,
            mode=mode_name,
            pos_error_m=pos_err,
            ang_error_rad=ang_err,
            qp_restarted=self._qp_restarted,
        )

    def _unreachable(self) -> bool:
        x, y, z = self._P[0:3].tolist()
        low = self._spec.ee_height_min_m
        if low is not None and z < low - 1e-3:
            return True
        return math.dist((x, y, z), _SHOULDER_M) > REACH_M

    def qp_iterations(self) -> int | None:
        """Iterations of the latest QP: qpOASES working-set changes (reads solver
        statistics; not free) or the Riccati solver's active-set passes."""
        if self._sparse:
            return int(self._sp_info[0])
        try:
            return int(self._qp_buf.stats().get("iter_count"))
        except Exception:  # statistics are optional
            return None

    # -- SB3 protocol ----------------------------------------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Stable-Baselines3 protocol on the ``jaco_env`` dict observations.

        Reads the joint angles and EE pose from ``observation["observation"]``
        (``STATE_LAYOUT``) and, when present:

        - ``desired_goal`` (7,): the target pose, approached along the hand axis
          (``approach_reference``), as in ``JacoReach-v0``;
        - ``user_command`` (16,, ``jaco_env.users.joystick.COMMAND_LAYOUT``, as in
          ``JacoTeleop-v0`` / ``JacoSharedAutonomy-v0``): the twist is ``twist_ref``,
          the finger velocity passes through, the joystick mode selects the weight
          mode (``config.joystick_modes``: 1 position, 2 orientation, 3 fingers) and a
          home request drives the joints home (joint space, ``home_gain_per_s``).
          Without ``desired_goal`` (pure teleoperation) the target is a pose latched
          when the user starts moving or changes mode, advanced by integrating the
          twist reference (so position mode holds the orientation and orientation
          mode holds the position, as in the thesis);
        - ``twist_ref`` (6,) / ``finger_vel_ref`` (1,): optional overrides of the twist
          and finger velocity.

        Without ``user_command`` the current mode (``set_mode``) is used. Batches
        (leading dimension) are solved one by one, each with its own warm start.

        Returns:
            ``(action, state)``: action (7,) or (B, 7) float32 = 6 joint velocities +
            finger velocity; ``state`` is passed through.
        """
        if not isinstance(observation, dict):
            raise TypeError("NMPCExpert.predict needs a dict observation")
        robot = np.asarray(observation["observation"], dtype=float)
        keys = ("desired_goal", "user_command", "twist_ref", "finger_vel_ref")
        extra = {k: observation.get(k) for k in keys}
        if extra["desired_goal"] is None and extra["user_command"] is None:
            raise KeyError("observation needs 'desired_goal' or 'user_command'")
        if robot.ndim == 1:
            if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
                self.reset()
            return self._predict_one(robot, **extra), state
        batch = robot.shape[0]
        starts = (
            np.zeros(batch, bool)
            if episode_start is None
            else np.asarray(episode_start, bool).reshape(batch)
        )
        out = np.zeros((batch, 7), dtype=np.float32)
        for i in range(batch):
            self._load_memory(i, reset=bool(starts[i]))
            row = {k: None if v is None else np.asarray(v)[i] for k, v in extra.items()}
            out[i] = self._predict_one(robot[i], **row)
            self._batch_memory[i] = self._save_memory()
        return out, state

    def _predict_one(self, robot, desired_goal, user_command, twist_ref, finger_vel_ref):
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pos, ee_quat = robot[STATE_LAYOUT["ee_pos"]], robot[STATE_LAYOUT["ee_quat"]]
        twist = finger = mode = None
        joystick_mode = 0
        if user_command is not None:
            cmd = _finite("user_command", user_command, (COMMAND_DIM,))
            twist = cmd[COMMAND_LAYOUT["twist"]]
            finger = cmd[COMMAND_LAYOUT["finger_vel"]]
            onehot = cmd[COMMAND_LAYOUT["mode_one_hot"]]
            if onehot.max() > 0.5:
                joystick_mode = int(np.argmax(onehot)) + 1
                mode = self.config.joystick_modes[joystick_mode - 1]
            if cmd[COMMAND_LAYOUT["home_request"]][0] > 0.5:
                return self._action(self._home_command(qpos), 0.0)
        if twist_ref is not None:
            twist = twist_ref
        if finger_vel_ref is not None:
            finger = finger_vel_ref
        if desired_goal is not None:
            target = self.approach_reference(ee_pos, desired_goal)
        else:
            tw = None if twist is None else _finite("twist", twist, (6,))
            target = self._hold(ee_pos, ee_quat, tw, joystick_mode)
        return self._action(self.solve(qpos, target, twist, mode=mode), finger)

    def _home_command(self, qpos) -> np.ndarray:
        """Joint-space homing on a joystick home request (the NMPC restarts cold after)."""
        err = home_error(_finite("qpos", qpos, (6,)), self._joint_limited)
        u = self.config.home_gain_per_s * err
        hi = np.where(u >= 0, self.joint_vel_high, -self.joint_vel_low)
        scale = float(np.max(np.abs(u) / hi))
        if scale > 1.0:
            u /= scale
        u = np.clip(u, self.joint_vel_low, self.joint_vel_high)
        self.reset()
        self._last_command[:] = u
        self.last_record = NMPCRecord(
            status="homing",
            success=True,
            command=u.copy(),
            states=self._X.copy(),
            controls=self._U.copy(),
            rti_iterations=0,
            qp_status=0,
            slack=dict.fromkeys(ocp.SLACK_GROUPS, 0.0),
            preparation_s=0.0,
            feedback_s=0.0,
            mode="home",
            pos_error_m=math.nan,
            ang_error_rad=math.nan,
        )
        return u

    def approach_reference(self, ee_pos_m, target_pose) -> np.ndarray:
        """Grasp-approach reference pose (7,): the target moved back along its hand z
        axis by up to ``approach_offset_m``, less as the EE nears the approach line.

        Stateless: ``depth = min(offset, gain * lateral distance from the line)``.
        """
        tgt = np.asarray(target_pose, dtype=float)
        off = self.config.approach_offset_m
        if off <= 0:
            return tgt
        w, x, y, z = tgt[3:7] / np.linalg.norm(tgt[3:7])
        axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        rel = np.asarray(ee_pos_m, dtype=float) - tgt[0:3]
        lateral = rel - (rel @ axis) * axis
        depth = min(off, self.config.approach_gain * float(np.linalg.norm(lateral)))
        ref = tgt.copy()
        ref[0:3] -= depth * axis
        return ref

    def _action(self, u: np.ndarray, finger) -> np.ndarray:
        f = 0.0 if finger is None else float(np.asarray(finger).reshape(-1)[0])
        f = min(max(f, -self.finger_vel_limit), self.finger_vel_limit)
        return np.append(u, f).astype(np.float32)

    def _save_memory(self) -> tuple:
        # the QP step and what applies it: dX (Riccati) or Gam, d, e0 (condensed)
        step = (
            (self._sp_state.copy(), self._sp_y.copy(), self._dX.copy())
            if self._sparse
            else (self._e0.copy(), self._Gam.copy(), self._d.copy())
        )
        return (
            self._X.copy(),
            self._U.copy(),
            self._dz.copy(),
            self._cold,
            self._last_command.copy(),
            self._hold.save(),
            step,
        )

    def _load_memory(self, index: int, reset: bool) -> None:
        mem = None if reset else self._batch_memory.get(index)
        if mem is None:
            self.reset()
            return
        x, u, dz, cold, last, hold, step = mem
        if self._sparse:
            self._sp_state[:], self._sp_y[:], self._dX[:] = step
        else:
            self._e0[:], self._Gam[:], self._d[:] = step
        self._X[:], self._U[:], self._dz[:] = x, u, dz
        self._cold = cold
        self._last_command[:] = last
        self._hold.load(hold)


def config_fields() -> list[str]:
    """Names of the ``NMPCConfig`` fields (for benchmarks and docs)."""
    return [f.name for f in fields(NMPCConfig)]
