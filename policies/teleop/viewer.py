"""The MuJoCo viewer of a person's session: opened without its side panels on the
framed default camera, with the session's keys and the overlay.

:class:`SessionKeys` is the viewer's key callback: the help toggle, the joystick keys
(forwarded to the keyboard adapter), and the undoing of the display options the
viewer itself binds to those keys. :class:`ViewerOverlay` draws the overlay's texts
and markers (:mod:`policies.teleop.overlay`) into the viewer before each sync.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from policies.teleop.camera import apply_framing, frame_points, scene_points
from policies.teleop.overlay import draw_markers, overlay_texts, overlay_view, scene_markers

__all__ = [
    "HELP_KEYS",
    "KEY_F1",
    "KEY_SLASH",
    "SessionKeys",
    "ViewerOverlay",
    "close_viewer",
    "open_viewer",
]

#: GLFW key codes of the help toggle: F1 and the ``/`` key (``?`` with shift).
KEY_F1, KEY_SLASH = 290, 47
HELP_KEYS = frozenset((KEY_F1, KEY_SLASH))
#: ``MjvOption`` fields the viewer's letter and digit shortcuts toggle.
_OPTION_FIELDS = (
    "flags",
    "geomgroup",
    "sitegroup",
    "jointgroup",
    "tendongroup",
    "actuatorgroup",
    "flexgroup",
    "skingroup",
)
#: Width over height of the viewer window where the viewport is not known yet.
DEFAULT_ASPECT = 1.6


class SessionKeys:
    """Key callback of the session (``launch_passive(key_callback=...)``).

    F1 or ``?`` toggles the key help; every other key goes to the adapter. The viewer
    has already applied its own shortcut of a key when the callback runs, so for the
    session's keys the callback puts the watched ``MjvOption`` back as it was.

    Args:
        adapter: the keyboard adapter (anything with ``key_callback`` and ``keys``),
            or None (a gamepad session: only the help keys).
    """

    def __init__(self, adapter=None):
        self.adapter = adapter
        self.show_help = False
        """Whether the session's key help is shown."""
        self.viewer_help = False
        """Whether the viewer's own help panel is shown (it toggles on F1 too)."""
        self._opt = None
        self._saved: dict[str, np.ndarray] = {}
        forward = getattr(adapter, "key_callback", None)
        self._forward = forward
        self.keys = frozenset(getattr(adapter, "keys", ())) | HELP_KEYS
        """Key codes the session uses."""

    def watch(self, opt) -> None:
        """Remember ``opt`` (the viewer's ``MjvOption``) to restore after our keys."""
        self._opt = opt
        self._saved = {f: np.array(getattr(opt, f)) for f in _OPTION_FIELDS if hasattr(opt, f)}

    def __call__(self, keycode: int) -> None:
        """Handle one key press or auto-repeat."""
        if keycode in HELP_KEYS:
            self.show_help = not self.show_help
            if keycode == KEY_F1:
                self.viewer_help = not self.viewer_help
        elif self._forward is not None:
            self._forward(keycode)
        if self._opt is not None and keycode in self.keys:
            for name, value in self._saved.items():
                getattr(self._opt, name)[:] = value


class ViewerOverlay:
    """Draws the overlay into a viewer handle (``set_texts`` and ``user_scn``).

    ``handle.set_texts`` waits for the viewer's next frame, so a thread of its own
    sends the latest texts while the control loop goes on; the markers go into
    ``user_scn``, which the next ``handle.sync()`` copies.

    Args:
        handle: the passive viewer's handle.
        keys: the session's keys (help state).
        assist: name of the assistant, for the status block.
        device: ``keyboard`` or ``gamepad`` (which key help).
        recording: directory the episodes are recorded to, or None.
    """

    def __init__(self, handle, keys: SessionKeys, assist="none", device="keyboard", recording=None):
        self.handle, self.keys = handle, keys
        self.assist, self.device = assist, device
        self.recording = None if recording is None else str(recording)
        self._pending: list | None = None
        self._wake = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._send_texts, daemon=True)
        self._thread.start()

    def show(self, env, obs, info, record=None, episode: int = 1, outcome=None) -> None:
        """Update texts and markers for the latest step (before ``handle.sync()``)."""
        view = overlay_view(
            env,
            obs,
            info,
            record,
            episode=episode,
            outcome=outcome,
            assist=self.assist,
            recording=self.recording,
        )
        if self.handle.user_scn is not None:
            draw_markers(self.handle.user_scn, scene_markers(view))
        texts = overlay_texts(view, self.keys.show_help, self.keys.viewer_help, self.device)
        with self._wake:
            self._pending = texts
            self._wake.notify()

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the text thread (waits up to ``timeout_s`` for a send in progress)."""
        with self._wake:
            self._closed = True
            self._wake.notify()
        self._thread.join(timeout_s)

    def _send_texts(self) -> None:
        while True:
            with self._wake:
                while self._pending is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                texts, self._pending = self._pending, None
            if self.handle.is_running():
                self.handle.set_texts(texts)


def open_viewer(env, keys: SessionKeys, azimuth_deg: float = -120.0, elevation_deg: float = -45.0):
    """Open the passive viewer on ``env``'s model and data without its side panels, the
    free camera framing the arm, the table and the object spots; returns the handle."""
    import mujoco.viewer

    base = env.unwrapped
    handle = mujoco.viewer.launch_passive(
        base.model, base.data, key_callback=keys, show_left_ui=False, show_right_ui=False
    )
    keys.watch(handle.opt)
    viewport = handle.viewport
    aspect = DEFAULT_ASPECT
    if viewport is not None and viewport.height > 0 and viewport.left == 0:
        aspect = viewport.width / viewport.height
    framing = frame_points(
        scene_points(base.model), base.model.vis.global_.fovy, aspect, azimuth_deg, elevation_deg
    )
    with handle.lock():
        apply_framing(handle.cam, framing)
    return handle


def close_viewer(handle, timeout_s: float = 5.0) -> None:
    """Close the viewer and wait (up to ``timeout_s``) until its thread has let go of
    the window: exiting while it still draws would have GLFW's ``atexit`` terminate
    under it (an X error on the swap, and a process that does not exit)."""
    handle.close()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if handle.m is None:  # the viewer's objects are gone with its thread
                return
        except Exception:  # the C++ side is already destroyed
            return
        time.sleep(0.02)
