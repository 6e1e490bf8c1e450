"""Rendering of the envs (a mixin of :class:`jaco_env.envs.base.JacoBaseEnv`):
``rgb_array`` and ``depth_array`` through MuJoCo's ``Renderer``, ``human`` through
Gymnasium's ``MujocoRenderer`` window, and the checks of ``render_mode``."""

from __future__ import annotations

import os
import sys

import gymnasium as gym
import mujoco

#: ``MUJOCO_GL`` values of MuJoCo's headless OpenGL back ends: no ``human`` window.
HEADLESS_GL = ("egl", "osmesa")


def offered_render_modes(modes) -> list[str]:
    """The env's render modes in this process: without ``human`` under a headless
    ``MUJOCO_GL`` (a GLFW window cannot share the process with it)."""
    if os.environ.get("MUJOCO_GL", "").lower() in HEADLESS_GL:
        return [m for m in modes if m != "human"]
    return list(modes)


def check_render_mode(render_mode: str | None, modes) -> None:
    """Refuse an unknown ``render_mode``, and ``human`` where no window can open.

    Raises:
        ValueError: not one of ``modes``.
        RuntimeError: ``human`` under a headless ``MUJOCO_GL`` or without a display.
    """
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be one of {modes}, got {render_mode!r}")
    if render_mode != "human":
        return
    if os.environ.get("MUJOCO_GL", "").lower() in HEADLESS_GL:
        raise RuntimeError(
            "render_mode='human' opens a GLFW window, which cannot share a process with "
            f"MUJOCO_GL={os.environ['MUJOCO_GL']} (MuJoCo's headless OpenGL): unset "
            "MUJOCO_GL (or set it to glfw) for the window, or use 'rgb_array'"
        )
    if (
        sys.platform.startswith("linux")
        and not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY")
    ):
        raise RuntimeError(
            "render_mode='human' needs a display (DISPLAY is not set); use "
            "'rgb_array' or 'depth_array' for headless rendering"
        )


class Rendering:
    """``render`` and ``close`` of the envs (uses ``model``, ``data``, ``render_mode``,
    ``width``, ``height``, ``camera_name``, ``_renderer`` and ``goal_source``)."""

    def render(self):
        """Render per ``render_mode``: ``rgb_array`` (H, W, 3) uint8 and ``depth_array``
        (H, W) float32 in metres from ``camera_name`` (MuJoCo's ``Renderer``), ``human``
        in a MuJoCo window (Gymnasium's ``MujocoRenderer``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; nothing to render")
            return None
        if self.render_mode == "human":
            if self._renderer is None:
                from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

                self._renderer = MujocoRenderer(self.model, self.data)
            return self._renderer.render("human")
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
            if self.render_mode == "depth_array":
                self._renderer.enable_depth_rendering()
        self._renderer.update_scene(self.data, camera=self.camera_name)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            if self.render_mode == "human":
                # Gymnasium's WindowViewer.close ends with glfw.terminate(), which kills
                # every GLFW context of the process, the offscreen ones of other envs
                # included (their Renderer then segfaults when freed): free the window,
                # leave GLFW running.
                for viewer in getattr(self._renderer, "_viewers", {}).values():
                    viewer.free()
            else:
                self._renderer.close()
            self._renderer = None
        self.goal_source.close()


__all__ = ["HEADLESS_GL", "Rendering", "check_render_mode", "offered_render_modes"]
