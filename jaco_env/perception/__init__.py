"""The thesis's eyes (sections 4.1-4.3): a simulated RealSense D435, the point cloud,
the grasp pose of Zapata-Impata et al. (2019) and the four-point camera calibration.

    from jaco_env.perception import D435Camera, calibrate, perceive_grasps

    camera = D435Camera(model)                       # on scene_camera, 640 x 480, noisy
    calibration = calibrate(model, rng)["kabsch"]    # camera_link -> robot base
    result = perceive_grasps(camera.capture(data, rng), calibration, rng=rng)
    result.goals()                                   # (n, 7) grasp goals, base frame

In the loop, ``gym.make(ID, goal_source="camera")`` shows an environment's policy the
grasps this chain perceives at each reset (:mod:`jaco_env.envs.goals`).

NumPy and SciPy only.
"""

from jaco_env.perception.calibration import (
    CALIBRATION_QPOS,
    CameraCalibration,
    ClickModel,
    calibrate,
    collect_points,
    frame_construction,
    kabsch,
)
from jaco_env.perception.camera import (
    LINK_FROM_OPTICAL,
    D435Camera,
    DepthNoise,
    Frame,
    Intrinsics,
    apply_depth_noise,
)
from jaco_env.perception.grasp import env_goal, grasp_errors
from jaco_env.perception.pipeline import (
    METHODS,
    PerceivedObject,
    PerceptionConfig,
    PerceptionResult,
    perceive_grasps,
)
from jaco_env.perception.refined import RefinedConfig
from jaco_env.perception.segmentation import SegmentationConfig, WorkVolume
from jaco_env.perception.zapata import ZapataConfig

__all__ = [
    "CALIBRATION_QPOS",
    "LINK_FROM_OPTICAL",
    "METHODS",
    "CameraCalibration",
    "ClickModel",
    "D435Camera",
    "DepthNoise",
    "Frame",
    "Intrinsics",
    "PerceivedObject",
    "PerceptionConfig",
    "PerceptionResult",
    "RefinedConfig",
    "SegmentationConfig",
    "WorkVolume",
    "ZapataConfig",
    "apply_depth_noise",
    "calibrate",
    "collect_points",
    "env_goal",
    "frame_construction",
    "grasp_errors",
    "kabsch",
    "perceive_grasps",
]
