"""Riccati QP back end: the multiple-shooting QP solved stage by stage, O(N) per pass.

The condensed back end refactorises a (6N x 6N) Hessian at every real-time iteration
(it changes with the linearisation), so its cost grows with N^3. This one keeps the
states of the multiple-shooting QP::

    min  sum_k 1/2 [dx;du]' [Q S'; S R + lm I] [dx;du] + q'dx + r'du
         + 1/2 dx_N' Q_N dx_N + q_N' dx_N + sum_rows phi_i(c_i)
    s.t. dx_0 = x_meas - X_0,  dx_{k+1} = A_k dx_k + B_k du_k + b_k,  lbu <= du <= ubu

where ``c_i`` is a linearised constraint row (joint boxes, ground, occlusion, EE
speed) and ``phi_i`` its exact L1 penalty ``rho * v + eta/2 * v^2`` of the violation
``v`` (the slack weights of the condensed QP, but one slack per row instead of one
per constraint group over the horizon). The C (``c/riccati.c``):

- hard joint-velocity (and rate) bounds: the fixed components are eliminated inside
  the backward Riccati recursion (masked 6 x 6 Cholesky); a change at stage k only
  refactorises stages k..0;
- bounds move by a primal-dual active-set method (Hintermueller, Ito & Kunisch 2002),
  damped (at most ``cap`` additions and releases per pass, the largest first; ``cap``
  halves while the number of changes does not fall) and, if it still does not settle,
  finished by a primal active-set method (feasible iterates, ratio test; the cost
  decreases at every pass, so it cannot cycle);
- soft rows, once the bounds have settled: a row is inactive, held at its bound by an
  augmented-Lagrangian term ``(t^2 - y^2) / (2 sigma)``, ``t = y + sigma (c - bound)``
  (multiplier estimate ``y``, updated after each settled pass, up to ``SP_MAX_OUTER``
  times until the held rows are within ``SP_TOL_ROW``), or violated (the L1 piece,
  once its multiplier would exceed ``rho``);
- active sets and multipliers are kept between calls (warm start).

The factorisation does not depend on the measured state: ``nmpc_sp_prep`` (the RTI
preparation) evaluates the stage functions and factorises for the previous active
set; ``nmpc_sp_solve`` (the feedback) embeds the measurement and finishes the loop.
It returns 0 (converged), 1 (pass limit; the iterate applied keeps the bounds: the
primal one, or the projection of the primal-dual one and the states it gives) or
2 (a reduced Hessian was not positive definite). Entry points::

    long nmpc_sp_work_size(void);
    int  nmpc_sp_prep(const double* X, const double* U, const double* P, double* lbu,
                      double* ubu, const int* state, double* work);
    int  nmpc_sp_solve(const double* x_meas, const double* X, const double* lbu,
                       const double* ubu, int* state, double* y, double* dz, double* dX,
                       double* work, int* info);
    void nmpc_sp_invalidate(double* work);
    void nmpc_sp_apply(const double* dz, const double* dX, double* X, double* U);
"""

from __future__ import annotations

import ctypes
import functools

import casadi as ca
import numpy as np

from policies.nmpc.backend import QPBackend, RtiBuffers, bind_measurement, ptrs
from policies.nmpc.ocp import NU, Ocp


class RiccatiBackend(QPBackend):
    """The compiled Riccati / active-set QP on the shared buffers.

    Args:
        buffers: the arrays shared with the core.
        built: the problem.
        library: the compiled library (``c/riccati.c`` is part of it).
        meas_fn: the compiled ``nmpc_meas``.
    """

    name = "riccati"

    def __init__(self, buffers: RtiBuffers, built: Ocp, library: ctypes.CDLL, meas_fn: ca.Function):
        b, lib, n = buffers, library, built.spec.horizon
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
        self._lib = self.library = lib
        self._work = np.zeros(int(lib.nmpc_sp_work_size()))
        #: Active set: per control component 0 free, 1 at its lower, 2 at its upper
        #: bound; per constraint row 0 off, 1/2 held at its lower/upper bound, 3/4
        #: violated below/above (int32, 6N + nr).
        self.active_set = np.zeros(NU * n + built.nr, dtype=np.int32)
        self._n_bounds = NU * n
        self._y = np.zeros(max(built.nr, 1))  # row multiplier estimates
        self._info = np.zeros(3, dtype=np.int32)  # passes, held rows, factorisations
        dx = np.zeros((n + 1) * built.nx)
        state = (self.active_set, self._y, b.dz, dx, self._work, self._info)
        self._solve = functools.partial(
            lib.nmpc_sp_solve, *ptrs(b.x_meas, b.X, b.lbz, b.ubz, *state)
        )
        self._meas_buf, measure = bind_measurement(meas_fn, b)
        prep_args = ptrs(b.X, b.U, b.P, b.lbz, b.ubz, self.active_set, self._work)
        super().__init__(
            b,
            prepare=functools.partial(lib.nmpc_sp_prep, *prep_args),
            measure=measure,
            apply=functools.partial(lib.nmpc_sp_apply, *ptrs(b.dz, dx, b.X, b.U)),
            memory=(self.active_set, self._y, dx),
        )

    def qp_pass(self) -> int:
        """One run of the C solver from the current active set: its return flag."""
        return int(self._solve())

    def solve(self) -> bool:
        self.fresh = False
        self.status = self.qp_pass()
        if self.status == 1:
            # pass limit: a stale active set (e.g. rows left violated by earlier QPs)
            # can keep every later QP from settling; start this one again from an empty
            # set. If that also stops at the limit, its last iterate (bound-feasible,
            # cost decreased) is applied.
            self.reset()
            self.fresh = False
            self.restarted = True
            self.status = self.qp_pass()
        return self.status in (0, 1) and bool(np.isfinite(self.buffers.dz).all())

    def iterations(self) -> int | None:
        """Active-set passes of the last QP."""
        return int(self._info[0])

    def held_rows(self) -> np.ndarray:
        """Rows held at a bound or violated (their pieces of ``active_set``)."""
        return np.flatnonzero(self.active_set[self._n_bounds :])

    def _forget(self) -> None:
        """Every bound and row inactive, multipliers zero, the factorisation stale."""
        self.active_set[:] = 0
        self._y[:] = 0.0
        self._lib.nmpc_sp_invalidate(self._work.ctypes.data)
