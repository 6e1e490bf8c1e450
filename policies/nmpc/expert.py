"""The thesis NMPC (chapter 3.3, 4.5, appendix B) as a policy object.

``NMPCExpert.solve`` does one Gauss-Newton real-time iteration (RTI) of the problem
in ``policies.nmpc.ocp`` per call: shift the previous solution, linearise
(``QPBackend.prepare``), limit the rate of the first control, embed the measurement
and solve the QP (``QPBackend.feedback``), apply the step, and filter the command
into the joint-velocity and EE speed limits. The QP back end is picked by
``NMPCConfig.qp_solver`` (``policies.nmpc.riccati`` or ``policies.nmpc.condensed``)
and compiled with ``policies.nmpc.codegen``. ``predict`` answers the SB3 protocol on
the ``jaco_env`` dict observations (:mod:`policies.nmpc.predict`); the objects on the
table and the grasp admission are :mod:`policies.nmpc.obstacles`.
"""

from __future__ import annotations

import math
import os as _os
import time

import mujoco
import numpy as np

from jaco_env import kinematics as kin
from policies.core.homing import HOMING_EE_ANGULAR_SPEED_RADPS, HOMING_EE_SPEED_MPS, Homing
from policies.core.references import HoldReference
from policies.nmpc import ocp
from policies.nmpc.backend import QPBackend, RtiBuffers
from policies.nmpc.build import make_backend, ocp_spec, robot_limits
from policies.nmpc.command_filter import CommandFilter
from policies.nmpc.config import MODE_PRESETS, ModeWeights, NMPCConfig
from policies.nmpc.numerics import (
    finite,
    shift_matrices,
)
from policies.nmpc.obstacles import ObstacleHandling
from policies.nmpc.ocp import NU, P_LAYOUT, SLACK_GROUPS
from policies.nmpc.pickling import RebuiltOnUnpickle
from policies.nmpc.predict import SB3Predict
from policies.nmpc.record import NMPCRecord

LAGGING_FILTER = _os.environ.get("LAG", "1") == "1"
GROUND_CBF = _os.environ.get("CBF", "1") == "1"
GROUND_BARRIER_PERIODS = float(_os.environ.get("TAU", "2"))

__all__ = ["NMPCExpert", "NMPCRecord"]

#: Upper bound of the distance from the shoulder (joint 2 axis) to the tool, m.
REACH_M = kin.D2 + kin.D3 + kin.D4 + kin.D5 + kin.D6 + kin.E2
_SHOULDER_M = (0.0, 0.0, kin.D1)


def homing_velocity_change(cfg: NMPCConfig) -> float | None:
    """The homing's largest command change per call (rad/s): the config's joint
    acceleration limit over one control period (None without a limit)."""
    a = cfg.joint_accel_limit_radps2
    return None if a is None else a * cfg.control_dt_s


#: Scaled weight vectors an expert memorises (its presets; an arbitration that
#: interpolates the weights by a continuous alpha makes a new one every step).
_WEIGHT_CACHE_SIZE = 32


class NMPCExpert(RebuiltOnUnpickle, ObstacleHandling, SB3Predict):
    """The thesis NMPC as a policy: ``solve`` for joint velocities, ``predict`` for SB3.

    Args:
        config: build settings; ``NMPCConfig()`` by default.

    Attributes:
        config: the settings.
        last_record: ``NMPCRecord`` of the latest call (None before the first).
        build_info: compile-cache information (``compiled``, ``cached``, ``path``,
            ``build_s``, ``construct_s``, ``condensing``, ``qp_solver``).
        qp_solver: QP back end in use, ``"riccati"`` or ``"condensed"``.
        joint_vel_low, joint_vel_high: bounds every applied command satisfies (rad/s).
        finger_vel_limit: |finger velocity| limit of ``predict`` (rad/s).
    """

    def __init__(self, config: NMPCConfig | None = None):
        t_start = time.perf_counter()
        cfg = config if config is not None else NMPCConfig()
        self.config = cfg
        limits = robot_limits(cfg)
        self.joint_vel_low = limits.joint_vel_low
        self.joint_vel_high = limits.joint_vel_high
        self.finger_vel_limit = limits.finger_vel_limit
        self._homing = Homing(
            cfg.home_gain_per_s,
            limits.joint_vel_low,
            limits.joint_vel_high,
            limits.joint_limited,
            ee_speed_max_mps=min(
                HOMING_EE_SPEED_MPS, cfg.speed_filter_margin * cfg.ee_speed_max_mps
            ),
            ee_angular_speed_max_radps=min(
                HOMING_EE_ANGULAR_SPEED_RADPS,
                cfg.speed_filter_margin * cfg.ee_angular_speed_max_radps,
            ),
            max_velocity_change_radps=homing_velocity_change(cfg),
        )
        self._hold = HoldReference()
        self._spec = ocp_spec(cfg, limits)
        f = cfg.speed_filter_margin
        self._filter_limits = (
            f * cfg.ee_speed_max_mps if cfg.ee_speed_bound else None,
            f * cfg.ee_angular_speed_max_radps if cfg.ee_angular_speed_bound else None,
        )
        built = ocp.build(self._spec)
        self.nx, self.nz, self.nr, self.ns = built.nx, built.nz, built.nr, built.ns
        self._row_group = np.full(built.nr, -1, dtype=np.int64)  # a row's slack group
        for r, grp, _ in built.slack_entries:
            self._row_group[r] = grp
        self._buf = RtiBuffers.zeros(cfg.horizon, built.nx, built.nz)
        self._backend, info = make_backend(cfg, built, self._buf)
        self.qp_solver = self._backend.name
        self._X_tmp = np.zeros_like(self._buf.X)
        self._U_tmp = np.zeros_like(self._buf.U)
        self._rotation = np.zeros(3)  # the EE's rotation from the reference (mju_subQuat)
        self._shift = shift_matrices(cfg.horizon, cfg.control_dt_s, cfg.ts_s)
        self.set_camera_position(limits.camera_pos_m)
        self._admitted: int | None = None
        self._fingers_max = 0.0
        self.clear_obstacles()
        self._weight_cache: dict[ModeWeights, np.ndarray] = {}
        self._modes: dict[str, ModeWeights] = dict(MODE_PRESETS)
        self._mode = ""
        self.set_mode(cfg.default_mode)
        self.last_record: NMPCRecord | None = None
        self._last_command = np.zeros(NU)
        acc = cfg.joint_accel_limit_radps2
        self._du_max = None if acc is None else acc * cfg.control_dt_s
        ground_min = self._spec.ee_height_min_m  # with the margin; None: no ground
        ground = None
        if ground_min is not None and cfg.ground_barrier_s is not None:
            ground = (ground_min, cfg.ground_barrier_s)
        self._command_filter = CommandFilter(
            self._buf,
            self._filter_limits,
            ground,
            self.joint_vel_low,
            self.joint_vel_high,
            cfg.lagging_speed_filter,
            self._backend.library,
        )
        self.reset()
        info["construct_s"] = time.perf_counter() - t_start
        self.build_info = info

    def _build_from_config(self, config: NMPCConfig) -> None:
        NMPCExpert.__init__(self, config)  # pickling: rebuilt, then given the state

    @property
    def backend(self) -> QPBackend:
        """The QP back end (its interface and buffers; for tests and timing studies)."""
        return self._backend

    # -- line of sight (eq. 4.4) ------------------------------------------------------
    @property
    def camera_pos_m(self) -> np.ndarray:
        """Apex of the occlusion constraint's line of sight (3,), m, base frame (a copy)."""
        return self._buf.P[P_LAYOUT["camera"]].copy()

    def set_camera_position(self, pos_m) -> None:
        """Move the apex of the line of sight to ``pos_m`` (3,), m, in the base frame
        (e.g. a calibrated camera pose); a parameter, so it takes effect at the next
        ``solve`` without a rebuild. The default is the MJCF camera ``config.camera_name``.
        """
        self._buf.P[P_LAYOUT["camera"]] = finite("camera position", pos_m, (3,))

    def cap_ee_speed(self, v_max_mps: float | None) -> None:
        """Cap the applied command's EE linear speed at ``v_max_mps`` (m/s; under the
        configured limit) from the next ``solve`` on (not kept by ``reset`` or a pickle),
        e.g. near a face; None: the configured limit (ValueError: not positive)."""
        self._command_filter.cap_linear(v_max_mps)

    @property
    def spec(self) -> ocp.OcpSpec:
        """The formulation as built (constraints resolved against the model)."""
        return self._spec

    @property
    def parameters(self) -> np.ndarray:
        """The parameter vector of the latest call (``ocp.P_LAYOUT``; a copy)."""
        return self._buf.P.copy()

    @property
    def last_command(self) -> np.ndarray:
        """The command the joint-acceleration limit of the next call starts from (6,)."""
        return self._last_command.copy()

    def set_last_command(self, u) -> None:
        """Take ``u`` (6,), rad/s, as the command applied last (e.g. a safety filter that
        sent the proposal itself where its solution was within tolerance of it)."""
        self._last_command[:] = finite("u", u, (NU,))

    def occlusion_target(self, goal) -> np.ndarray | None:
        """alpha of eq. 4.4 for a known goal object ``goal`` (grasp pose (7,) or
        position (3,), m): its position when ``config.occlusion_target == "goal"``, else
        None (``solve`` then protects the line of sight to its tracking reference)."""
        if self.config.occlusion_target != "goal":
            return None
        return finite("goal", np.asarray(goal, dtype=float).reshape(-1)[:3], (3,))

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

    # -- warm start ----------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start: the next call starts cold, with a fresh QP solver and
        no memory of earlier calls (those of :meth:`forget_warm_start`, the speed cap
        lifted); obstacles given by :meth:`set_obstacles` stay."""
        self._cold = True
        self._command_filter.cap_linear(None)
        self._last_command[:] = 0.0
        self._hold.reset()
        self._backend.reset()
        self._forget_admission()
        if self._obstacles_observed:
            self.clear_obstacles()

    def forget_warm_start(self, joint_velocities=None, *, keep_qp: bool = True) -> None:
        """Soft reset: the next call starts cold from the measured state, with no memory
        of earlier calls (RTI guess, teleoperation hold pose, grasp admission, the objects
        of an earlier observation's ``obstacles``; obstacles given by
        :meth:`set_obstacles` stay).

        Args:
            joint_velocities: the measured joint velocities (6,), rad/s, taken as the
                last command that the joint-acceleration limit refers to; zero if None
                (as after ``reset``).
            keep_qp: keep the QP solver's warm start (its previous active set). Cheaper,
                but the next QP's answer then depends on earlier calls: the Riccati
                solver's pass limit can stop a QP started from a stale active set at
                an iterate other than the solution (up to 0.4 rad/s apart on the first
                label of a reach), and a hot-started qpOASES agrees only to its
                tolerance. False makes the next call a function of its observation
                alone (what a stateless labelling expert needs).
        """
        self._cold = True
        if not keep_qp:
            self._backend.reset()
        if joint_velocities is None:
            self._last_command[:] = 0.0
        else:
            self._last_command[:] = finite("joint_velocities", joint_velocities, (6,))
        self._hold.reset()
        self._forget_admission()  # its hysteresis is memory of earlier calls
        if self._obstacles_observed:  # so are the objects of an earlier observation
            self.clear_obstacles()

    def warm_start_from(self, record: NMPCRecord) -> None:
        """Continue from ``record`` (e.g. another expert's, with the other QP back end):
        its prediction becomes the warm start and its command the last command, so the
        next ``solve`` linearises where that expert's next call would."""
        buf = self._buf
        buf.X[:] = finite("record.states", record.states, buf.X.shape)
        buf.U[:] = finite("record.controls", record.controls, buf.U.shape)
        self._last_command[:] = finite("record.command", record.command, (NU,))
        self._cold = False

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
            if len(self._weight_cache) >= _WEIGHT_CACHE_SIZE:  # e.g. a blend's every alpha
                self._weight_cache.clear()
            self._weight_cache[weights] = cached
        return cached

    def _set_parameters(self, target_pose, twist_ref, weights: ModeWeights, obj) -> None:
        tgt = finite("target_pose", target_pose, (7,))
        tw = None if twist_ref is None else finite("twist_ref", twist_ref, (6,))
        obj = None if obj is None else finite("occlusion_target_m", obj, (3,))
        ocp.write_parameters(self._buf.P, tgt, tw, self._scaled_weights(weights), obj)

    def _shift_guess(self) -> None:
        sx, su = self._shift
        buf = self._buf
        np.matmul(sx, buf.X, out=self._X_tmp)
        buf.X[:] = self._X_tmp
        np.matmul(su, buf.U, out=self._U_tmp)
        buf.U[:] = self._U_tmp

    def _limit_rate(self) -> None:
        """Intersect the bounds of the first control with last command +- a_max dt."""
        du = self._du_max
        rel = self._last_command - self._buf.U[0]
        lo, hi = self._buf.lbz[:NU], self._buf.ubz[:NU]
        np.maximum(lo, np.minimum(rel - du, hi), out=lo)
        np.minimum(hi, np.maximum(rel + du, lo), out=hi)

    def prepare(self) -> None:
        """Preparation phase alone: shift the warm start and linearise.

        ``solve`` does it; it is public for timing studies (requires a previous
        ``solve`` for the parameters and the warm start).
        """
        self._shift_guess()
        self._backend.prepare()

    def solve(
        self,
        qpos,
        target_pose,
        twist_ref=None,
        mode: str | None = None,
        weights: ModeWeights | None = None,
        occlusion_target_m=None,
        u_ref=None,
        obstacles=None,
        fingers=None,
        qvel=None,
    ) -> np.ndarray:
        """One RTI step: joint velocities (6,) in rad/s for the measured joints.

        Args:
            qpos: measured joint angles (6,), rad.
            target_pose: target EE pose (7,) = position (m) + quaternion (w, x, y, z).
            twist_ref: reference EE twist (6,) = [linear m/s; angular rad/s] (user
                input); zero if None.
            mode: weight mode for this call only (default: the current mode).
            weights: explicit weights for this call only (overrides ``mode``).
            occlusion_target_m: the object the camera must keep seeing (3,), m, base
                frame: alpha of the occlusion constraint (eq. 4.4; the thesis code's
                object position). None: the target position, so the line of sight to
                the tracked pose is kept (e.g. the hold pose of goal-free teleoperation).
            u_ref: joint-velocity reference (6,), rad/s, of the joint-velocity residual
                (the safety filter's proposed action); zero if None.
            obstacles: an observation's ``obstacles`` rows (:meth:`observe_obstacles`)
                for this and the next calls; None keeps the latest.
            fingers: the finger joint angles (3,), rad, of the observation, for the
                grasp admission's open-hand test (``GRASP_FINGERS_OPEN_RAD``); None
                keeps the latest (open until told otherwise).
            qvel: the measured joint velocities (6,), rad/s: the command's EE speed
                filter then covers every velocity between them and the command
                (:func:`jaco_env.kinematics.speed_filter_lagging`: servos that lag);
                None: the command alone.

        Returns:
            Joint velocity command (6,), always within ``joint_vel_low/high``.

        Raises:
            ValueError: NaN/inf or badly shaped inputs.
            KeyError: unknown mode.
        """
        t0 = time.perf_counter()
        qpos = finite("qpos", qpos, (6,))
        if weights is None:
            mode_name = self._mode if mode is None else mode
            try:
                weights = self._modes[mode_name]
            except KeyError:
                raise KeyError(f"unknown mode {mode_name!r}") from None
        else:
            mode_name = "custom"
        if obstacles is not None:
            self.observe_obstacles(obstacles)
        if fingers is not None:
            f = finite("fingers", fingers, (3,))
            self._fingers_max = max(f.tolist())
        self._set_parameters(target_pose, twist_ref, weights, occlusion_target_m)
        u_slot = self._buf.P[P_LAYOUT["u_ref"]]
        if u_ref is None:
            u_slot[:] = 0.0
        else:
            u_slot[:] = finite("u_ref", u_ref, (NU,))
        buf, backend = self._buf, self._backend
        buf.qpos[:] = qpos
        self._flag_goal_obstacle(buf.P[P_LAYOUT["p_obj"]])
        t_prep = t_fb = 0.0
        if self._cold:
            backend.measure()
            buf.X[:] = buf.x_meas
            buf.U[:] = 0.0
            iterations = max(1, self.config.cold_start_iterations)
        else:
            iterations = 1
            self._shift_guess()
        ok = True
        for it in range(iterations):
            if it > 0:
                t0 = time.perf_counter()
            backend.prepare()
            if self._du_max is not None:
                self._limit_rate()
            t1 = time.perf_counter()
            ok = backend.feedback()
            t2 = time.perf_counter()
            t_prep += t1 - t0
            t_fb += t2 - t1
            if not ok:
                break
            backend.apply()
        if ok:
            u = buf.U[0].copy()
            self._command_filter.apply(u, qvel)  # first clipped to the joint speed bounds
            self._cold = False
        else:
            u = np.clip(
                self.config.deceleration_factor * self._last_command,
                self.joint_vel_low,
                self.joint_vel_high,
            )
            self._cold = True
            buf.dz[:] = 0.0
        self._last_command[:] = u
        self.last_record = self._solve_record(ok, u, mode_name, iterations, t_prep, t_fb)
        return u

    def _solve_record(self, ok, u, mode_name, iterations, t_prep, t_fb) -> NMPCRecord:
        buf = self._buf
        slack = buf.dz[NU * self.config.horizon :].tolist()
        p_ref, q_ref = buf.P[P_LAYOUT["p_ref"]], buf.P[P_LAYOUT["q_ref"]]
        pos_err = math.dist(buf.ee_pos.tolist(), p_ref.tolist())
        mujoco.mju_subQuat(self._rotation, buf.ee_quat, q_ref)
        ang_err = math.sqrt(float(self._rotation @ self._rotation))
        if not ok:
            status = "solver_failed"
        elif self._unreachable():
            status = "target_unreachable"
        elif max(slack, default=0.0) > 1e-6:
            status = "slack_active"
        else:
            status = "ok"
        return self._record(
            u,
            status=status,
            success=ok,
            rti_iterations=iterations,
            qp_status=int(self._backend.status),
            slack=dict(zip(SLACK_GROUPS, slack, strict=True)),
            preparation_s=t_prep,
            feedback_s=t_fb,
            mode=mode_name,
            pos_error_m=pos_err,
            ang_error_rad=ang_err,
            qp_restarted=self._backend.restarted,
        )

    def _record(self, u: np.ndarray, **fields) -> NMPCRecord:
        """A record of command ``u`` with the current prediction."""
        buf = self._buf
        return NMPCRecord(command=u.copy(), states=buf.X.copy(), controls=buf.U.copy(), **fields)

    def _unreachable(self) -> bool:
        x, y, z = self._buf.P[P_LAYOUT["p_ref"]].tolist()
        low = self.config.ee_height_min_m if self.config.ground_bound else None
        if low is not None and z < low - 1e-3:
            return True
        return math.dist((x, y, z), _SHOULDER_M) > REACH_M

    def ee_twist(self, joint_velocities) -> np.ndarray:
        """EE twist (6,) [m/s; rad/s] of ``joint_velocities`` (6,) at the joints of the
        last call (its measured Jacobian)."""
        return np.asarray(joint_velocities, dtype=float) @ self._buf.jac_t

    def binding_groups(self) -> tuple[str, ...] | None:
        """The constraint groups (``SLACK_GROUPS``) with a row held at its bound or
        violated at the last QP's solution, in that order; None when the QP back end
        keeps no row states (qpOASES) or the last call solved no QP."""
        rows = self._backend.held_rows()
        if rows is None or self.last_record is None or not self.last_record.success:
            return None
        groups = set(self._row_group[rows].tolist())
        return tuple(g for i, g in enumerate(SLACK_GROUPS) if i in groups)

    def qp_iterations(self) -> int | None:
        """Iterations of the latest QP: qpOASES working-set changes (reads solver
        statistics; not free) or the Riccati solver's active-set passes."""
        return self._backend.iterations()
