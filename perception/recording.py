"""Rerun logging of perception into a stream it is given (the runtime's `Recorder` owns it).

Entity paths (README "Recordings", via `mobile_arm.rerun_log`): ``world/camera`` (pose and
pinhole), ``world/camera/rgb``, ``world/camera/depth``, ``world/camera/mask`` (class ids of
`mobile_arm.rerun_log.MASK_CLASSES`: 0 background, 1 obstacle, 2 target; the recorder logs its
annotation context), ``world/obstacles`` (the map's boxes), ``world/target``, and for the
synthetic source the ground truth beside them: ``world/truth/obstacles``, ``world/truth/target``;
``timing/<stage>_ms``, ``log``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from mobile_arm import rerun_log
from mobile_arm.box import Box
from perception.config import PerceptionConfig
from perception.frame import Frame
from perception.segmentation import color_mask, open_mask, to_hsv

TRUTH_COLOR = (200, 200, 200)  # ground-truth boxes: light grey beside the red detections
OBSTACLE_ID, TARGET_ID = 1, 2  # class ids of the mask (rerun_log.MASK_CLASSES)


def class_mask(color_bgr: np.ndarray, config: PerceptionConfig) -> np.ndarray:
    """(H, W) uint8 class ids of a BGR image as the pipeline segments it (HSV ranges and
    morphological opening of the config): obstacle colours 1, the target colour 2."""
    hsv = to_hsv(color_bgr)
    mask = np.zeros(hsv.shape[:2], np.uint8)
    for name in config.obstacle_colors:
        m = open_mask(color_mask(hsv, config.colors.ranges(name)), config.morph_kernel)
        mask[m > 0] = OBSTACLE_ID
    m = open_mask(color_mask(hsv, config.colors.ranges(config.target_color)), config.morph_kernel)
    mask[m > 0] = TARGET_ID
    return mask


def log_frame(stream: Any, frame: Frame, world_T_camera: np.ndarray,
              mask: np.ndarray | None = None, *, depth_decimation: int = 4,
              jpeg_quality: int = 80) -> None:
    """The camera pose (4, 4), its pinhole, colour (JPEG), decimated depth and the class
    `mask` (H, W) if given, at the stream's current time."""
    k = frame.intrinsics
    rerun_log.log_camera_pose(stream, world_T_camera, (k.fx, k.fy, k.ppx, k.ppy, k.width,
                                                       k.height), depth_decimation)
    rerun_log.log_camera_images(stream, frame.color_bgr, frame.depth_m, mask, depth_decimation,
                                jpeg_quality)


def log_detection(stream: Any, obstacles: Sequence[Box], target: np.ndarray | None,
                  truth: tuple[Sequence[Box], Sequence[Box]] | None = None,
                  timing: dict[str, float] | None = None, message: str = "") -> None:
    """Obstacle boxes, the target point (3,), and — from a synthetic source — the ground truth
    (obstacle boxes, target boxes) beside them; per-stage `timing` (ms) and a `message` line."""
    rerun_log.log_boxes(stream, list(obstacles), "world/obstacles")
    if target is not None:
        rerun_log.log_points(stream, "world/target", np.asarray(target)[None],
                             rerun_log.TARGET_COLOR, 0.01)
    if truth is not None:
        rerun_log.log_boxes(stream, list(truth[0]), "world/truth/obstacles", TRUTH_COLOR)
        rerun_log.log_boxes(stream, list(truth[1]), "world/truth/target", TRUTH_COLOR)
    for stage, ms in (timing or {}).items():
        stream.log(f"timing/{stage}_ms", rr.Scalars(ms))
    if message:
        rerun_log.log_text(stream, message)


def ground_truth(frame: Frame, config: PerceptionConfig) -> tuple[list[Box], list[Box]] | None:
    """(obstacle boxes, target boxes) of a synthetic frame's scene; None for real frames."""
    truth = frame.truth
    if truth is None:
        return None
    scene = truth.scene
    obstacles = [b for name in config.obstacle_colors for b in scene.boxes(name)]
    return obstacles, scene.boxes(config.target_color)
