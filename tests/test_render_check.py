"""Gymnasium's ``check_env`` with its render check on, for every registered id: headless
(``MUJOCO_GL=egl``: no ``human`` window offered) and, where Xvfb is installed, under a
display with GLFW (a ``human`` window closed next to offscreen renderers)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import jaco_env  # noqa: F401

IDS = sorted(i for i in gym.registry if i.startswith("Jaco"))
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_with_the_render_check_headless(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    assert "human" not in env.unwrapped.metadata["render_modes"]  # MUJOCO_GL=egl here
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_a_human_window_with_headless_gl_is_refused_clearly():
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl"):
        gym.make("JacoReach-v0", render_mode="human")


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb (apt-get install xvfb)")
def test_check_env_with_the_render_check_under_a_display():
    """Regression: the human window's close (glfw.terminate) killed the GLFW contexts of
    the offscreen renderers, which then segfaulted when freed."""
    display = ":87"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "1024x768x24"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        time.sleep(1.0)
        script = textwrap.dedent(
            f"""
            import gymnasium as gym, jaco_env
            from gymnasium.utils.env_checker import check_env
            for env_id in {IDS!r}:
                env = gym.make(env_id, render_mode="rgb_array")
                assert "human" in env.unwrapped.metadata["render_modes"]
                check_env(env.unwrapped, skip_render_check=False)
                env.close()
                print(env_id, "ok", flush=True)
            """
        )
        env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
        env["DISPLAY"] = display
        proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=600)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout.count(" ok") == len(IDS)
    finally:
        xvfb.terminate()
        xvfb.wait()
