"""RGB-D perception: sources, colour segmentation, obstacle boxes in the world frame.

    from perception import Frame, Intrinsics, detect
    det = detect(Frame(color_bgr, depth_m, Intrinsics(fx, fy, ppx, ppy, w, h)), world_T_camera)
"""

from perception.boxes import Box
from perception.config import PerceptionConfig, load_config
from perception.frame import Frame, Intrinsics, Status
from perception.loop import PerceptionLoop
from perception.obstacle_map import ObstacleMap
from perception.pipeline import Detection, Detector, detect
from perception.sources import FileSource, save_frames
from perception.synthetic import NoiseModel, Scene, SceneObject, SyntheticSource, render

__all__ = [
    "Box",
    "Detection",
    "Detector",
    "FileSource",
    "Frame",
    "Intrinsics",
    "NoiseModel",
    "ObstacleMap",
    "PerceptionConfig",
    "PerceptionLoop",
    "Scene",
    "SceneObject",
    "Status",
    "SyntheticSource",
    "detect",
    "load_config",
    "render",
    "save_frames",
]
