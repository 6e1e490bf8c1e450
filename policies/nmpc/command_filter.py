"""The NMPC's last filters on its applied command.

The QP holds the EE speed rows on its linearisation and the ground rows one shooting
interval ahead; the command sent to the servos is filtered once more, in place: the EE
speed limits (over every velocity between the measured joint velocities and the
command when they are given: servos that lag,
:func:`jaco_env.kinematics.speed_filter_lagging`), the ground's barrier
(:func:`jaco_env.kinematics.ground_filter`), the speed limits again and the joint
speed bounds (which also clip the command first). The chain runs compiled
(``c/filters.c``, part of the solver library) when the solver is, and as the Python
functions otherwise; the two agree to rounding (``tests/test_command_filters.py``).
"""

from __future__ import annotations

import ctypes
import functools
import math

import numpy as np

from jaco_env.kinematics import ground_filter, speed_filter, speed_filter_lagging
from policies.nmpc.backend import RtiBuffers, ptrs
from policies.nmpc.numerics import finite
from policies.nmpc.ocp import NU


class CommandFilter:
    """The applied command's filters of one expert, on its measured Jacobian and EE
    height (``buffers.jac_t``, ``buffers.ee_pos``).

    Args:
        buffers: the expert's RTI buffers.
        limits: EE linear (m/s) and angular (rad/s) speed limits (None: none), with
            the expert's margin.
        ground: (lowest EE height m, barrier time constant s), or None: no barrier.
        joint_vel_low, joint_vel_high: the joint speed bounds (6,), rad/s: the
            command is clipped to them first, and again after the barrier.
        lagging: cover the velocities between the measured ones and the command when
            :meth:`apply` is given them (``NMPCConfig.lagging_speed_filter``).
        library: the compiled solver library (None: the Python chain).
    """

    def __init__(
        self,
        buffers: RtiBuffers,
        limits: tuple[float | None, float | None],
        ground: tuple[float, float] | None,
        joint_vel_low,
        joint_vel_high,
        lagging: bool,
        library: ctypes.CDLL | None = None,
    ):
        self._buf, self.limits, self.ground, self.lagging = buffers, limits, ground, lagging
        self._low = np.array(joint_vel_low, dtype=float)
        self._high = np.array(joint_vel_high, dtype=float)
        self._u, self._qvel = np.zeros(NU), np.zeros(NU)
        v_max, w_max = (math.inf if x is None else x for x in limits)
        self._nominal = limits
        z_min, tau = ground if ground is not None else (0.0, 1.0)
        self._cfg = np.array([v_max, w_max, 0.0, float(ground is not None), z_min, tau])
        self._compiled = None
        if library is not None:
            fn = library.nmpc_command_filter
            fn.restype, fn.argtypes = None, [ctypes.c_void_p] * 7
            arrays = (self._u, self._qvel, buffers.jac_t, buffers.ee_pos, self._cfg)
            self._compiled = functools.partial(fn, *ptrs(*arrays, self._low, self._high))

    def cap_linear(self, v_max: float | None) -> None:
        """Cap the EE linear speed limit at ``v_max`` (m/s) under the nominal one, from
        the next :meth:`apply` on (both chains); None: the nominal limit again.

        Raises:
            ValueError: ``v_max`` not a positive number.
        """
        nominal = self._nominal[0]
        if v_max is None:
            linear = nominal
        else:
            if not (isinstance(v_max, (int, float)) and math.isfinite(v_max) and v_max > 0):
                raise ValueError(f"the EE speed cap must be a positive number (m/s), got {v_max!r}")
            linear = float(v_max) if nominal is None else min(float(v_max), nominal)
        self.limits = (linear, self.limits[1])
        self._cfg[0] = math.inf if linear is None else linear

    @property
    def compiled(self) -> bool:
        """Whether the chain runs as C."""
        return self._compiled is not None

    def apply(self, u: np.ndarray, qvel=None, *, python: bool = False) -> None:
        """Filter the command ``u`` (6,) in place, first clipped to the joint speed
        bounds; ``qvel`` (6,): the measured joint velocities (None: the command alone);
        ``python``: the Python chain even when compiled (the tests' reference).

        Raises:
            ValueError: ``qvel`` not 6 finite values.
        """
        lagging = qvel is not None and self.lagging
        if lagging:
            qvel = finite("qvel", qvel, (NU,))
        if self._compiled is not None and not python:
            if lagging:
                self._qvel[:] = qvel
            self._cfg[2] = float(lagging)
            self._u[:] = u
            self._compiled()
            u[:] = self._u
            return
        jac_t = self._buf.jac_t
        np.clip(u, self._low, self._high, out=u)
        if lagging:
            speed_filter_lagging(u, qvel, jac_t, *self.limits)
        else:
            speed_filter(u, jac_t, *self.limits)
        if self.ground is not None:
            ground_filter(u, float(self._buf.ee_pos[2]), jac_t, *self.ground)
            speed_filter(u, jac_t, *self.limits)
            np.clip(u, self._low, self._high, out=u)


__all__ = ["CommandFilter"]
