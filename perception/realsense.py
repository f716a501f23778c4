"""Intel RealSense D435 source (pyrealsense2, the optional ``realsense`` extra, imported lazily)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from perception.config import RealSenseConfig
from perception.frame import DISTORTION_MODELS, Frame, Intrinsics

INSTALL_HINT = (
    "the RealSense source needs pyrealsense2, which is not installed; install the optional "
    "extra with `pip install 'mobile-arm[realsense]'`"
)


def import_pyrealsense2() -> ModuleType:
    """The pyrealsense2 module, or a RuntimeError that says how to install it."""
    try:
        import pyrealsense2
    except ImportError as e:
        raise RuntimeError(INSTALL_HINT) from e
    return pyrealsense2


def intrinsics_from_rs(intr: Any) -> Intrinsics:
    """Our `Intrinsics` from a ``pyrealsense2.intrinsics``."""
    model = str(intr.model).rsplit(".", 1)[-1]
    if model not in DISTORTION_MODELS:
        raise RuntimeError(f"RealSense distortion model {model!r} is not supported; "
                           f"expected one of {DISTORTION_MODELS}")
    return Intrinsics(float(intr.fx), float(intr.fy), float(intr.ppx), float(intr.ppy),
                      int(intr.width), int(intr.height), model,
                      tuple(float(x) for x in intr.coeffs))


class RealSenseSource:
    """Colour + depth from a D435 (or a recorded ``.bag``), depth aligned to colour, in metres.

    The SDK's post-processing filters run on depth before alignment, in Intel's recommended
    order: decimation, depth-to-disparity, spatial, temporal, disparity-to-depth, hole
    filling. A ``.bag`` plays back with real-time off, so no frame is dropped.
    """

    def __init__(self, config: RealSenseConfig | None = None,
                 playback: str | Path | None = None) -> None:
        if playback is not None and not Path(playback).is_file():
            raise FileNotFoundError(f"RealSense recording {playback} does not exist")
        rs = import_pyrealsense2()
        c = config or RealSenseConfig()
        self._rs = rs
        self._pipeline = rs.pipeline()
        cfg = rs.config()
        if playback is not None:
            cfg.enable_device_from_file(str(playback), repeat_playback=False)
        elif c.serial:
            cfg.enable_device(c.serial)
        if playback is None:
            cfg.enable_stream(rs.stream.depth, c.width, c.height, rs.format.z16, c.fps)
            cfg.enable_stream(rs.stream.color, c.width, c.height, rs.format.bgr8, c.fps)
        else:
            cfg.enable_stream(rs.stream.depth)
            cfg.enable_stream(rs.stream.color)
        profile = self._pipeline.start(cfg)
        device = profile.get_device()
        if playback is not None:
            device.as_playback().set_real_time(False)
        self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color)
        self._filters = self._make_filters(c)

    def _make_filters(self, c: RealSenseConfig) -> list[Any]:
        rs = self._rs
        filters: list[Any] = []
        if c.decimation > 1:
            dec = rs.decimation_filter()
            dec.set_option(rs.option.filter_magnitude, c.decimation)
            filters.append(dec)
        if c.spatial or c.temporal:
            filters.append(rs.disparity_transform(True))
            if c.spatial:
                sp = rs.spatial_filter()
                sp.set_option(rs.option.filter_smooth_alpha, c.spatial_alpha)
                sp.set_option(rs.option.filter_smooth_delta, c.spatial_delta)
                filters.append(sp)
            if c.temporal:
                tf = rs.temporal_filter()
                tf.set_option(rs.option.filter_smooth_alpha, c.temporal_alpha)
                tf.set_option(rs.option.filter_smooth_delta, c.temporal_delta)
                filters.append(tf)
            filters.append(rs.disparity_transform(False))
        if c.hole_filling >= 0:
            hf = rs.hole_filling_filter()
            hf.set_option(rs.option.holes_fill, c.hole_filling)
            filters.append(hf)
        return filters

    def read(self, timeout: float = 1.0) -> Frame | None:
        """The next aligned frame, or None if the camera delivered nothing within `timeout`."""
        ok, frames = self._pipeline.try_wait_for_frames(int(timeout * 1000))
        if not ok:
            return None
        for f in self._filters:
            frames = f.process(frames).as_frameset()
        frames = self._align.process(frames)
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not color or not depth:
            return None
        k = intrinsics_from_rs(color.profile.as_video_stream_profile().intrinsics)
        depth_m = np.asanyarray(depth.get_data()).astype(np.float64) * self._depth_scale
        return Frame(np.asanyarray(color.get_data()).copy(), depth_m, k,
                     frames.get_timestamp() / 1000.0, int(color.get_frame_number()))

    def close(self) -> None:
        """Stop the camera pipeline."""
        self._pipeline.stop()
