"""The QP back-end interface of the real-time iteration.

The RTI core (``policies.nmpc.expert``) owns the guess, the parameters and the
measured joints in ``RtiBuffers``; a ``QPBackend`` is bound to those arrays once and
does the rest of one iteration: linearise (``prepare``, before the measurement),
measure, embed the measured state and solve the QP (``feedback``), and move the guess
by the QP step (``apply``). The core never asks which back end it has.
"""

from __future__ import annotations

import ctypes
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from policies.nmpc.ocp import NP, NU


@dataclass(frozen=True)
class RtiBuffers:
    """Arrays shared by the RTI core and its back end (their addresses are bound into
    the compiled calls, so they are only ever written in place)."""

    X: np.ndarray
    """State guess / prediction (N+1, nx)."""
    U: np.ndarray
    """Control guess / prediction (N, 6), rad/s."""
    P: np.ndarray
    """Parameters (``ocp.NP``,), laid out as ``ocp.P_LAYOUT``."""
    qpos: np.ndarray
    """Measured joint angles (6,), rad."""
    lbz: np.ndarray
    """Lower bounds of the QP variables z = [dU (6N); slacks] (nz,)."""
    ubz: np.ndarray
    """Upper bounds of z (nz,)."""
    dz: np.ndarray
    """QP solution z (nz,)."""
    x_meas: np.ndarray
    """Measured state (nx,)."""
    ee_pos: np.ndarray
    """EE position at the measured joints (3,), m."""
    ee_quat: np.ndarray
    """EE orientation at the measured joints (4,), w first."""
    jac_t: np.ndarray
    """Transposed EE Jacobian at the measured joints (6, 6): ``u @ jac_t`` is the twist."""

    @classmethod
    def zeros(cls, horizon: int, nx: int, nz: int) -> RtiBuffers:
        return cls(
            X=np.zeros((horizon + 1, nx)),
            U=np.zeros((horizon, NU)),
            P=np.zeros(NP),
            qpos=np.zeros(NU),
            lbz=np.zeros(nz),
            ubz=np.zeros(nz),
            dz=np.zeros(nz),
            x_meas=np.zeros(nx),
            ee_pos=np.zeros(3),
            ee_quat=np.zeros(4),
            jac_t=np.zeros((6, 6)),
        )


def ptrs(*arrays: np.ndarray) -> list[ctypes.c_void_p]:
    """Data pointers of preallocated numpy arrays, bound once into the C calls."""
    return [ctypes.c_void_p(a.ctypes.data) for a in arrays]


def bind(fn: ca.Function, args, res):
    """``(buffer, evaluate)`` of a CasADi function bound to numpy arrays (in place)."""
    buf, ev = fn.buffer()
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a.reshape(-1)))
    for i, r in enumerate(res):
        buf.set_res(i, memoryview(r.reshape(-1)))
    return buf, ev


def bind_measurement(fn: ca.Function, buffers: RtiBuffers):
    """``nmpc_meas`` bound to the buffers: qpos -> x_meas, EE pose, Jacobian."""
    b = buffers
    return bind(fn, [b.qpos], [b.x_meas, b.ee_pos, b.ee_quat, b.jac_t])


class QPBackend(ABC):
    """One QP solver of the RTI, bound to ``buffers``.

    A back end hands the base class its bound calls (compiled C or CasADi buffers on
    the shared arrays) and the arrays that carry its warm start between calls; it
    implements ``solve``, ``iterations`` and the ``_forget`` hook.

    Args:
        buffers: the arrays shared with the core.
        prepare: linearise at the guess ``(X, U)`` for the parameters ``P`` and write
            the bounds ``lbz, ubz``; needs no measurement.
        measure: ``x_meas``, the EE pose and the Jacobian from ``qpos``.
        apply: move the guess by the QP step (``X += dX``, ``U += dU``).
        memory: arrays of the back end's state between calls (``save`` / ``load``).

    Attributes:
        buffers: the arrays shared with the core.
        status: return flag of the last QP (0 = solved; the meaning of others depends
            on the solver, see ``NMPCRecord.qp_status``).
        restarted: the last ``feedback`` solved its QP again from scratch.
        fresh: the solver holds no warm start (the next QP starts cold).
    """

    name: ClassVar[str]
    #: The compiled solver library the back end calls (None: uncompiled CasADi); the
    #: core calls its command filter.
    library: ctypes.CDLL | None = None

    def __init__(
        self,
        buffers: RtiBuffers,
        *,
        prepare: Callable[[], object],
        measure: Callable[[], object],
        apply: Callable[[], object],
        memory: tuple[np.ndarray, ...],
    ):
        self.buffers = buffers
        self._prepare, self._measure, self._apply = prepare, measure, apply
        self._memory = memory
        self.status = 0
        self.restarted = False
        self.fresh = True

    def prepare(self) -> None:
        """Linearise (the RTI preparation, before the measurement)."""
        self._prepare()

    def measure(self) -> None:
        """The measured state, EE pose and Jacobian."""
        self._measure()

    def embed(self) -> None:
        """``measure`` and embed the measured state into the prepared QP (here: the
        solver embeds it itself)."""
        self._measure()

    def apply(self) -> None:
        """Move the guess by the QP step."""
        self._apply()

    def save(self) -> tuple:
        """Copy of the back end's memory between calls (batched ``predict``)."""
        return tuple(a.copy() for a in self._memory)

    def load(self, saved: tuple) -> None:
        """Restore a ``save``."""
        for a, value in zip(self._memory, saved, strict=True):
            a[:] = value

    @abstractmethod
    def solve(self) -> bool:
        """Solve the embedded QP into ``dz`` (warm-started unless ``fresh``), set
        ``status``; True if the step can be applied."""

    @abstractmethod
    def iterations(self) -> int | None:
        """Iterations of the last QP, when the solver reports them."""

    def held_rows(self) -> np.ndarray | None:
        """Indices of the constraint rows held at a bound or violated at the last QP's
        solution, when the solver keeps row states (None: it does not say)."""
        return None

    @abstractmethod
    def _forget(self) -> None:
        """Drop the warm start (``reset`` hook)."""

    def reset(self) -> None:
        """Forget the warm start, so that the next QP starts cold (no-op if ``fresh``)."""
        if not self.fresh:
            self._forget()
            self.fresh = True

    def feedback(self) -> bool:
        """Embed the measurement and solve the QP. A failed warm-started QP is solved
        once more from scratch, so a failure never persists; the solver is reset after
        any failure."""
        self.embed()
        self.restarted = False
        was_fresh = self.fresh
        if self.solve():
            return True
        self.reset()  # never warm-start from a failed QP
        if was_fresh:
            return False
        self.restarted = True
        if self.solve():
            return True
        self.reset()
        return False
