"""Rerun recording of perception: camera, images, obstacle boxes, target, timing, log."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import rerun as rr

from perception.boxes import Box
from perception.frame import Frame

DEPTH_DECIMATION = 4  # the depth image is logged at 1/4 resolution


class PerceptionRecorder:
    """One `RecordingStream` saved to an ``.rrd`` file; entity paths as in DESIGN.md."""

    def __init__(self, path: str | Path, application_id: str = "mobile_arm_perception") -> None:
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(path))
        self._tick = 0

    def log_frame(self, frame: Frame, world_T_camera: np.ndarray) -> None:
        """Advance the timelines and log the camera pose, intrinsics and images."""
        rec, k = self.rec, frame.intrinsics
        rec.set_time("tick", sequence=self._tick)
        rec.set_time("time", duration=float(frame.timestamp))
        self._tick += 1
        rec.log("world/camera", rr.Transform3D(translation=world_T_camera[:3, 3],
                                               mat3x3=world_T_camera[:3, :3]))
        rec.log("world/camera", rr.Pinhole(focal_length=[k.fx, k.fy],
                                           principal_point=[k.ppx, k.ppy],
                                           width=k.width, height=k.height,
                                           camera_xyz=rr.ViewCoordinates.RDF))
        ok, jpeg = cv2.imencode(".jpg", frame.color_bgr, [cv2.IMWRITE_JPEG_QUALITY, 80])
        if ok:
            rec.log("world/camera/rgb", rr.EncodedImage(contents=jpeg.tobytes(),
                                                        media_type="image/jpeg"))
        depth = np.nan_to_num(frame.depth_m[::DEPTH_DECIMATION, ::DEPTH_DECIMATION])
        rec.log("world/camera/depth", rr.DepthImage(depth.astype(np.float32), meter=1.0))

    def log_result(self, obstacles: list[Box], target: np.ndarray | None,
                   timing: dict[str, float], message: str) -> None:
        """Log the (inflated) obstacle boxes, the target, per-stage timing and a status line."""
        rec = self.rec
        if obstacles:
            rec.log("world/obstacles", rr.Boxes3D(
                centers=[b.center for b in obstacles],
                half_sizes=[b.half_sizes for b in obstacles],
                quaternions=[b.quaternion_xyzw() for b in obstacles],
                colors=[(230, 40, 40)] * len(obstacles)))
        else:
            rec.log("world/obstacles", rr.Clear(recursive=False))
        if target is not None:
            rec.log("world/target", rr.Points3D([target], colors=[(40, 200, 40)], radii=0.01))
        for stage, ms in timing.items():
            rec.log(f"timing/{stage}_ms", rr.Scalars(ms))
        if message:
            rec.log("log", rr.TextLog(message))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

