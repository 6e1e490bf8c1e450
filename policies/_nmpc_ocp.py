"""Symbolic NMPC formulation: models, thesis cost, constraints and a condensed QP.

Everything here builds CasADi functions once; ``nmpc_expert`` compiles and calls them.
The real-time iteration (RTI) linearises the multiple-shooting problem at the
current guess ``(X, U)`` and condenses it (states eliminated) into a dense QP in the
control increments ``dU`` and a few L1 slacks:

    min 0.5 z'Hz + g'z   s.t.  lbA <= A z <= ubA,  lbz <= z <= ubz,  z = [dU; s].

The preparation function ``prep(X, U, P)`` returns the QP for a zero initial-state
deviation plus its sensitivities to ``e0 = x0_measured - X[:, 0]``; the feedback
function ``fb`` adds those once the measurement is known (Diehl's RTI split).
The Hessian is built with the O(N^2) backward recursion
``P_k = Q_k + A_k' P_{k+1} A_k`` (no N^3 products). ``build`` returns the per-stage
functions that the compiled C condensing (``policies._condensing``) calls, and
``make_prep()`` for the same condensing as one MX function (uncompiled fallback and
the reference the tests compare the C code with).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from jaco_env import kinematics as kin

NU = 6
#: Stage residual h (thesis eq. 3.11): [p_ee 3, dq 3, v_ee 3, w_ee 3, theta_dot 6].
NH = 18
#: Terminal residual hN (eq. 3.12): [p_ee 3, dq 3].
NHN = 6
#: Parameter vector layout.
P_LAYOUT = {
    "p_ref": slice(0, 3),
    "q_ref": slice(3, 7),
    "v_ref": slice(7, 10),
    "w_ref": slice(10, 13),
    "w_stage": slice(13, 31),
    "w_term": slice(31, 37),
    "lm": slice(37, 38),
}
NP = 38
#: Slack groups: each is one L1 slack shared by its rows over the horizon.
SLACK_GROUPS = ("ee_speed", "ee_angular_speed", "ground", "occlusion", "joint_low", "joint_high")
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
    camera_pos_m: tuple[float, float, float]
    slack_penalty: float
    slack_hessian: float
    speed_rows_stages: int | None = None
    """EE speed rows only on stages k < this (None: every stage)."""

    @property
    def nx(self) -> int:
        return 13 if self.model == "jacobian" else 6


def _qmul(a, b):
    """Hamilton product of quaternions given as 4-lists (w, x, y, z)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]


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
        q = _qmul(_qmul(q, rz), rx)
    return ca.vertcat(*q)


def ee_pose_function() -> ca.Function:
    """``pose(theta) -> (p_ee (3,), q_ee (4,))`` from the DH forward kinematics."""
    th = ca.SX.sym("theta", 6)
    p, _ = kin.forward_kinematics(th)
    return ca.Function("ee_pose", [th], [p, fk_quaternion(th)], ["theta"], ["p", "q"])


class _Model:
    """Continuous model, its RK4 discretisation and the EE quantities of a state."""

    def __init__(self, spec: OcpSpec):
        self.spec = spec
        nx = spec.nx
        self.x = ca.SX.sym("x", nx)
        self.u = ca.SX.sym("u", NU)
        th = self.x[0:6]
        self.jac = kin.jacobian(th)
        if spec.model == "jacobian":
            self.p_ee = self.x[6:9]
            self.q_ee = self.x[9:13]
        else:
            self.p_ee, _ = kin.forward_kinematics(th)
            self.q_ee = fk_quaternion(th)
        self.twist = ca.mtimes(self.jac, self.u)
        self.joints = kin.joint_positions(th)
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
        tw = ca.mtimes(kin.jacobian(x[0:6]), u)
        return ca.vertcat(u, tw[0:3], kin.quat_rate(x[9:13], tw[3:6]))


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
            cam = ca.DM(spec.camera_pos_m)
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
    return vals, lo, hi, slk


def build(spec: OcpSpec) -> dict:
    """Build the preparation, feedback and initial-state functions of the RTI.

    Returns:
        dict with ``prep``, ``fb``, ``x0`` (CasADi functions), the dimensions
        ``nx, nz, nr, ns`` and the row bounds / slack layout used by the caller.
    """
    N, nx, nu = spec.horizon, spec.nx, NU
    m = _Model(spec)
    par = ca.SX.sym("p", NP)
    m.occlusion_target = par[P_LAYOUT["p_ref"]]
    p_ref, q_ref = par[P_LAYOUT["p_ref"]], par[P_LAYOUT["q_ref"]]
    v_ref, w_ref = par[P_LAYOUT["v_ref"]], par[P_LAYOUT["w_ref"]]
    w_stage, w_term = par[P_LAYOUT["w_stage"]], par[P_LAYOUT["w_term"]]
    dq = kin.quat_error(q_ref, m.q_ee)
    h = ca.vertcat(m.p_ee - p_ref, dq, m.twist[0:3] - v_ref, m.twist[3:6] - w_ref, m.u)
    hn = ca.vertcat(m.p_ee - p_ref, dq)
    x, u = m.x, m.u

    def gn_terms(res, weights, wrt_u: bool):
        cx = ca.jacobian(res, x)
        wres = weights * res
        wmat = ca.diag(weights)
        out = [ca.mtimes([cx.T, wmat, cx])]
        out.append(ca.mtimes(cx.T, wres))
        if wrt_u:
            cu = ca.jacobian(res, u)
            out += [ca.mtimes([cu.T, wmat, cx]), ca.mtimes([cu.T, wmat, cu])]
            out.append(ca.mtimes(cu.T, wres))
        return out

    q_s, qv_s, s_s, r_s, sv_s = gn_terms(h, w_stage, True)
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
            qn, qvn = gn_terms(hn, w_term, False)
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
    nr = len(lo_all)
    nz = nu * N + ns
    slack_entries = [(r, grp, sign) for r, entries in enumerate(slk_all) for grp, sign in entries]

    def make_prep() -> ca.Function:
        """The condensing as one MX function (uncompiled fallback and test reference)."""
        # ---- condensing in MX (calls the SX stage functions) ---------------------------
        X = ca.MX.sym("X", nx, N + 1)
        U = ca.MX.sym("U", nu, N)
        P = ca.MX.sym("P", NP)
        lm = P[P_LAYOUT["lm"]]
        st = []
        for k in range(N):
            out = list(stage_fns["path"](X[:, k], U[:, k], P))
            if k == 0:
                out[8], out[9], out[10] = (o[:n_first, :] for o in out[8:11])
            elif k >= k_speed:
                out[8], out[9], out[10] = (o[n_first:, :] for o in out[8:11])
            st.append(out)
        qN, qvN, dxN, cvN = stage_fns["terminal"](X[:, N], P)
        A = [s[0] for s in st]
        B = [s[1] for s in st]
        d = [ca.MX(nx, 1)]
        for k in range(N):
            d.append(ca.mtimes(A[k], d[k]) + st[k][2] - X[:, k + 1])
        Q = [s[3] for s in st] + [qN]
        qv = [s[6] for s in st] + [qvN]
        # backward Lyapunov recursion P_k = Q_k + A_k' P_{k+1} A_k (k = N..1)
        Pm = [None] * (N + 1)
        Pm[N] = qN
        for k in range(N - 1, 0, -1):
            Pm[k] = Q[k] + ca.mtimes([A[k].T, Pm[k + 1], A[k]])
        M = [ca.mtimes([A[j].T, Pm[j + 1], B[j]]) + st[j][4].T for j in range(N)]
        # forward sensitivities G[j][i] = d dx_j / d du_i (i < j), E[j] = d dx_j / d e0
        G = [[None] * N for _ in range(N + 1)]
        E = [ca.MX.eye(nx)]
        for j in range(N):
            for i in range(j):
                G[j + 1][i] = ca.mtimes(A[j], G[j][i])
            G[j + 1][j] = B[j]
            E.append(ca.mtimes(A[j], E[j]))
        hb = [[None] * N for _ in range(N)]
        for j in range(N):
            hb[j][j] = ca.mtimes([B[j].T, Pm[j + 1], B[j]]) + st[j][5] + lm * ca.MX.eye(nu)
            for i in range(j):
                hb[i][j] = ca.mtimes(G[j][i].T, M[j])
                hb[j][i] = hb[i][j].T
        lam = [None] * (N + 1)
        lam[N] = ca.mtimes(qN, d[N]) + qvN
        for k in range(N - 1, 0, -1):
            lam[k] = ca.mtimes(Q[k], d[k]) + qv[k] + ca.mtimes(A[k].T, lam[k + 1])
        g_u = [
            st[j][7] + ca.mtimes(st[j][4], d[j]) + ca.mtimes(B[j].T, lam[j + 1]) for j in range(N)
        ]
        ge_u = [ca.mtimes(M[j].T, E[j]) for j in range(N)]

        # constraint rows
        rows_a, rows_c, rows_e = [], [], []
        for k in range(N + 1):
            if k < N:
                dxk, duk, cvk = st[k][8], st[k][9], st[k][10]
            else:
                dxk, duk, cvk = dxN, None, cvN
            nrk = cvk.shape[0]
            if nrk == 0:
                continue
            blocks = []
            for i in range(N):
                if i < k:
                    blocks.append(ca.mtimes(dxk, G[k][i]))
                elif i == k and duk is not None:
                    blocks.append(duk)
                else:
                    blocks.append(ca.MX(nrk, nu))
            rows_a.append(ca.horzcat(*blocks))
            rows_c.append(cvk + ca.mtimes(dxk, d[k]))
            rows_e.append(ca.mtimes(dxk, E[k]))
        a_slack = ca.DM(nr, ns)
        for r, entries in enumerate(slk_all):
            for grp, sign in entries:
                a_slack[r, grp] = sign
        h_u = ca.blockcat(hb)
        H = ca.blockcat(
            [[h_u, ca.MX(nu * N, ns)], [ca.MX(ns, nu * N), spec.slack_hessian * ca.MX.eye(ns)]]
        )
        g0 = ca.vertcat(*g_u, spec.slack_penalty * ca.MX.ones(ns))
        Ge = ca.vertcat(*ge_u, ca.MX(ns, nx))
        if nr:
            A_qp = ca.horzcat(ca.vertcat(*rows_a), ca.MX(a_slack))
            c_all = ca.vertcat(*rows_c)
            Ae = ca.vertcat(*rows_e)
        else:
            A_qp, c_all, Ae = ca.MX(0, nz), ca.MX(0, 1), ca.MX(0, nx)
        lbA0 = ca.DM(lo_all) - c_all if nr else ca.MX(0, 1)
        ubA0 = ca.DM(hi_all) - c_all if nr else ca.MX(0, 1)
        inf = math.inf
        if spec.u_low is not None:
            ulo = ca.repmat(ca.DM(spec.u_low), N, 1) - ca.vec(U)
            uhi = ca.repmat(ca.DM(spec.u_high), N, 1) - ca.vec(U)
        else:
            ulo = -inf * ca.MX.ones(nu * N)
            uhi = inf * ca.MX.ones(nu * N)
        lbz = ca.vertcat(ulo, ca.MX.zeros(ns))
        ubz = ca.vertcat(uhi, inf * ca.MX.ones(ns))
        # X update: dX_k = sum_i G[k][i] du_i + E[k] e0 + d_k  (k = 0..N)
        gam_rows = []
        for k in range(N + 1):
            blocks = [G[k][i] if (i < k) else ca.MX(nx, nu) for i in range(N)]
            gam_rows.append(ca.horzcat(*blocks, E[k]))
        Gam = ca.vertcat(*gam_rows)
        dvec = ca.vertcat(*d)
        dn = ca.densify
        return ca.Function(
            f"nmpc_prep_{spec.model}_{N}",
            [X, U, P],
            [
                dn(H),
                dn(g0),
                dn(Ge),
                dn(A_qp),
                dn(lbA0),
                dn(ubA0),
                dn(Ae),
                dn(lbz),
                dn(ubz),
                dn(Gam),
                dn(dvec),
            ],
            ["X", "U", "P"],
            ["H", "g0", "Ge", "A", "lbA0", "ubA0", "Ae", "lbz", "ubz", "Gam", "d"],
        )

    # feedback: measured state -> e0 -> QP vectors
    qpos = ca.SX.sym("qpos", 6)
    pose = ee_pose_function()
    p0, q0 = pose(qpos)
    x_meas = ca.vertcat(qpos, p0, q0) if spec.model == "jacobian" else qpos
    x0s = ca.SX.sym("x0", nx)
    g0s, ges = ca.SX.sym("g0", nz), ca.SX.sym("Ge", nz, nx)
    l0s, u0s, aes = ca.SX.sym("lbA0", nr), ca.SX.sym("ubA0", nr), ca.SX.sym("Ae", nr, nx)
    e0 = x_meas - x0s
    ae0 = ca.mtimes(aes, e0)
    fb = ca.Function(
        f"nmpc_fb_{spec.model}_{N}",
        [qpos, x0s, g0s, ges, l0s, u0s, aes],
        [
            ca.densify(g0s + ca.mtimes(ges, e0)),
            ca.densify(l0s - ae0),
            ca.densify(u0s - ae0),
            ca.densify(e0),
            ca.densify(x_meas),
            p0,
            q0,
            ca.densify(kin.jacobian(qpos)),
        ],
        ["qpos", "x0", "g0", "Ge", "lbA0", "ubA0", "Ae"],
        ["g", "lbA", "ubA", "e0", "x_meas", "p_ee", "q_ee", "J"],
    )
    meas = ca.Function(
        "nmpc_meas",
        [qpos],
        [ca.densify(x_meas), p0, q0, ca.densify(kin.jacobian(qpos))],
        ["qpos"],
        ["x_meas", "p_ee", "q_ee", "J"],
    )
    return {
        "make_prep": make_prep,
        "meas_fn": meas,
        "stage_fn": stage_fns["path"],
        "term_fn": stage_fns["terminal"],
        "n_first": n_first,
        "k_speed": k_speed,
        "n_path": len(row_info["path"][0]),
        "n_term": len(row_info["terminal"][0]),
        "lm_index": P_LAYOUT["lm"].start,
        "slack_entries": slack_entries,
        "cx_cols": sorted(cx_cols),
        "a_range": a_range,
        "fb": fb,
        "nx": nx,
        "nz": nz,
        "nr": nr,
        "ns": ns,
        "row_lo": lo_all,
        "row_hi": hi_all,
    }
