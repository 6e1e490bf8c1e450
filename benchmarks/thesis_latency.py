"""Latency of teleoperation: from a step in the user's command to 90 % of the new EE
velocity (thesis section 5.2: 200-250 ms at 10 Hz; its future work asks for a higher
control rate).

The arm rests at the Kinova home pose in MuJoCo; the NMPC runs goal-free
teleoperation (``NMPCExpert.predict`` on a joystick mode-1 ``user_command``, the hold
pose) every control period; the user's linear-velocity command steps from zero to
``speed_mps`` along a direction at a chosen phase of the control period (the joystick
is read only at the control instants, so the wait for the next one is part of the
latency). The EE velocity is read after every physics step.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from benchmarks.thesis_scenario import user_command
from jaco_env import HOME_QPOS
from jaco_env.robot import JacoRobot, load_model
from policies.nmpc import NMPCConfig, NMPCExpert

#: Directions of the command steps: forward push (-y), left push (+x), up (+z).
DIRECTIONS = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
#: Phases of the step within the control period (0 = at a control instant).
PHASES = (0.0, 0.25, 0.5, 0.75)


def command_step_latency(
    config: NMPCConfig,
    speed_mps: float = 0.1,
    directions=DIRECTIONS,
    phases=PHASES,
    settle_s: float = 0.5,
    window_s: float = 1.0,
    fraction: float = 0.9,
) -> dict:
    """Latencies (s) from command steps to ``fraction`` of the commanded EE speed.

    Args:
        config: the NMPC's configuration; its ``control_dt_s`` is the control period
            (a multiple of the physics step).
        speed_mps: commanded linear speed after the step (m/s).
        directions: unit directions of the steps (base frame).
        phases: offsets of the step after a control instant, in control periods.
        settle_s: time at rest before the step (s).
        window_s: time after the step within which the speed must be reached (s).
        fraction: share of the commanded speed that counts as reached.

    Returns:
        ``{"control_hz", "cases": [{"direction", "phase", "latency_s"}], "mean_s",
        "max_s", "min_s"}``; a case that misses the window has latency ``inf``.

    Raises:
        ValueError: the control period is not a multiple of the physics step.
    """
    model = load_model(config.scene_xml) if config.scene_xml else load_model()
    data = mujoco.MjData(model)
    robot = JacoRobot(model, data)
    expert = NMPCExpert(config)
    h = float(model.opt.timestep)
    n_sub = round(config.control_dt_s / h)
    if n_sub < 1 or abs(n_sub * h - config.control_dt_s) > 1e-9:
        raise ValueError(
            f"control_dt_s = {config.control_dt_s} s is not a multiple of the physics step {h} s"
        )
    first = math.ceil(settle_s / config.control_dt_s) * n_sub  # a control instant
    cases = []
    for direction in directions:
        d = np.asarray(direction, dtype=float)
        d /= np.linalg.norm(d)
        for phase in phases:
            i_step = first + round(phase * n_sub)
            cases.append(
                {
                    "direction": [float(c) for c in d],
                    "phase": float(phase),
                    "latency_s": _one_step(
                        model,
                        data,
                        robot,
                        expert,
                        d,
                        speed_mps,
                        i_step,
                        n_sub,
                        round(window_s / h),
                        fraction,
                    )
                    * h,
                }
            )
    lat = np.array([c["latency_s"] for c in cases])
    return {
        "control_hz": 1.0 / config.control_dt_s,
        "speed_mps": speed_mps,
        "cases": cases,
        "mean_s": float(lat.mean()),
        "max_s": float(lat.max()),
        "min_s": float(lat.min()),
    }


def _one_step(model, data, robot, expert, d, speed, i_step, n_sub, n_window, fraction) -> float:
    """Physics steps from the command step at physics step ``i_step`` to the reached
    speed (inf if not within ``n_window`` steps)."""
    mujoco.mj_resetData(model, data)
    robot.set_state(HOME_QPOS)
    expert.reset()
    twist = np.zeros(6)
    for i in range(i_step + n_window):
        if i % n_sub == 0:
            twist[:3] = d * speed if i >= i_step else 0.0
            obs = {"observation": robot.state_vector(), "user_command": user_command(twist)}
            action, _ = expert.predict(obs)
            robot.command(action[:6])
        mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        if i + 1 > i_step and float(robot.ee_twist[:3] @ d) >= fraction * speed:
            return float(i + 1 - i_step)
    return math.inf
