"""The soak's resource figures: the memory in use over the campaign, and open file
descriptors and live renderers across rendering env creations
(``benchmarks.soak`` runs them)."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import gc
import math
import os
import time

import gymnasium as gym

import jaco_env


def rss_mb() -> float:
    """Resident set size of this process (MiB), from /proc/self/status."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


@functools.cache
def _libc_malloc_trim():
    """glibc's ``malloc_trim``, looked up once (``find_library`` runs ``ldconfig``), or
    None where there is none."""
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return None


def _malloc_trim() -> bool:
    """Hand the memory the C allocator keeps after ``free`` back to the system (glibc's
    ``malloc_trim(0)``); False where there is none."""
    trim = _libc_malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True


def memory_sample() -> tuple[float, float]:
    """(RSS, RSS after a garbage collection and ``malloc_trim``) in MiB: the second is
    the memory in use (glibc keeps freed blocks of the envs' models and the solvers'
    work arrays, and its RSS drifts up by fragmentation; that is not a leak)."""
    raw = rss_mb()
    gc.collect()
    _malloc_trim()
    return raw, rss_mb()


def _live_renderers() -> int:
    """Live ``mujoco.Renderer`` objects and GL contexts in this process."""
    import mujoco

    kinds = {mujoco.Renderer}
    if hasattr(mujoco, "egl"):
        kinds.add(mujoco.egl.GLContext)
    return sum(type(o) in kinds for o in gc.get_objects())


def creations(args) -> dict:
    """``args.env_creations`` rgb_array envs, each reset, rendered once and closed (the
    ids in turn); open descriptors and live renderers after a warm-up of 10, and at
    the end."""
    fds = lambda: len(os.listdir("/proc/self/fd"))  # noqa: E731
    warm = min(10, args.env_creations // 5)
    t0, done, figures = time.perf_counter(), 0, {}
    try:
        while done < args.env_creations and time.perf_counter() - t0 < 60.0 * args.creation_minutes:
            env = gym.make(
                jaco_env.ENV_IDS[done % 3], render_mode="rgb_array", width=160, height=120
            )
            env.reset(seed=done)
            frame = env.render()
            env.close()
            done += 1
            if done == warm:
                gc.collect()
                figures.update(
                    fds_warm=fds(), renderers_warm=_live_renderers(), rss_warm_mb=rss_mb()
                )
            if frame is None or frame.shape != (120, 160, 3):
                raise RuntimeError(f"render gave {None if frame is None else frame.shape}")
    except Exception as exc:  # e.g. no EGL on this machine
        figures["error"] = f"{type(exc).__name__}: {exc}"
    gc.collect()
    figures.update(created=done, wall_s=time.perf_counter() - t0, fds_end=fds())
    figures.update(renderers_end=_live_renderers(), rss_end_mb=rss_mb())
    figures["fd_leak"] = figures["fds_end"] - figures.get("fds_warm", figures["fds_end"])
    return figures


__all__ = ["creations", "memory_sample", "rss_mb"]
