"""Settings of the NMPC expert: weight modes and the build-time configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from jaco_env.checks import finite_number, integer
from jaco_env.kinematics import THESIS_JOINT_HIGH_RAD, THESIS_JOINT_LOW_RAD
from jaco_env.robot import SCENE_CAMERA
from policies.core.references import ApproachConfig
from policies.nmpc.codegen import DEFAULT_FLAGS
from policies.nmpc.ocp import MAX_OBSTACLES, NH, NHN

__all__ = ["MODE_PRESETS", "OCCLUSION_TARGETS", "QP_SOLVERS", "ModeWeights", "NMPCConfig"]

#: ``NMPCConfig.qp_solver`` choices.
QP_SOLVERS = ("auto", "condensed", "riccati")
#: ``NMPCConfig.occlusion_target`` choices.
OCCLUSION_TARGETS = ("goal", "reference")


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
        if len(stage) != NH or len(terminal) != NHN:
            raise ValueError(f"need {NH} stage and {NHN} terminal weights")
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


#: Named weight modes. The first three are the thesis values (eqs. 4.7-4.9);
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


#: Pre-grasp funnel of ``predict``: 0.12 m back along the grasp's z axis, sliding in
#: as the lateral distance from that axis falls below 0.08 m (orientation ignored).
DEFAULT_APPROACH = ApproachConfig(
    distance_m=0.12, lateral_tolerance_m=0.12 / 1.5, angle_tolerance_rad=math.inf
)


#: NMPCConfig fields that must be > 0 and >= 0 (beyond being finite).
_POSITIVE = ("ts_s", "control_dt_s", "ee_speed_max_mps", "ee_angular_speed_max_radps",
             "home_gain_per_s", "slack_penalty")  # fmt: skip
_NON_NEGATIVE = ("slack_hessian", "levenberg_marquardt", "occlusion_radius_m")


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
    """Weight mode used until ``set_mode`` is called (the tuned autonomous preset)."""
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
    joint_margin_rad: float = 0.05
    """Margin inside the model's joint ranges for the soft boxes (rad): a joint at its
    0.628 rad/s limit needs v^2 / 2a = 0.049 rad to stop under the 4 rad/s^2 rate
    limit, which binds only on the applied command, not along the prediction, so the
    box can be overrun by that much (the soak found it)."""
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
    ground_margin_m: float = 0.005
    """Margin added to ``ee_height_min_m`` inside the NMPC, so the measured height
    (servo lag, a soft constraint at its bound) stays above the envs' ground threshold,
    which is the same 0.05 m (``speed_margin`` does this for the speed limits)."""
    ground_barrier_s: float | None = 0.2
    """Time constant (s) of the ground's barrier on the applied command
    (``jaco_env.kinematics.ground_filter``: the EE may near its lowest height only
    exponentially, at this rate); None: the QP's ground rows alone. The rows hold on the
    prediction one shooting interval ahead; in the assisted pick-ups the command in
    between dipped the hand under the ground in 6 of 3,200 episodes."""
    lagging_speed_filter: bool = True
    """Scale the applied command down until its EE speed keeps the limits over every
    joint velocity between the measured ones and it
    (``jaco_env.kinematics.speed_filter_lagging``), when the caller gives them
    (``predict`` and the policies do; ``solve(qvel=...)``); False:
    the command alone. A wrist lagging behind a reversal took the EE 13 % over the
    command's speed (0.406 m/s) in 6 of 3,200 assisted pick-ups."""
    occlusion_bound: bool = True
    """Soft visual-occlusion constraint (eq. 4.4) for the frames in ``occlusion_frames``."""
    occlusion_radius_m: float = 0.03
    """Cone radius r at the target (m); the thesis code used 0.03."""
    occlusion_frames: tuple[int, ...] = (3, 5)
    """DH frames kept out of the line of sight (3 = elbow, 5 = wrist)."""
    camera_name: str = SCENE_CAMERA
    """Camera whose position (read from the model) is the default apex of the line of
    sight; a run-time parameter (``NMPCExpert.set_camera_position``)."""
    occlusion_target: str = "goal"
    """alpha of the occlusion constraint where the goal object is known (autonomous
    reaching, a revealed or predicted goal): ``"goal"``, its grasp position (thesis
    eq. 4.4 and its code: the object), or ``"reference"``, the tracking reference (the
    funnel's approach point up to ``approach.distance_m`` back). Goal-free
    teleoperation always uses the reference, the hold pose (no object is known)."""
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
    applied command is checked against the limits anyway; fewer rows make the
    condensed back end's qpOASES hot starts much cheaper while the arm accelerates."""
    speed_margin: float = 0.95
    """Factor on the EE speed limits inside the NMPC, so the measured speed (servo
    lag, linearisation) stays under the nominal limits."""
    speed_filter_margin: float = 0.9
    """Factor on the EE speed limits of the filter on the applied command (at the
    measured joints): the wrist servos lag fast command changes by up to 0.3 rad/s,
    which the soak measured as up to 7 % more EE speed than commanded."""
    obstacle_bound: bool = True
    """Soft distance rows that keep the forearm, wrist and hand out of the obstacle
    capsules (``NMPCExpert.set_obstacles``: the objects on the table); rows with no
    obstacle set are inactive."""
    obstacle_slots: int = MAX_OBSTACLES
    """Obstacle capsules the problem has room for (rows per stage: 5 arm points each)."""
    obstacle_margin_m: float = 0.01
    """Clearance added to each obstacle's radius (m)."""
    whole_arm_slots: int = 0
    """The last this many obstacle slots also keep the points that cover the rest of
    the arm out (``ocp.WHOLE_ARM_POINTS``: the upper arm, the elbow, the forearm's
    ends, the first wrist joint): for obstacles as high as the arm (the drink task's
    person, its two rows); 0: every slot keeps out the forearm's middle, the wrist and
    the hand only."""
    grasp_side_entry: bool = False
    """Let the grasp admission (``policies.nmpc.obstacles``) also take an object that
    slides into the open hand's slot from the side or from above: its axis within the
    front entry's lateral distance of the hand's y-z plane (between the thumb and the
    fingers) and along the fingers' length, whatever its offset along y. Off for the expert (its
    funnel brings the hand in from the front); on for the safety filter, so that a
    policy which drops the open hand over a cup, as the unfiltered shared-autonomy
    agents do without touching it, is not held off it."""
    approach: ApproachConfig = DEFAULT_APPROACH
    """Pre-grasp funnel of ``predict`` on a ``desired_goal``: the hand approaches the
    grasp along its z axis from up to ``distance_m`` back, so it does not sweep
    through the object it reaches (``distance_m=0`` disables it)."""
    joystick_modes: tuple[str, str, str] = ("position", "orientation", "fingers")
    """Weight modes ``predict`` uses for joystick modes 1, 2, 3 (``user_command``); the
    thesis weights by default (e.g. ``("position_fast", "orientation", "fingers")``)."""
    home_gain_per_s: float = 1.5
    """Proportional gain of the joint-space homing motion on a home request (1/s)."""
    cold_start_iterations: int = 3
    """RTI iterations at the first call or after a reset (1 afterwards)."""
    qp_solver: str = "auto"
    """QP solver of each real-time iteration: ``"riccati"`` (sparse multiple-shooting
    QP, ``policies.nmpc.riccati``; cost ~N, needs the compiled code; one L1 slack per
    constraint row), ``"condensed"`` (states eliminated, hot-started dense qpOASES,
    ``policies.nmpc.condensed``; cost ~N^3; one slack per constraint group) or
    ``"auto"`` (``"riccati"`` when compiled, else ``"condensed"``). Both solve the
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

    def _check_numbers(self) -> None:
        """Every numeric field a number of its declared kind: an integer where the
        annotation says ``int``, finite where it says ``float`` (a NaN would reach the
        generated C as a ``nan`` literal, or the closed loop as NaN commands)."""
        for f in fields(self):
            value, name = getattr(self, f.name), f"NMPCConfig.{f.name}"
            kind = str(f.type)
            if value is None and "None" in kind:
                continue
            if kind.startswith("int"):
                integer(name, value, 0)
            elif kind.startswith("float") and not isinstance(value, tuple):
                finite_number(name, value)
            elif kind.startswith(("tuple[float", "float")):
                for i, v in enumerate(value):
                    finite_number(f"{name}[{i}]", v)
        for name in _POSITIVE:
            finite_number(f"NMPCConfig.{name}", getattr(self, name), 0.0, low_inclusive=False)
        for name in _NON_NEGATIVE:
            finite_number(f"NMPCConfig.{name}", getattr(self, name), 0.0)
        finite_number("NMPCConfig.deceleration_factor", self.deceleration_factor, 0.0, 1.0,
                      low_inclusive=False)  # fmt: skip
        if self.ground_barrier_s is not None:
            finite_number("NMPCConfig.ground_barrier_s", self.ground_barrier_s, 0.0,
                          low_inclusive=False)  # fmt: skip
        if self.joint_velocity_limit_radps is not None:
            limits = np.atleast_1d(np.asarray(self.joint_velocity_limit_radps, dtype=float))
            if limits.size not in (1, 6) or not np.all(limits > 0):
                raise ValueError(
                    "NMPCConfig.joint_velocity_limit_radps must be one or six positive "
                    f"numbers, got {self.joint_velocity_limit_radps!r}"
                )

    def __post_init__(self):
        self._check_numbers()
        if self.model not in ("jacobian", "kinematic"):
            raise ValueError(f"model must be 'jacobian' or 'kinematic', got {self.model!r}")
        if self.horizon < 1:  # ts_s and control_dt_s: _POSITIVE
            raise ValueError(f"NMPCConfig.horizon must be >= 1, got {self.horizon}")
        if len(self.joint_low_rad) != 6 or len(self.joint_high_rad) != 6:
            raise ValueError("joint boxes need six entries")
        if not (self.ground_margin_m >= 0.0 and self.joint_margin_rad >= 0.0):
            raise ValueError(
                "ground_margin_m and joint_margin_rad must be >= 0, got "
                f"{self.ground_margin_m} and {self.joint_margin_rad}"
            )
        for name in ("speed_margin", "speed_filter_margin"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        if not (isinstance(self.whole_arm_slots, int) and self.whole_arm_slots >= 0):
            raise ValueError(f"whole_arm_slots must be an int >= 0, got {self.whole_arm_slots!r}")
        if self.whole_arm_slots > self.obstacle_slots:
            raise ValueError(
                f"whole_arm_slots ({self.whole_arm_slots}) exceeds obstacle_slots "
                f"({self.obstacle_slots})"
            )
        slots = self.obstacle_slots
        if isinstance(slots, bool) or not isinstance(slots, int) or not 0 <= slots <= MAX_OBSTACLES:
            raise ValueError(
                f"obstacle_slots must be an integer in [0, {MAX_OBSTACLES}], "
                f"got {self.obstacle_slots!r}"
            )
        if not (math.isfinite(self.obstacle_margin_m) and self.obstacle_margin_m >= 0.0):
            raise ValueError(f"obstacle_margin_m must be >= 0, got {self.obstacle_margin_m}")
        if len(self.joystick_modes) != 3:
            raise ValueError("joystick_modes needs three mode names (modes 1, 2, 3)")
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {QP_SOLVERS}, got {self.qp_solver!r}")
        if not isinstance(self.approach, ApproachConfig):
            raise TypeError("approach must be a policies.core.references.ApproachConfig")
        if self.occlusion_target not in OCCLUSION_TARGETS:
            raise ValueError(
                f"occlusion_target must be one of {OCCLUSION_TARGETS}, "
                f"got {self.occlusion_target!r}"
            )

    @classmethod
    def thesis(cls, **overrides) -> NMPCConfig:
        """The thesis's configuration (sections 3.3.2 and 4.5, appendix B), ``overrides``
        applied on top.

        10 Hz control with the sampling time equal to the control period (0.1 s), N =
        10; the thesis weights (``autonomous`` by default, eqs. 4.7-4.9 on the joystick
        modes); |theta_dot| <= 0.8 rad/s as in the text (the thesis's code used 0.35),
        capped by the actuators' ranges (0.628 rad/s on joints 1-3); |v_ee| <= 0.4 m/s
        and |w_ee| <= 0.8 rad/s on every stage, at the nominal limits (no margin); EE
        height >= 0.05 m; the occlusion cone of radius 0.03 m around the line of sight
        to the goal object; no joint-acceleration limit, no pre-grasp funnel, no ground
        barrier and no lag-aware speed filter on the command (the
        thesis tracks the grasp pose itself). What still differs from the thesis is
        listed in ``docs/thesis_deviations.md``.
        """
        values = {
            "horizon": 10,
            "ts_s": 0.1,
            "control_dt_s": 0.1,
            "default_mode": "autonomous",
            "joint_velocity_limit_radps": 0.8,
            "speed_rows_stages": None,
            "speed_margin": 1.0,
            "speed_filter_margin": 1.0,
            "ee_speed_max_mps": 0.4,
            "ee_angular_speed_max_radps": 0.8,
            "ee_height_min_m": 0.05,
            "ground_margin_m": 0.0,
            "joint_margin_rad": 0.0,
            "occlusion_radius_m": 0.03,
            "occlusion_target": "goal",
            "joint_accel_limit_radps2": None,
            "approach": ApproachConfig(distance_m=0.0),
            "joystick_modes": ("position", "orientation", "fingers"),
            "levenberg_marquardt": 1e-5,
            "ground_barrier_s": None,
            "lagging_speed_filter": False,
        }
        values.update(overrides)
        return cls(**values)
