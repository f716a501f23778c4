"""The RGB-D frame every source delivers, its camera intrinsics, and pipeline status codes."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from perception.synthetic import GroundTruth

#: Distortion models, named as librealsense's ``rs2_distortion``.
DISTORTION_MODELS = ("none", "brown_conrady", "inverse_brown_conrady")


class Status(enum.StrEnum):
    """Outcome of one perception step; anything but OK means the result can't be trusted."""

    OK = "ok"
    NO_DEPTH = "no_depth"  # the depth image holds no valid pixel
    NAN_DEPTH = "nan_depth"  # non-finite depth values (treated as holes)
    BAD_FRAME = "bad_frame"  # wrong shapes, dtypes or intrinsics
    BAD_POSE = "bad_pose"  # world_T_camera is not a finite rigid transform
    NO_FRAME = "no_frame"  # the source delivered nothing in time
    STALE = "stale"  # the obstacle map has not been updated for too long
    ERROR = "error"  # an unexpected failure, caught so the control loop keeps running
    BLOB_WITHOUT_DEPTH = "blob_without_depth"  # an obstacle-colour blob has no usable depth


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics as librealsense reports them; pixel centres at integer coordinates."""

    fx: float
    fy: float
    ppx: float
    ppy: float
    width: int
    height: int
    model: str = "none"  # one of DISTORTION_MODELS
    coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def d435(cls, width: int = 640, height: int = 480) -> Intrinsics:
        """Typical D435 colour intrinsics (69° x 42° FOV at 640 x 480), scaled to `width`."""
        f = 615.0 * width / 640.0
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    def problem(self) -> str | None:
        """Why these intrinsics are unusable, or None."""
        values = (self.fx, self.fy, self.ppx, self.ppy)
        if not all(np.isfinite(values)) or self.fx <= 0 or self.fy <= 0:
            return f"intrinsics fx, fy, ppx, ppy must be finite with fx, fy > 0, got {values}"
        if self.width <= 0 or self.height <= 0:
            return f"intrinsics size must be positive, got {self.width} x {self.height}"
        if self.model not in DISTORTION_MODELS:
            return f"distortion model {self.model!r} not supported; use one of {DISTORTION_MODELS}"
        return None


@dataclass
class Frame:
    """One aligned RGB-D frame.

    `color_bgr` (H, W, 3) uint8 BGR; `depth_m` (H, W) float, metres along the optical axis,
    0 = no data. `world_T_camera` (4, 4) is attached by sources that know the pose (synthetic,
    recorded); `truth` by the synthetic source. Construction never raises: `problem()` says
    what is wrong with a frame and `detect` turns it into a status.
    """

    color_bgr: np.ndarray
    depth_m: np.ndarray
    intrinsics: Intrinsics
    timestamp: float = 0.0  # seconds
    number: int = 0
    world_T_camera: np.ndarray | None = None
    truth: GroundTruth | None = None

    def problem(self) -> str | None:
        """Why this frame can't be processed, or None."""
        c, d, k = self.color_bgr, self.depth_m, self.intrinsics
        if not isinstance(c, np.ndarray) or c.ndim != 3 or c.shape[2] != 3 or c.dtype != np.uint8:
            return f"colour must be (H, W, 3) uint8, got {_describe(c)}"
        if not isinstance(d, np.ndarray) or d.ndim != 2 or d.dtype.kind != "f":
            return (f"depth must be (H, W) float metres (raw sensor units times the depth "
                    f"scale), got {_describe(d)}")
        if not isinstance(k, Intrinsics):
            return f"intrinsics must be an Intrinsics, got {type(k).__name__}"
        if (p := k.problem()) is not None:
            return p
        if c.shape[:2] != d.shape or d.shape != (k.height, k.width):
            return (
                f"frame size mismatch: colour {c.shape[1]}x{c.shape[0]}, depth "
                f"{d.shape[1]}x{d.shape[0]}, intrinsics {k.width}x{k.height} (W x H)"
            )
        return None


def _describe(a: object) -> str:
    if isinstance(a, np.ndarray):
        return f"shape {a.shape} dtype {a.dtype}"
    return type(a).__name__
