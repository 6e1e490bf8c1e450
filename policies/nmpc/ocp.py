"""The optimal control problem of the NMPC, as CasADi functions built once.

The real-time iteration (RTI) linearises the multiple-shooting problem

    min  sum_k ||h(x_k, u_k) - y_ref||^2_W + ||h_N(x_N) - y_N||^2_{W_N}
    s.t. x_0 = x_measured, x_{k+1} = RK4(x_k, u_k), constraints (softened, L1)

at the current guess ``(X, U)``. ``build`` returns the per-stage functions the QP back
ends evaluate: ``nmpc_stage`` (dynamics + sensitivities, Gauss-Newton blocks,
constraint rows + Jacobians), ``nmpc_term`` (terminal blocks) and ``nmpc_meas``
(measured state, EE pose and Jacobian from the joints), with the row layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from jaco_env import kinematics as kin
from policies.nmpc.arm_points import (
    ARM_POINTS,
    DEFAULT_ARM_POINTS,
    WHOLE_ARM_POINTS,
    arm_point,
)

NU = 6
#: Stage residual h (thesis eq. 3.11): [p_ee 3, dq 3, v_ee 3, w_ee 3, theta_dot 6]; the
#: last block is ``theta_dot - u_ref``, with ``u_ref`` zero for the expert (the thesis's
#: residual) and the proposed action for the safety filter (``policies.safety``).
NH = 18
#: Terminal residual hN (eq. 3.12): [p_ee 3, dq 3].
NHN = 6
#: Parameter vector layout: the tracking reference (pose, twist), the weights, the
#: Levenberg-Marquardt term, the two points of the line of sight (eq. 4.4): the
#: object it must reach (``p_obj``, the thesis code's ``OnlineData prx, pry, prz``)
#: and its apex, the camera (``camera``), both in the base frame (m), the joint
#: velocity reference ``u_ref`` (rad/s), the obstacle capsules and ``fingers_open`` (1:
#: the hand is open and its finger points count, 0: they do not).
P_LAYOUT = {
    "p_ref": slice(0, 3),
    "q_ref": slice(3, 7),
    "v_ref": slice(7, 10),
    "w_ref": slice(10, 13),
    "w_stage": slice(13, 31),
    "w_term": slice(31, 37),
    "lm": slice(37, 38),
    "p_obj": slice(38, 41),
    "camera": slice(41, 44),
    "u_ref": slice(44, 50),
    "obstacles": slice(50, 80),
    "fingers_open": slice(80, 81),
}
NP = 81
#: Obstacles: up to ``MAX_OBSTACLES`` vertical capsules (upright objects on the table),
#: each ``OBSTACLE_WIDTH`` parameters in ``P_LAYOUT["obstacles"]``: axis x, y (m), axis
#: z from ``z_low`` to ``z_high`` (m), radius (m, with its safety margin), and
#: ``hand`` (1: every arm point is kept out; 0: only the wrist and forearm points, so
#: the fingers may close around it: the goal object). An unused slot sits at
#: ``INACTIVE_OBSTACLE``, far from the arm.
MAX_OBSTACLES = 5
OBSTACLE_WIDTH = 6
INACTIVE_OBSTACLE = (1e3, 1e3, -1e3, -1e3, 0.0, 0.0)


#: State layout of the ``"jacobian"`` model (the ``"kinematic"`` one has ``theta`` only).
X_LAYOUT = {"theta": slice(0, 6), "p_ee": slice(6, 9), "q_ee": slice(9, 13)}
#: Slack groups: each is one L1 slack shared by its rows over the horizon.
SLACK_GROUPS = (
    "ee_speed",
    "ee_angular_speed",
    "ground",
    "occlusion",
    "joint_low",
    "joint_high",
    "obstacle",
)
_NORM_EPS = 1e-3


@dataclass(frozen=True)
class OcpSpec:
    """What the formulation needs, resolved from the user config and the MuJoCo model."""

    model: str
    horizon: int
    ts_s: float
    u_low: tuple[float, ...] | None
    u_high: tuple[float, ...] | None
    joint_low: tuple[float, ...] | None
    joint_high: tuple[float, ...] | None
    ee_speed_max_mps: float | None
    ee_angular_speed_max_radps: float | None
    ee_height_min_m: float | None
    occlusion_radius_m: float | None
    occlusion_frames: tuple[int, ...]
    slack_penalty: float
    slack_hessian: float
    speed_rows_stages: int | None = None
    """EE speed rows only on stages k < this (None: every stage)."""
    obstacles: int = 0
    """Obstacle slots with distance rows (0: no obstacle rows; at most MAX_OBSTACLES)."""
    arm_points: tuple[str, ...] = DEFAULT_ARM_POINTS
    """Arm points (``ARM_POINTS`` names) kept out of the obstacles."""
    whole_arm_slots: int = 0
    """The last this many obstacle slots (a person's) also keep the
    ``WHOLE_ARM_POINTS`` among ``arm_points`` out; the other slots do not (over the
    table the first wrist joint's point blocked grasps beside another object)."""

    @property
    def nx(self) -> int:
        return 13 if self.model == "jacobian" else 6


@dataclass(frozen=True)
class Ocp:
    """The built problem: stage functions, dimensions and the constraint-row layout.

    Rows run stage after stage: stage 0 has the ``n_first`` rows that depend on u,
    stages ``0 < k < N`` the ``n_path`` path rows (without the leading ``n_first``
    speed rows from stage ``k_speed`` on), stage N the ``n_term`` terminal rows.
    """

    spec: OcpSpec
    stage_fn: ca.Function
    """``nmpc_stage(x, u, p)``: A, B, x_next, Q, S, R, q, r, Cx, Cu, c (dense)."""
    term_fn: ca.Function
    """``nmpc_term(x, p)``: Q_N, q_N, Cx_N, c_N."""
    meas_fn: ca.Function
    """``nmpc_meas(qpos)``: x_meas, p_ee, q_ee, J (6 x 6)."""
    nx: int
    nz: int
    """QP variables: 6N control increments + one slack per group."""
    nr: int
    """Constraint rows over the horizon."""
    ns: int
    n_first: int
    k_speed: int
    n_path: int
    n_term: int
    lm_index: int
    slack_entries: tuple[tuple[int, int, float], ...]
    """(row, slack group, sign) of every slack column entry."""
    cx_cols: tuple[int, ...]
    """Structurally nonzero columns of the constraint Jacobians (states)."""
    a_range: tuple[tuple[int, int], ...]
    """First and last structurally nonzero row of each column of A."""
    row_lo: tuple[float, ...]
    row_hi: tuple[float, ...]

    @property
    def functions(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        """The functions compiled with the C back ends (stage, terminal, measurement)."""
        return self.stage_fn, self.term_fn, self.meas_fn


def write_parameters(
    p: np.ndarray, target_pose: np.ndarray, twist_ref, weights, occlusion_target=None
) -> None:
    """Fill the parameter vector ``p`` (NP,) in place, laid out as ``P_LAYOUT``, all
    but ``camera`` (set once, ``NMPCExpert.set_camera_position``).

    Args:
        p: the parameter vector.
        target_pose: target position (m) and quaternion (7,); the quaternion is
            normalised here.
        twist_ref: reference twist (6,) [m/s; rad/s], or None for zero.
        weights: stage (NH), terminal (NHN) and Levenberg-Marquardt (1) weights.
        occlusion_target: the object the camera must see (3,), m; None: the target
            position (the line of sight to the tracked pose).

    Raises:
        ValueError: the target quaternion has zero norm.
    """
    p[P_LAYOUT["p_ref"]] = target_pose[0:3]
    p[P_LAYOUT["p_obj"]] = target_pose[0:3] if occlusion_target is None else occlusion_target
    q = p[P_LAYOUT["q_ref"]]
    q[:] = target_pose[3:7]
    nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if nq < 1e-9:
        raise ValueError("target_pose quaternion has zero norm")
    q /= nq
    if twist_ref is None:
        p[P_LAYOUT["v_ref"]] = 0.0
        p[P_LAYOUT["w_ref"]] = 0.0
    else:
        p[P_LAYOUT["v_ref"]] = twist_ref[0:3]
        p[P_LAYOUT["w_ref"]] = twist_ref[3:6]
    p[P_LAYOUT["w_stage"]] = weights[:NH]
    p[P_LAYOUT["w_term"]] = weights[NH : NH + NHN]
    p[P_LAYOUT["lm"]] = weights[NH + NHN :]


def fk_quaternion(theta):
    """Tool orientation (w, x, y, z) as a product of the DH elementary rotations.

    Smooth in ``theta`` (no matrix-to-quaternion branches); equals the MuJoCo ``ee``
    site quaternion up to sign. ``theta`` is a CasADi SX/MX (6,).
    """
    q = [1.0, 0.0, 0.0, 0.0]
    for i in range(6):
        qi = kin.DH_SIGN[i] * theta[i] + kin.DH_OFFSET[i]
        rz = [ca.cos(qi / 2), 0.0, 0.0, ca.sin(qi / 2)]
        a = kin.DH_ALPHA[i]
        rx = [math.cos(a / 2), math.sin(a / 2), 0.0, 0.0]
        q = kin.quat_mul(kin.quat_mul(q, rz), rx)
    return q


def ee_pose_function() -> ca.Function:
    """``pose(theta) -> (p_ee (3,), q_ee (4,))`` from the DH forward kinematics."""
    th = ca.SX.sym("theta", 6)
    p, _ = kin.forward_kinematics(th)
    return ca.Function("ee_pose", [th], [p, fk_quaternion(th)], ["theta"], ["p", "q"])


def measurement(model: str):
    """Symbolic measurement: ``(qpos, x_meas, p_ee, q_ee)`` for joint angles ``qpos``."""
    qpos = ca.SX.sym("qpos", 6)
    p0, q0 = ee_pose_function()(qpos)
    x_meas = ca.vertcat(qpos, p0, q0) if model == "jacobian" else qpos
    return qpos, x_meas, p0, q0


class _Model:
    """Continuous model, its RK4 discretisation and the EE quantities of a state."""

    def __init__(self, spec: OcpSpec):
        self.spec = spec
        nx = spec.nx
        self.x = ca.SX.sym("x", nx)
        self.u = ca.SX.sym("u", NU)
        th = self.x[X_LAYOUT["theta"]]
        self.jac = kin.jacobian(th)
        if spec.model == "jacobian":
            self.p_ee = self.x[X_LAYOUT["p_ee"]]
            self.q_ee = self.x[X_LAYOUT["q_ee"]]
        else:
            self.p_ee, _ = kin.forward_kinematics(th)
            self.q_ee = fk_quaternion(th)
        self.twist = ca.mtimes(self.jac, self.u)
        self.joints = kin.joint_positions(th)
        self.rot_ee = kin.forward_kinematics(th)[1]
        f = ca.Function("f", [self.x, self.u], [self._ode(self.x, self.u)])
        ts = spec.ts_s
        if spec.model == "kinematic":
            self.x_next = self.x + ts * self.u  # RK4 of theta_dot = u is exact
        else:
            k1 = f(self.x, self.u)
            k2 = f(self.x + ts / 2 * k1, self.u)
            k3 = f(self.x + ts / 2 * k2, self.u)
            k4 = f(self.x + ts * k3, self.u)
            self.x_next = self.x + ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _ode(self, x, u):
        """Thesis eq. 3.8: [theta_dot; J_v u; 0.5 Omega(J_w u) q]."""
        if self.spec.model == "kinematic":
            return u
        tw = ca.mtimes(kin.jacobian(x[X_LAYOUT["theta"]]), u)
        return ca.vertcat(u, tw[0:3], kin.quat_rate(x[X_LAYOUT["q_ee"]], tw[3:6]))


def _constraints(m: _Model, spec: OcpSpec, stage: str):
    """Constraint rows ``(values, lower, upper, slack_columns)`` of one stage.

    ``stage`` is ``"first"`` (k = 0: only rows that depend on u), ``"path"`` or
    ``"terminal"`` (only state rows). One-sided rows read ``value <= 0``.
    Slack columns: list of (group index, sign) per row.
    """
    vals, lo, hi, slk = [], [], [], []
    inf = math.inf
    if stage != "terminal":
        if spec.ee_speed_max_mps is not None:
            v = m.twist[0:3]
            vals.append(ca.sqrt(ca.dot(v, v) + _NORM_EPS**2) - spec.ee_speed_max_mps)
            lo.append(-inf), hi.append(0.0), slk.append([(0, -1.0)])
        if spec.ee_angular_speed_max_radps is not None:
            w = m.twist[3:6]
            vals.append(ca.sqrt(ca.dot(w, w) + _NORM_EPS**2) - spec.ee_angular_speed_max_radps)
            lo.append(-inf), hi.append(0.0), slk.append([(1, -1.0)])
    if stage != "first":
        if spec.ee_height_min_m is not None:
            vals.append(spec.ee_height_min_m - m.p_ee[2])
            lo.append(-inf), hi.append(0.0), slk.append([(2, -1.0)])
        if spec.occlusion_radius_m is not None:
            cam = m.camera
            alpha = m.occlusion_target - cam
            for i in spec.occlusion_frames:
                beta = m.joints[i - 1] - cam
                ab = ca.dot(alpha, beta)
                d2 = ca.dot(alpha, alpha) - ab * ab / ca.dot(beta, beta)
                vals.append(spec.occlusion_radius_m**2 - d2)  # eq. 4.4 as r^2 - d^2 <= 0
                lo.append(-inf), hi.append(0.0), slk.append([(3, -1.0)])
        if spec.joint_low is not None:
            for j in range(6):
                vals.append(m.x[j])
                lo.append(spec.joint_low[j]), hi.append(spec.joint_high[j])
                slk.append([(4, 1.0), (5, -1.0)])
        for value in _obstacle_rows(m, spec):
            vals.append(value)
            lo.append(-inf), hi.append(0.0), slk.append([(6, -1.0)])
    return vals, lo, hi, slk


def _obstacle_rows(m: _Model, spec: OcpSpec) -> list:
    """``flag (r^2 - d^2) <= 0`` for every obstacle slot and arm point (the
    ``WHOLE_ARM_POINTS`` only for the last ``whole_arm_slots`` slots): d is the
    distance from the point to the capsule's axis segment, r the capsule's radius plus
    the point's; ``flag`` is the slot's ``hand`` for hand points, 1 otherwise, times
    ``fingers_open`` for the finger points."""
    rows = []
    obs = m.obstacles
    for i in range(spec.obstacles):
        x, y, z_lo, z_hi, radius, hand = (obs[OBSTACLE_WIDTH * i + k] for k in range(6))
        whole = i >= spec.obstacles - spec.whole_arm_slots
        for name in spec.arm_points:
            if name in WHOLE_ARM_POINTS and not whole:
                continue
            p = arm_point(m.joints, m.p_ee, name, m.rot_ee)
            r_point, is_hand = ARM_POINTS[name].radius, ARM_POINTS[name].hand
            dz = ca.fmax(ca.fmax(z_lo - p[2], p[2] - z_hi), 0.0)
            d2 = (p[0] - x) ** 2 + (p[1] - y) ** 2 + dz * dz
            row = (radius + r_point) ** 2 - d2
            if ARM_POINTS[name].offset is not None:  # an open finger
                row = m.fingers_open * row
            rows.append(hand * row if is_hand else row)
    return rows


def _gauss_newton(res, weights, x, u=None):
    """Gauss-Newton blocks of ``0.5 ||res||^2_diag(weights)``: ``[Q, q]`` in x, plus
    ``[S, R, r]`` when ``u`` is given."""
    cx = ca.jacobian(res, x)
    wres = weights * res
    wmat = ca.diag(weights)
    out = [ca.mtimes([cx.T, wmat, cx]), ca.mtimes(cx.T, wres)]
    if u is not None:
        cu = ca.jacobian(res, u)
        out += [ca.mtimes([cu.T, wmat, cx]), ca.mtimes([cu.T, wmat, cu]), ca.mtimes(cu.T, wres)]
    return out


def build(spec: OcpSpec) -> Ocp:
    """Build the stage, terminal and measurement functions and the row layout."""
    N, nx = spec.horizon, spec.nx
    m = _Model(spec)
    par = ca.SX.sym("p", NP)
    m.occlusion_target = par[P_LAYOUT["p_obj"]]
    m.camera = par[P_LAYOUT["camera"]]
    m.obstacles = par[P_LAYOUT["obstacles"]]
    m.fingers_open = par[P_LAYOUT["fingers_open"].start]
    p_ref, q_ref = par[P_LAYOUT["p_ref"]], par[P_LAYOUT["q_ref"]]
    v_ref, w_ref = par[P_LAYOUT["v_ref"]], par[P_LAYOUT["w_ref"]]
    w_stage, w_term = par[P_LAYOUT["w_stage"]], par[P_LAYOUT["w_term"]]
    dq = kin.quat_error(q_ref, m.q_ee)
    u_ref = par[P_LAYOUT["u_ref"]]
    h = ca.vertcat(m.p_ee - p_ref, dq, m.twist[0:3] - v_ref, m.twist[3:6] - w_ref, m.u - u_ref)
    hn = ca.vertcat(m.p_ee - p_ref, dq)
    x, u = m.x, m.u

    q_s, qv_s, s_s, r_s, sv_s = _gauss_newton(h, w_stage, x, u)
    a_dyn = ca.jacobian(m.x_next, x)
    b_dyn = ca.jacobian(m.x_next, u)
    sp_a = a_dyn.sparsity()
    rows_a, colind_a = sp_a.row(), sp_a.colind()
    a_rows = [rows_a[colind_a[j] : colind_a[j + 1]] for j in range(nx)]
    # first and last structurally nonzero row of each column of A (C loops skip the rest)
    a_range = [(min(r), max(r)) if len(r) else (0, -1) for r in a_rows]

    # One stage function serves every k: at k = 0 only its first rows (the ones that
    # depend on u) are kept, which halves the generated code.
    stage_fns = {}
    row_info = {}
    cx_cols: set[int] = set()  # structurally nonzero columns of the constraint Jacobians
    for kind in ("first", "path", "terminal"):
        vals, lo, hi, slk = _constraints(m, spec, kind)
        row_info[kind] = (lo, hi, slk)
        cv = ca.vertcat(*vals) if vals else ca.SX(0, 1)
        sp = ca.jacobian(cv, x).sparsity()
        cx_cols.update(sp.get_col()[i] for i in range(sp.nnz()))
        if kind == "terminal":
            qn, qvn = _gauss_newton(hn, w_term, x)
            stage_fns[kind] = ca.Function(
                "nmpc_term",
                [x, par],
                [ca.densify(o) for o in (qn, qvn, ca.jacobian(cv, x), cv)],
            )
        elif kind == "path":
            outs = [
                a_dyn,
                b_dyn,
                m.x_next,
                q_s,
                s_s,
                r_s,
                qv_s,
                sv_s,
                ca.jacobian(cv, x),
                ca.jacobian(cv, u),
                cv,
            ]
            stage_fns[kind] = ca.Function("nmpc_stage", [x, u, par], [ca.densify(o) for o in outs])
    n_first = len(row_info["first"][0])
    k_speed = N if spec.speed_rows_stages is None else max(1, min(N, spec.speed_rows_stages))
    ns = len(SLACK_GROUPS)
    lo_all, hi_all, slk_all = [], [], []
    for k in range(N + 1):
        lo, hi, slk = row_info["first" if k == 0 else ("path" if k < N else "terminal")]
        if 0 < k < N and k >= k_speed:  # path rows without the (leading) speed rows
            lo, hi, slk = lo[n_first:], hi[n_first:], slk[n_first:]
        lo_all += lo
        hi_all += hi
        slk_all += slk

    qpos, x_meas, p0, q0 = measurement(spec.model)
    meas = ca.Function(
        "nmpc_meas",
        [qpos],
        [ca.densify(x_meas), p0, q0, ca.densify(kin.jacobian(qpos))],
        ["qpos"],
        ["x_meas", "p_ee", "q_ee", "J"],
    )
    return Ocp(
        spec=spec,
        stage_fn=stage_fns["path"],
        term_fn=stage_fns["terminal"],
        meas_fn=meas,
        nx=nx,
        nz=NU * N + ns,
        nr=len(lo_all),
        ns=ns,
        n_first=n_first,
        k_speed=k_speed,
        n_path=len(row_info["path"][0]),
        n_term=len(row_info["terminal"][0]),
        lm_index=P_LAYOUT["lm"].start,
        slack_entries=tuple(
            (r, grp, sign) for r, entries in enumerate(slk_all) for grp, sign in entries
        ),
        cx_cols=tuple(sorted(cx_cols)),
        a_range=tuple(a_range),
        row_lo=tuple(lo_all),
        row_hi=tuple(hi_all),
    )
