"""What the viewer shows over the scene while a person drives: texts (joystick mode,
stick and buttons, goal, time, outcome, the assistant's alpha and belief, key help)
and marker geoms (the candidate grasp poses, the goal in green, the stick's command).

Everything here is a plain function of an :class:`OverlayView` (gathered from the env,
the user's command and the assistant's step record by :func:`overlay_view`), so it is
tested without a display; only :func:`draw_markers` touches a MuJoCo scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from jaco_env.kinematics import quat_z_axis
from jaco_env.robot import STATE_LAYOUT
from jaco_env.users.adapters import KEYBOARD_HELP
from jaco_env.users.joystick import JoystickCommand, JoystickConfig, Mode

__all__ = [
    "HELP_FOOTER",
    "MODE_NAMES",
    "Marker",
    "OverlayView",
    "candidate_colour",
    "draw_markers",
    "help_text",
    "outcome_of",
    "overlay_texts",
    "overlay_view",
    "safety_line",
    "scene_markers",
    "status_lines",
]

#: Joystick modes as the overlay names them.
MODE_NAMES = {Mode.POSITION: "linear", Mode.ORIENTATION: "angular", Mode.FINGERS: "fingers"}
#: Last lines of the key help: the viewer's own mouse controls.
HELP_FOOTER: tuple[tuple[str, str], ...] = (
    ("? or F1", "show / hide this help"),
    ("Mouse", "left drag turns, right drag moves, wheel zooms the view"),
    ("Window", "close it to stop"),
)
#: Marker colours (RGBA): the person's goal, the other candidates, the assistant's
#: guess when it is another candidate, the stick's linear and angular command.
GOAL_RGBA = (0.1, 0.85, 0.25, 0.55)
CANDIDATE_RGBA = (0.92, 0.92, 0.97, 0.35)
GUESS_RGBA = (1.0, 0.55, 0.1, 0.5)
LINEAR_RGBA = (0.2, 0.6, 1.0, 0.9)
ANGULAR_RGBA = (0.85, 0.3, 0.9, 0.9)
#: Length of the approach arrow drawn into each grasp pose (m).
APPROACH_ARROW_M = 0.15
#: Length of the stick arrow at full deflection (m).
STICK_ARROW_M = 0.12
#: Radius (m) of the disc drawn on the table around each candidate object.
DISC_RADIUS_M = 0.075
#: Height (m) of the pins above the candidates, over the tallest object (0.27 m).
PIN_HEIGHT_M = 0.34

_FONT = int(mujoco.mjtFont.mjFONT_NORMAL)
_GRID = mujoco.mjtGridPos


@dataclass(frozen=True)
class OverlayView:
    """The state the overlay shows, gathered at one step."""

    command: JoystickCommand
    """The user's command in the latest observation."""
    time_s: float
    """Time into the episode (s)."""
    limit_s: float | None
    """Episode time limit (s), or None."""
    episode: int
    """Episode number, from 1."""
    objects: tuple[str, ...]
    """Names of the candidate objects, in the order of ``goals``."""
    goals: np.ndarray
    """Candidate grasp poses (n, 7): position (m) and quaternion (w first)."""
    goal_index: int
    """Index of the person's goal among the candidates."""
    ee_pos: np.ndarray
    """EE position (3,), m."""
    tolerance_m: float
    """Position tolerance of a reach (m): the radius of the goal markers."""
    outcome: str | None = None
    """``success``, ``wrong goal`` or ``time out`` once the episode ended, else None."""
    assist: str = "none"
    """Name of the assistant (``none``: the reference teleoperation)."""
    alpha: float | None = None
    """The user's share of the latest step (assistant only)."""
    belief: np.ndarray | None = None
    """The assistant's belief over the candidates (n,), or None."""
    predicted_goal: int | None = None
    """The assistant's most likely candidate, or None."""
    recording: str | None = None
    """Directory the episodes are recorded to, or None."""
    safety: dict | None = None
    """The safety filter's record of the step (``info["safety_filter"]``), or None when
    the session runs without the filter."""


def outcome_of(info: dict, terminated: bool, truncated: bool) -> str | None:
    """``success``, ``wrong goal``, ``time out`` for a finished step, else None."""
    if not (terminated or truncated):
        return None
    if info.get("is_success"):
        return "success"
    return "wrong goal" if info.get("is_wrong_goal") else "time out"


def overlay_view(
    env,
    obs: dict,
    info: dict,
    record=None,
    *,
    episode: int = 1,
    outcome: str | None = None,
    assist: str = "none",
    recording: str | None = None,
) -> OverlayView:
    """Gather the overlay's state from a teleoperation env, its latest observation and
    ``info``, and the assistant's :class:`policies.blending.StepRecord` (or None)."""
    base = env.unwrapped
    goals = np.asarray(obs["candidate_goals"], dtype=float).reshape(base.n_goals, 7)
    steps = getattr(env.spec, "max_episode_steps", None) if env.spec is not None else None
    return OverlayView(
        command=JoystickCommand.from_vector(obs["user_command"]),
        time_s=float(info.get("time_s", 0.0)),
        limit_s=None if steps is None else steps * base.control_dt,
        episode=int(episode),
        objects=tuple(base.objects),
        goals=goals,
        goal_index=int(info["true_goal_index"]),
        ee_pos=np.asarray(obs["observation"][STATE_LAYOUT["ee_pos"]], dtype=float),
        tolerance_m=float(base.success_position_m),
        outcome=outcome,
        assist=assist,
        alpha=None if record is None else float(record.alpha),
        belief=None if record is None else np.asarray(record.belief, dtype=float),
        predicted_goal=None if record is None else int(record.predicted_goal),
        recording=recording,
        safety=info.get("safety_filter"),
    )


def safety_line(safety: dict | None) -> str:
    """The safety filter's row: off, passed, or what it corrected and why."""
    if safety is None:
        return "OFF (--no-safety-filter)"
    if not safety["intervened"]:
        return "on, your command passes"
    active = ", ".join(safety["active"]) or "a constraint"
    note = "   (soft fallback)" if safety.get("soft_fallback") else ""
    return f"CORRECTED {safety['change_radps']:.2f} rad/s: {active}{note}"


def _status(view: OverlayView) -> str:
    if view.outcome == "success":
        return f"SUCCESS in {view.time_s:.1f} s"
    if view.outcome == "wrong goal":
        return "WRONG GOAL: reached another object"
    if view.outcome == "time out":
        return "TIME OUT"
    return "going home (wait)" if view.command.home_request else "driving"


def _belief_line(view: OverlayView) -> str:
    assert view.belief is not None
    order = np.argsort(-view.belief)
    return "  ".join(f"{view.objects[i]} {100 * view.belief[i]:.0f}%" for i in order)


def status_lines(view: OverlayView) -> list[tuple[str, str]]:
    """(label, value) rows of the status block: mode, stick, buttons, goal, time,
    outcome, then the assistant's rows when one is on."""
    cmd = view.command
    left, forward, twist = (float(a) for a in cmd.axes)
    mode = Mode(cmd.mode)
    time = f"{view.time_s:.1f} s" + ("" if view.limit_s is None else f" of {view.limit_s:g} s")
    rows = [
        ("Mode", f"{int(mode)} {MODE_NAMES[mode]}   (1 linear, 2 angular, 3 fingers)"),
        ("Stick", f"forward {forward:+.2f}  left {left:+.2f}  twist {twist:+.2f}"),
        (
            "Buttons",
            f"left {'ON' if cmd.buttons[0] else '-'}   right {'ON' if cmd.buttons[1] else '-'}",
        ),
        ("Goal", f"{view.objects[view.goal_index]} (green marker)"),
        ("Time", f"{time}   episode {view.episode}"),
        ("Status", _status(view)),
        ("Safety", safety_line(view.safety)),
    ]
    if view.assist != "none":
        rows.append(("Assistant", view.assist))
        if view.alpha is not None:
            rows.append(("alpha", f"{view.alpha:.2f} (your share)"))
        if view.belief is not None and len(view.belief):
            rows.append(("Belief", _belief_line(view)))
    return rows


_GAMEPAD_HELP: tuple[tuple[str, str], ...] = (
    ("Stick", "forward, left, twist"),
    ("Left button", "mode 1 <-> 3 (fingers)"),
    ("Right button", "mode 1 <-> 2 (orientation)"),
    ("Both", "home"),
)


def help_text(device: str = "keyboard") -> tuple[str, str]:
    """The key help as (keys column, meaning column)."""
    rows = (KEYBOARD_HELP if device == "keyboard" else _GAMEPAD_HELP) + HELP_FOOTER
    return "\n".join(k for k, _ in rows), "\n".join(v for _, v in rows)


def overlay_texts(
    view: OverlayView, show_help: bool = False, viewer_help: bool = False, device: str = "keyboard"
) -> list[tuple[int, int, str, str]]:
    """The texts for ``handle.set_texts``: ``(font, grid position, left, right)``.

    The status block sits top left, or top right while the viewer's own help (F1)
    covers the top left; the key help, when shown, bottom right; a hint line bottom
    left.
    """
    rows = status_lines(view)
    status_pos = _GRID.mjGRID_TOPRIGHT if viewer_help else _GRID.mjGRID_TOPLEFT
    texts = [(_FONT, int(status_pos), "\n".join(r[0] for r in rows), "\n".join(r[1] for r in rows))]
    hint = "? or F1: keys" + ("" if view.recording is None else f"   recording to {view.recording}")
    texts.append((_FONT, int(_GRID.mjGRID_BOTTOMLEFT), hint, ""))
    if show_help:
        keys, meaning = help_text(device)
        texts.append((_FONT, int(_GRID.mjGRID_BOTTOMRIGHT), keys, meaning))
    return texts


@dataclass(frozen=True)
class Marker:
    """One decorative geom for ``handle.user_scn``."""

    kind: str
    """``sphere`` (radius ``size``), ``disc`` (a flat cylinder of radius ``size``),
    ``arrow`` (shaft width ``size``, from ``pos`` to ``to``) or ``stem`` (a thin
    capsule of radius ``size`` from ``pos`` to ``to``)."""
    pos: tuple[float, float, float]
    """Centre of a sphere or disc, or start of an arrow (m)."""
    size: float
    """Radius or shaft width (m)."""
    rgba: tuple[float, float, float, float]
    """Colour and opacity."""
    to: tuple[float, float, float] | None = None
    """End of an arrow (m)."""
    label: str = ""
    """Text drawn at the geom."""


def _vec(v) -> tuple[float, float, float]:
    return tuple(float(x) for x in v)


def candidate_colour(view: OverlayView, i: int) -> tuple[float, float, float, float]:
    """Marker colour of candidate ``i``: green for the person's goal, orange for the
    assistant's guess when it is another candidate, pale for the rest."""
    if i == view.goal_index:
        return GOAL_RGBA
    return GUESS_RGBA if view.predicted_goal == i else CANDIDATE_RGBA


def scene_markers(view: OverlayView) -> list[Marker]:
    """Markers of the candidates and the stick.

    Each candidate gets a disc on the table around it, an arrow along its grasp's
    approach direction ending at the grasp point, and a ball on a stem above it
    labelled with its name (and the assistant's belief), larger for the person's goal.
    The stick's command in mode 1 (linear velocity) or 2 (rotation axis) is an arrow
    from the EE.
    """
    out: list[Marker] = []
    for i, goal in enumerate(view.goals):
        rgba = candidate_colour(view, i)
        is_goal = i == view.goal_index
        pos = np.asarray(goal[:3], dtype=float)
        label = ("GOAL " if is_goal else "") + view.objects[i]
        if view.belief is not None and i < len(view.belief):
            label += f" {100 * view.belief[i]:.0f}%"
        out.append(Marker("disc", (float(pos[0]), float(pos[1]), 0.002), DISC_RADIUS_M, rgba))
        tail = pos - APPROACH_ARROW_M * quat_z_axis(goal[3:7])
        out.append(Marker("arrow", _vec(tail), 0.008, rgba, to=_vec(pos)))
        pin = (float(pos[0]), float(pos[1]), PIN_HEIGHT_M)
        base = (pin[0], pin[1], 0.0)
        out.append(Marker("stem", base, 0.002, (*rgba[:3], 0.3), to=pin))
        out.append(Marker("sphere", pin, 0.02 if is_goal else 0.012, rgba, label=label))
    cmd, scale = view.command, JoystickConfig().twist_scale()
    mode = Mode(cmd.mode)
    if mode in (Mode.POSITION, Mode.ORIENTATION) and not cmd.home_request:
        part = slice(0, 3) if mode == Mode.POSITION else slice(3, 6)
        v = np.asarray(cmd.twist[part], dtype=float) / scale[part]
        if np.linalg.norm(v) > 1e-6:
            rgba = LINEAR_RGBA if mode == Mode.POSITION else ANGULAR_RGBA
            tip = view.ee_pos + STICK_ARROW_M * v
            out.append(Marker("arrow", _vec(view.ee_pos), 0.01, rgba, to=_vec(tip)))
    return out


def draw_markers(scn: mujoco.MjvScene, markers: list[Marker]) -> None:
    """Replace the geoms of ``scn`` (the viewer's ``user_scn``) with ``markers``."""
    scn.ngeom = 0
    eye = np.eye(3).ravel()
    for m in markers[: scn.maxgeom]:
        geom = scn.geoms[scn.ngeom]
        rgba = np.asarray(m.rgba, dtype=np.float32)
        if m.kind in ("sphere", "disc"):
            kind = (
                mujoco.mjtGeom.mjGEOM_SPHERE
                if m.kind == "sphere"
                else mujoco.mjtGeom.mjGEOM_CYLINDER
            )
            size = np.array([m.size, m.size, m.size if m.kind == "sphere" else 0.002])
            mujoco.mjv_initGeom(geom, kind, size, np.asarray(m.pos), eye, rgba)
        else:
            kind = (
                mujoco.mjtGeom.mjGEOM_ARROW if m.kind == "arrow" else mujoco.mjtGeom.mjGEOM_CAPSULE
            )
            mujoco.mjv_initGeom(geom, kind, np.zeros(3), np.zeros(3), eye, rgba)
            mujoco.mjv_connector(geom, kind, m.size, np.asarray(m.pos), np.asarray(m.to))
        geom.label = m.label
        scn.ngeom += 1
