"""Condensed QP back end: the states eliminated, a dense QP for hot-started qpOASES.

The RTI QP is condensed into the control increments ``dU`` and one L1 slack per
constraint group:

    min 0.5 z'Hz + g'z   s.t.  lbA <= A z <= ubA,  lbz <= z <= ubz,  z = [dU; s].

The preparation returns the QP for a zero initial-state deviation plus its
sensitivities to ``e0 = x0_measured - X[:, 0]``; the feedback adds those once the
measurement is known (Diehl's RTI split). The Hessian uses the O(N^2) backward
recursion ``P_k = Q_k + A_k' P_{k+1} A_k``; the state sensitivities
``G[k][i] = A_{k-1} ... A_{i+1} B_i`` are block lower triangular, constraint rows of
stage k touch only the control blocks ``i <= k``. The compiled condensing is the C of
``c/condensing.c`` (entry points ``nmpc_work_size``, ``nmpc_prep``,
``nmpc_feedback``, ``nmpc_apply``); without a compiler the same condensing runs as one
uncompiled CasADi MX function (``casadi_prep`` / ``casadi_feedback``), which is also
the reference the tests compare the C with. Cost ~N^3 per call (qpOASES).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import math
import os
import sys

import casadi as ca
import numpy as np

from jaco_env import kinematics as kin
from policies.nmpc.backend import QPBackend, RtiBuffers, bind, bind_measurement, ptrs
from policies.nmpc.ocp import NP, NU, P_LAYOUT, Ocp, measurement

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


class CondensedBackend(QPBackend):
    """C (or CasADi) condensing + a dense qpOASES instance owned by the back end.

    Args:
        buffers: the arrays shared with the core.
        built: the problem.
        library: the compiled library (None: uncompiled CasADi condensing).
        meas_fn: the compiled ``nmpc_meas`` (with ``library``).
        max_iterations: qpOASES nWSR; None: ``max(200, 3 nz)``.
    """

    name = "condensed"

    def __init__(
        self,
        buffers: RtiBuffers,
        built: Ocp,
        library: ctypes.CDLL | None = None,
        meas_fn: ca.Function | None = None,
        max_iterations: int | None = None,
    ):
        b = buffers
        n, nx, nz, nr = built.spec.horizon, built.nx, built.nz, built.nr
        nw = NU * n + nx
        self._nu_total = NU * n
        #: The dense QP and its sensitivities, named as ``casadi_prep``'s outputs.
        self.qp_arrays = {
            "H": np.zeros(nz * nz),
            "g0": np.zeros(nz),
            "Ge": np.zeros((nx, nz)),
            "A": np.zeros((nz, nr)),
            "lbA0": np.zeros(nr),
            "ubA0": np.zeros(nr),
            "Ae": np.zeros((nx, nr)),
            "lbz": b.lbz,
            "ubz": b.ubz,
            "Gam": np.zeros((nw, (n + 1) * nx)),
            "d": np.zeros((n + 1, nx)),
            "g": np.zeros(nz),
            "lbA": np.zeros(nr),
            "ubA": np.zeros(nr),
            "e0": np.zeros(nx),
        }
        q = self.qp_arrays
        prep_out = [q[k] for k in ("H", "g0", "Ge", "A", "lbA0", "ubA0", "Ae")]
        prep_out += [b.lbz, b.ubz, q["Gam"], q["d"]]
        embed_in = [b.X, q["g0"], q["Ge"], q["lbA0"], q["ubA0"], q["Ae"]]
        embed_out = [q["g"], q["lbA"], q["ubA"], q["e0"]]
        self._w = np.zeros(nw)
        self.library = library
        if library is not None:
            lib = library
            lib.nmpc_work_size.restype = ctypes.c_long
            lib.nmpc_prep.restype = ctypes.c_int
            lib.nmpc_prep.argtypes = [ctypes.c_void_p] * 15
            lib.nmpc_apply.restype = None
            lib.nmpc_apply.argtypes = [ctypes.c_void_p] * 6
            lib.nmpc_feedback.restype = None
            lib.nmpc_feedback.argtypes = [ctypes.c_void_p] * 11
            self._work = np.zeros(int(lib.nmpc_work_size()))
            prepare = functools.partial(lib.nmpc_prep, *ptrs(b.X, b.U, b.P, *prep_out, self._work))
            apply = functools.partial(
                lib.nmpc_apply, *ptrs(b.dz, q["e0"], q["Gam"], q["d"], b.X, b.U)
            )
            self._meas_buf, measure = bind_measurement(meas_fn, b)
            self._embed_c = functools.partial(
                lib.nmpc_feedback, *ptrs(b.x_meas, *embed_in, *embed_out)
            )
        else:  # uncompiled: the CasADi condensing; its feedback also measures
            self._prep_buf, prepare = bind(casadi_prep(built), [b.X, b.U, b.P], prep_out)
            fb_in = [b.qpos, b.X[0], *embed_in[1:]]
            fb_out = [*embed_out, b.x_meas, b.ee_pos, b.ee_quat, b.jac_t]
            self._fb_buf, measure = bind(casadi_feedback(built), fb_in, fb_out)
            apply, self._embed_c = self._apply_numpy, None
        memory = (q["e0"], q["Gam"], q["d"])  # what applies the step of the last QP
        super().__init__(b, prepare=prepare, measure=measure, apply=apply, memory=memory)
        # CasADi's qpOASES interface cannot hot-start a QP without constraint rows (it
        # re-initialises at every call, ~5x slower): keep one inactive dummy row then.
        nr_qp = max(nr, 1)
        if nr:
            qp_a, qp_lba, qp_uba = q["A"], q["lbA"], q["ubA"]
        else:
            qp_a, qp_lba, qp_uba = np.zeros((nz, 1)), np.full(1, -1e20), np.full(1, 1e20)
        zeros_z = np.zeros(nz)
        self._qp_opts = {
            "printLevel": "none",
            "error_on_fail": False,
            "sparse": False,
            "nWSR": max(200, 3 * nz) if max_iterations is None else max_iterations,
            "enableRegularisation": True,
            # Full linear-independence tests: without them the hot starts of this QP
            # (many simple bounds and slack-coupled rows active together) end in
            # "abnormal termination due to TQ factorisation" about once per 50 calls.
            "enableFullLITests": True,
            "hessian_type": "posdef",  # LM and slack terms make H positive definite
        }
        self._qp_sparsity = {"h": ca.Sparsity.dense(nz, nz), "a": ca.Sparsity.dense(nr_qp, nz)}
        self._qp_args = [q["H"], q["g"], qp_a, qp_lba, qp_uba, b.lbz, b.ubz]
        self._qp_args += [zeros_z, zeros_z, np.zeros(nr_qp)]
        self._qp_res = [b.dz, np.zeros(1), np.zeros(nr_qp), np.zeros(nz)]
        self._forget()

    def _apply_numpy(self) -> None:
        """X += Gam [dU; e0] + d, U += dU (the uncompiled ``nmpc_apply``)."""
        q, n = self.qp_arrays, self._nu_total
        x, u, dz = self.buffers.X, self.buffers.U, self.buffers.dz
        self._w[:n] = dz[:n]
        self._w[n:] = q["e0"]
        x += (self._w @ q["Gam"]).reshape(x.shape)
        x += q["d"]
        u += dz[:n].reshape(u.shape)

    def embed(self) -> None:
        """``measure``, then g, lbA, ubA and e0 from the prepared QP's sensitivities."""
        self.measure()
        if self._embed_c is not None:
            self._embed_c()

    def solve(self) -> bool:
        if self.fresh:
            with _quiet_stdout():
                self._qp_eval()
            self.fresh = False
        else:
            self._qp_eval()
        self.status = self._qp_buf.ret()
        return self.status == 0 and bool(np.isfinite(self.buffers.dz).all())

    def _forget(self) -> None:
        """A fresh qpOASES instance (next solve: cold init).

        qpOASES hot-starts from its own memory; once a hot start fails, that memory
        holds an unsolved QP and every later hot start fails too ("previous QP is not
        solved"). CasADi recycles released memory objects, so a new buffer on the same
        function could get the broken one back: a new ``conic`` is built (~0.6 ms).
        """
        self._qp_buf = self._qp_eval = None
        with _quiet_stdout():
            self._qp = ca.conic("nmpc_qp", "qpoases", self._qp_sparsity, self._qp_opts)
            self._qp_buf, self._qp_eval = bind(self._qp, self._qp_args, self._qp_res)

    def iterations(self) -> int | None:
        """qpOASES working-set changes (reads the solver statistics; not free)."""
        try:
            return int(self._qp_buf.stats().get("iter_count"))
        except Exception:  # statistics are optional
            return None


def casadi_feedback(built: Ocp) -> ca.Function:
    """The measurement and initial-value embedding as one CasADi function: (qpos, X_0,
    g0, Ge, lbA0, ubA0, Ae) -> (g, lbA, ubA, e0, x_meas, p_ee, q_ee, J)."""
    n, nx, nz, nr = built.spec.horizon, built.nx, built.nz, built.nr
    qpos, x_meas, p0, q0 = measurement(built.spec.model)
    x0s = ca.SX.sym("x0", nx)
    g0s, ges = ca.SX.sym("g0", nz), ca.SX.sym("Ge", nz, nx)
    l0s, u0s, aes = ca.SX.sym("lbA0", nr), ca.SX.sym("ubA0", nr), ca.SX.sym("Ae", nr, nx)
    e0 = x_meas - x0s
    ae0 = ca.mtimes(aes, e0)
    return ca.Function(
        f"nmpc_fb_{built.spec.model}_{n}",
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


def casadi_prep(built: Ocp) -> ca.Function:
    """The condensing as one CasADi MX function (calls the SX stage functions):
    (X, U, P) -> (H, g0, Ge, A, lbA0, ubA0, Ae, lbz, ubz, Gam, d), the layout of
    ``CondensedBackend.qp_arrays``."""
    spec = built.spec
    N, nx, nu, nr, ns, nz = spec.horizon, built.nx, NU, built.nr, built.ns, built.nz
    n_first, k_speed = built.n_first, built.k_speed
    X = ca.MX.sym("X", nx, N + 1)
    U = ca.MX.sym("U", nu, N)
    P = ca.MX.sym("P", NP)
    lm = P[P_LAYOUT["lm"]]
    st = []
    for k in range(N):
        out = list(built.stage_fn(X[:, k], U[:, k], P))
        if k == 0:
            out[8], out[9], out[10] = (o[:n_first, :] for o in out[8:11])
        elif k >= k_speed:
            out[8], out[9], out[10] = (o[n_first:, :] for o in out[8:11])
        st.append(out)
    qN, qvN, dxN, cvN = built.term_fn(X[:, N], P)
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
    g_u = [st[j][7] + ca.mtimes(st[j][4], d[j]) + ca.mtimes(B[j].T, lam[j + 1]) for j in range(N)]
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
    for r, grp, sign in built.slack_entries:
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
    lbA0 = ca.DM(list(built.row_lo)) - c_all if nr else ca.MX(0, 1)
    ubA0 = ca.DM(list(built.row_hi)) - c_all if nr else ca.MX(0, 1)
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
    outs = [H, g0, Ge, A_qp, lbA0, ubA0, Ae, lbz, ubz, Gam, dvec]
    return ca.Function(
        f"nmpc_prep_{spec.model}_{N}",
        [X, U, P],
        [ca.densify(o) for o in outs],
        ["X", "U", "P"],
        ["H", "g0", "Ge", "A", "lbA0", "ubA0", "Ae", "lbz", "ubz", "Gam", "d"],
    )
