"""The thesis NMPC (chapter 3.3, 4.5, appendix B) as a policy object.

``NMPCExpert.solve`` does one Gauss-Newton real-time iteration (RTI) of the problem
in ``policies.nmpc.ocp`` per call: shift the previous solution, linearise
(``QPBackend.prepare``), limit the rate of the first control, embed the measurement
and solve the QP (``QPBackend.feedback``), apply the step, and filter the command
into the joint-velocity and EE speed limits. The QP back end is picked by
``NMPCConfig.qp_solver`` (``policies.nmpc.riccati`` or ``policies.nmpc.condensed``)
and compiled with ``policies.nmpc.codegen``. ``predict`` answers the SB3 protocol on
the ``jaco_env`` dict observations.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np

from jaco_env import kinematics as kin
from jaco_env.obstacles import obstacle_array
from jaco_env.robot import STATE_DIM, STATE_LAYOUT
from jaco_env.users.joystick import JoystickCommand
from policies.homing import HOMING_EE_ANGULAR_SPEED_RADPS, HOMING_EE_SPEED_MPS, Homing
from policies.nmpc import ocp
from policies.nmpc.backend import QPBackend, RtiBuffers
from policies.nmpc.build import make_backend, ocp_spec, robot_limits
from policies.nmpc.config import MODE_PRESETS, ModeWeights, NMPCConfig
from policies.nmpc.numerics import finite, shift_matrices, speed_filter
from policies.nmpc.ocp import (
    INACTIVE_OBSTACLE,
    NU,
    OBSTACLE_WIDTH,
    P_LAYOUT,
    SLACK_GROUPS,
)
from policies.nmpc.record import NMPCRecord
from policies.observation import require_keys
from policies.references import HoldReference, approach_target

__all__ = ["NMPCExpert", "NMPCRecord"]

#: Upper bound of the distance from the shoulder (joint 2 axis) to the tool, m.
REACH_M = kin.D2 + kin.D3 + kin.D4 + kin.D5 + kin.D6 + kin.E2
_SHOULDER_M = (0.0, 0.0, kin.D1)
_OBS_KEYS = ("desired_goal", "user_command", "twist_ref", "finger_vel_ref", "obstacles")
#: How far (m) beyond its radius the target of a ``solve`` may lie from an obstacle's
#: axis for that obstacle to count as the object the hand goes for: the pre-grasp
#: funnel's approach point is up to 0.12 m back from the grasp.
GOAL_CAPTURE_M = 0.15
#: The grasp admission, the approach funnel of the object the hand goes for: its hand
#: rows come off only while the hand can take it. Entry: every finger joint at most
#: ``GRASP_FINGERS_OPEN_RAD`` (the hand open; the fingers close to 0.7-0.9 rad on an
#: object, to 1.35 with nothing between them), the object's axis within
#: ``GRASP_ADMIT_LATERAL_M`` of the approach line (the tool point along the EE z axis;
#: at a grasp it is 0.1-1.1 cm), widened by ``GRASP_FUNNEL_SLOPE`` per metre the
#: object lies ahead of the tool point (up to ``GRASP_FUNNEL_DEPTH_M``: a cone, so a
#: hand that points at the object from a little off its line is let in, one beside it
#: is not), and at most ``GRASP_ADMIT_BEHIND_M`` behind the tool point. An object
#: already in the hand (within ``GRASP_ADMIT_LATERAL_M`` of the line and
#: ``GRASP_IN_HAND_M`` of the tool point along it, every finger below
#: ``GRASP_FIST_RAD``) is admitted too, whatever this NMPC saw before: the user's side
#: of a blend taking over mid-grasp would otherwise push it out of the closing hand.
#: Once admitted the object stays so while its axis is within
#: ``GRASP_OPEN_KEEP_LATERAL_M`` (plus the same cone; ``GRASP_KEEP_LATERAL_M`` once
#: the fingers close) and ``GRASP_KEEP_BEHIND_M``: a hand that leaves the funnel, or
#: comes at the object sideways or as a fist, is kept out of it like out of any other.
#: Without it, a closed hand or a sideways sweep pushed the goal object over in 8-12 %
#: of the assisted pick-ups (``benchmarks.pickup``, seeds 96000-96049).
GRASP_FINGERS_OPEN_RAD = 0.5
GRASP_ADMIT_LATERAL_M = 0.035
GRASP_ADMIT_BEHIND_M = 0.03
GRASP_KEEP_LATERAL_M = 0.07
GRASP_KEEP_BEHIND_M = 0.06
GRASP_IN_HAND_M = 0.03
GRASP_OPEN_KEEP_LATERAL_M = 0.045
GRASP_FUNNEL_SLOPE = 0.5
GRASP_FUNNEL_DEPTH_M = 0.15
GRASP_FIST_RAD = 1.2


def _funnel_offsets(row: np.ndarray, ee_pos: np.ndarray, ee_quat: np.ndarray):
    """Lateral distance (m) of obstacle ``row``'s axis (at the EE's height, clamped to
    its z range) from the approach line (the EE z axis through the tool point), and how
    far (m) it lies behind the tool point along that axis."""
    c = np.array([row[0], row[1], min(max(ee_pos[2], row[2]), row[3])])
    d = c - ee_pos
    h = kin.quat_z_axis(ee_quat)
    ahead = float(d @ h)
    return float(np.linalg.norm(d - ahead * h)), -ahead


def homing_velocity_change(cfg: NMPCConfig) -> float | None:
    """The homing's largest command change per call (rad/s): the config's joint
    acceleration limit over one control period (None without a limit)."""
    a = cfg.joint_accel_limit_radps2
    return None if a is None else a * cfg.control_dt_s


class NMPCExpert:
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
        self._buf = RtiBuffers.zeros(cfg.horizon, built.nx, built.nz)
        self._backend, info = make_backend(cfg, built, self._buf)
        self.qp_solver = self._backend.name
        self._X_tmp = np.zeros_like(self._buf.X)
        self._U_tmp = np.zeros_like(self._buf.U)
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
        self._batch_memory: dict[int, tuple] = {}
        acc = cfg.joint_accel_limit_radps2
        self._du_max = None if acc is None else acc * cfg.control_dt_s
        self.reset()
        info["construct_s"] = time.perf_counter() - t_start
        self.build_info = info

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

    # -- obstacles -------------------------------------------------------------------
    @property
    def obstacle_slots(self) -> int:
        """How many obstacle capsules the problem holds (``config.obstacle_slots``, 0
        with ``obstacle_bound=False``)."""
        return self._spec.obstacles

    def set_obstacles(self, capsules, hand=None) -> None:
        """Keep the arm out of upright capsules (the objects on the table) from the next
        ``solve`` on; a parameter, no rebuild. Replaces the previous set.

        Args:
            capsules: (k, 5) array, one row per obstacle in the base frame: axis x, y
                (m), lowest and highest z of the axis (m), radius (m);
                ``config.obstacle_margin_m`` is added to the radius. ``k`` may be 0.
            hand: (k,) bools: True keeps the hand (palm, fingers, tips) out as well as
                the wrist and forearm, False only the wrist and forearm (the object the
                hand is to grasp). Default: all True.

        Raises:
            ValueError: more than ``obstacle_slots`` capsules, a wrong shape, NaN/inf,
                a negative radius or ``z_low > z_high``.
        """
        caps = np.asarray(capsules, dtype=float)
        if caps.size == 0:
            caps = caps.reshape(0, 5)
        if caps.ndim != 2 or caps.shape[1] != 5:
            raise ValueError(f"capsules must have shape (k, 5), got {caps.shape}")
        k = caps.shape[0]
        if k > self.obstacle_slots:
            raise ValueError(
                f"{k} obstacles but the NMPC has {self.obstacle_slots} obstacle slots "
                "(NMPCConfig.obstacle_slots, obstacle_bound)"
            )
        if not np.all(np.isfinite(caps)):
            raise ValueError("capsules must be finite")
        if np.any(caps[:, 4] < 0.0) or np.any(caps[:, 2] > caps[:, 3]):
            raise ValueError("capsules need radius >= 0 and z_low <= z_high")
        flags = np.ones(k) if hand is None else np.asarray(hand, dtype=bool).astype(float)
        if flags.shape != (k,):
            raise ValueError(f"hand must have shape ({k},), got {flags.shape}")
        self._observed_obstacles = np.zeros((0, 5))
        block = self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH)
        block[:] = INACTIVE_OBSTACLE
        block[:k, :4] = caps[:, :4]
        block[:k, 4] = caps[:, 4] + self.config.obstacle_margin_m
        block[:k, 5] = flags

    def clear_obstacles(self) -> None:
        """No obstacles from the next ``solve`` on."""
        self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH)[:] = INACTIVE_OBSTACLE
        self._observed_obstacles = np.zeros((0, 5))

    def observe_obstacles(self, rows) -> None:
        """Take the objects of an observation's ``obstacles`` entry
        (``jaco_env.obstacles``: rows of radius 0 are empty) as the obstacles of the
        next calls. Each ``solve`` then lets the hand close around the object it
        steers to (the capsule nearest its target, within the capsule's radius plus
        ``GOAL_CAPTURE_M``) and keeps the whole arm out of the others.

        Raises:
            ValueError: not rows of 5 (flat or (k, 5)), NaN/inf, or more objects than
                obstacle slots.
        """
        r = obstacle_array(rows)
        if not np.all(np.isfinite(r)):
            raise ValueError("obstacles must be finite")
        r = r[r[:, 4] > 0.0]
        if r.shape[0] > self.obstacle_slots:
            if self.obstacle_slots == 0:
                r = r[:0]
            else:
                raise ValueError(
                    f"{r.shape[0]} obstacles but the NMPC has {self.obstacle_slots} slots"
                )
        self._observed_obstacles = r.copy()

    def _flag_goal_obstacle(self, target_xyz: np.ndarray) -> None:
        """Write the observed obstacles: the one nearest ``target_xyz`` (if within its
        radius + ``GOAL_CAPTURE_M``) with its hand rows off while the grasp admission
        holds (``GRASP_*``; the EE pose from ``buffers.qpos``), every other one whole."""
        rows = self._observed_obstacles
        if rows.shape[0] == 0:
            self._admitted = None
            return
        d = np.hypot(rows[:, 0] - target_xyz[0], rows[:, 1] - target_xyz[1])
        i = int(np.argmin(d))
        hand = np.ones(rows.shape[0], dtype=bool)
        admitted = None
        if d[i] < rows[i, 4] + GOAL_CAPTURE_M:
            self._backend.measure()
            lateral, behind = _funnel_offsets(rows[i], self._buf.ee_pos, self._buf.ee_quat)
            cone = GRASP_FUNNEL_SLOPE * min(max(-behind, 0.0), GRASP_FUNNEL_DEPTH_M)
            if self._admitted == i:
                closing = self._fingers_max > GRASP_FINGERS_OPEN_RAD
                reach = GRASP_KEEP_LATERAL_M if closing else GRASP_OPEN_KEEP_LATERAL_M + cone
                ok = lateral <= reach and behind <= GRASP_KEEP_BEHIND_M
            else:
                in_hand = (
                    lateral <= GRASP_ADMIT_LATERAL_M
                    and abs(behind) <= GRASP_IN_HAND_M
                    and self._fingers_max < GRASP_FIST_RAD
                )
                hand_open = self._fingers_max <= GRASP_FINGERS_OPEN_RAD
                ok = in_hand or (
                    hand_open
                    and lateral <= GRASP_ADMIT_LATERAL_M + cone
                    and behind <= GRASP_ADMIT_BEHIND_M
                )
            if ok:
                admitted, hand[i] = i, False
        self._admitted = admitted
        block = self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH)
        k = rows.shape[0]
        block[:] = INACTIVE_OBSTACLE
        block[:k, :4] = rows[:, :4]
        block[:k, 4] = rows[:, 4] + self.config.obstacle_margin_m
        block[:k, 5] = hand

    def _forget_admission(self) -> None:
        """No object admitted, the hand taken as open (``GRASP_*``)."""
        self._admitted = None
        self._fingers_max = 0.0

    @property
    def grasp_admitted(self) -> int | None:
        """Index (in the observed ``obstacles`` rows) of the object the hand may take
        now (its hand rows off), or None (``GRASP_*``)."""
        return self._admitted

    @property
    def obstacles(self) -> np.ndarray:
        """The obstacle slots as set (MAX_OBSTACLES, 6): x, y, z_low, z_high, radius
        with margin, hand flag (a copy; unused slots at ``ocp.INACTIVE_OBSTACLE``)."""
        return self._buf.P[P_LAYOUT["obstacles"]].reshape(-1, OBSTACLE_WIDTH).copy()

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
        """Forget the warm start: the next call starts cold, with a fresh QP solver."""
        self._cold = True
        self._last_command[:] = 0.0
        self._hold.reset()
        self._backend.reset()
        self._forget_admission()

    def forget_warm_start(self, joint_velocities=None) -> None:
        """Soft reset: the next call starts cold from the measured state, with no memory
        of earlier calls (RTI guess, teleoperation hold pose, grasp admission), but keeps
        the QP solver, which warm-starts from its previous active set (the QP is strictly convex, so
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
            self._last_command[:] = finite("joint_velocities", joint_velocities, (6,))
        self._hold.reset()
        self._forget_admission()  # its hysteresis is memory of earlier calls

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
            self._fingers_max = float(np.max(f))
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
            np.clip(u, self.joint_vel_low, self.joint_vel_high, out=u)
            speed_filter(u, buf.jac_t, *self._filter_limits)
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
        ang_err = 2.0 * math.acos(min(abs(float(buf.ee_quat @ q_ref)), 1.0))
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

    def qp_iterations(self) -> int | None:
        """Iterations of the latest QP: qpOASES working-set changes (reads solver
        statistics; not free) or the Riccati solver's active-set passes."""
        return self._backend.iterations()

    # -- SB3 protocol ----------------------------------------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Stable-Baselines3 protocol on the ``jaco_env`` dict observations.

        Reads the joint angles and EE pose from ``observation["observation"]``
        (``STATE_LAYOUT``) and, when present:

        - ``desired_goal`` (7,): the target pose, approached through the pre-grasp
          funnel ``config.approach`` (``policies.references.approach_target``), as in
          ``JacoReach-v0``; its position is the object of the line of sight
          (:meth:`occlusion_target`);
        - ``user_command`` (16,), ``jaco_env.users.joystick.COMMAND_LAYOUT`` (as in
          ``JacoTeleop-v0`` / ``JacoSharedAutonomy-v0``): the twist is ``twist_ref``,
          the finger velocity passes through, the joystick mode selects the weight
          mode (``config.joystick_modes``) and a home request drives the joints home
          (``policies.homing.Homing``, record status ``homing``). Without
          ``desired_goal`` the target is the goal-free hold pose
          (``policies.references.HoldReference``), which is also the object of the
          line of sight (no object is known: the camera keeps seeing the hand);
        - ``twist_ref`` (6,) / ``finger_vel_ref`` (1,): optional overrides of the twist
          and finger velocity.

        Batches (leading dimension) are solved one by one, each with its own warm
        start.

        Returns:
            ``(action, state)``: action (7,) or (B, 7) float32 = 6 joint velocities +
            finger velocity; ``state`` is passed through.

        Raises:
            TypeError: not a dict observation.
            KeyError: no ``observation``, or neither ``desired_goal`` nor
                ``user_command``.
            ValueError: malformed entries (e.g. a ``user_command`` without an active
                mode).
        """
        require_keys(observation, ("observation",), "NMPCExpert.predict")
        extra = {k: observation.get(k) for k in _OBS_KEYS}
        if extra["desired_goal"] is None and extra["user_command"] is None:
            raise KeyError(
                "NMPCExpert.predict needs 'desired_goal' (a reach target) or "
                f"'user_command' (teleoperation) in the observation, got {sorted(observation)}"
            )
        robot = np.asarray(observation["observation"], dtype=float)
        if robot.ndim not in (1, 2) or robot.shape[-1] != STATE_DIM:
            raise ValueError(
                f"'observation' must have shape ({STATE_DIM},) or (B, {STATE_DIM}), "
                f"got {robot.shape}"
            )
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

    def _predict_one(self, robot, desired_goal, user_command, twist_ref, finger_vel_ref, obstacles):
        if obstacles is not None:
            self.observe_obstacles(obstacles)
        qpos = robot[STATE_LAYOUT["qpos"]]
        ee_pos, ee_quat = robot[STATE_LAYOUT["ee_pos"]], robot[STATE_LAYOUT["ee_quat"]]
        twist = finger = mode = joystick_mode = obj = None
        if user_command is not None:
            cmd = JoystickCommand.from_vector(user_command)
            if cmd.home_request:
                return self._action(self._home(qpos, robot[STATE_LAYOUT["qvel"]]), 0.0)
            twist, finger, joystick_mode = cmd.twist, cmd.finger_vel, cmd.mode
            mode = self.config.joystick_modes[int(cmd.mode) - 1]
        if twist_ref is not None:
            twist = twist_ref
        if finger_vel_ref is not None:
            finger = finger_vel_ref
        if desired_goal is not None:
            goal = finite("desired_goal", desired_goal, (7,))
            target = approach_target(ee_pos, ee_quat, goal, self.config.approach)
            obj = self.occlusion_target(goal)
        else:
            target = self._hold(ee_pos, ee_quat, joystick_mode)
        fingers = robot[STATE_LAYOUT["finger_qpos"]]
        u = self.solve(qpos, target, twist, mode=mode, occlusion_target_m=obj, fingers=fingers)
        return self._action(u, finger)

    def _home(self, qpos, qvel=None) -> np.ndarray:
        """Joint-space homing on a joystick home request (the NMPC restarts cold after),
        rate-limited from the measured joint velocities ``qvel`` when given."""
        u = self._homing.command(finite("qpos", qpos, (6,)), qvel)
        self.reset()
        self._last_command[:] = u
        self.last_record = self._record(
            u,
            status="homing",
            success=True,
            rti_iterations=0,
            qp_status=0,
            slack=dict.fromkeys(SLACK_GROUPS, 0.0),
            preparation_s=0.0,
            feedback_s=0.0,
            mode="home",
            pos_error_m=math.nan,
            ang_error_rad=math.nan,
        )
        return u

    def _action(self, u: np.ndarray, finger) -> np.ndarray:
        f = 0.0 if finger is None else float(np.asarray(finger).reshape(-1)[0])
        f = min(max(f, -self.finger_vel_limit), self.finger_vel_limit)
        return np.append(u, f).astype(np.float32)

    def _save_memory(self) -> tuple:
        buf = self._buf
        return (
            buf.X.copy(),
            buf.U.copy(),
            buf.dz.copy(),
            self._cold,
            self._last_command.copy(),
            copy.deepcopy(self._hold),
            self._backend.save(),
        )

    def _load_memory(self, index: int, reset: bool) -> None:
        mem = None if reset else self._batch_memory.get(index)
        if mem is None:
            self.reset()
            return
        buf = self._buf
        buf.X[:], buf.U[:], buf.dz[:], self._cold, last, hold, saved = mem
        self._last_command[:] = last
        self._hold = copy.deepcopy(hold)
        self._backend.load(saved)
