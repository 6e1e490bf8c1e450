"""Gymnasium suite for the Kinova Jaco v2 in MuJoCo.

Importing the package registers its environments; ``ENV_IDS`` lists them.
"""

from __future__ import annotations

import os
import sys

# Headless Linux: render offscreen through EGL unless the user chose a backend.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from gymnasium.envs.registration import register, registry

#: Kinova's home pose of the six arm joints (rad).
HOME_QPOS = np.array([4.8046852, 2.92482, 1.002, 4.2031852, 1.4458, 1.3233])
HOME_QPOS.setflags(write=False)

_ENVS = {
    "JacoReach-v0": ("jaco_env.envs.reach:JacoReachEnv", 300),
    "JacoTeleop-v0": ("jaco_env.envs.teleop:JacoTeleopEnv", 400),
    "JacoSharedAutonomy-v0": ("jaco_env.envs.shared_autonomy:JacoSharedAutonomyEnv", 400),
    "JacoPickUp-v0": ("jaco_env.envs.pickup:JacoPickUpEnv", 600),
    "JacoReachPosition-v0": ("jaco_env.envs.reach:JacoReachPositionEnv", 100),
    "JacoPlace-v0": ("jaco_env.envs.place:JacoPlaceEnv", 800),
    "JacoDrink-v0": ("jaco_env.envs.drink:JacoDrinkEnv", 1200),
    "JacoDrawer-v0": ("jaco_env.envs.drawer:JacoDrawerEnv", 600),
}

#: Every environment id this package registers.
ENV_IDS: tuple[str, ...] = tuple(_ENVS)

for _env_id, (_entry_point, _steps) in _ENVS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_steps)

__all__ = ["ENV_IDS", "HOME_QPOS"]
__version__ = "0.1.0"
