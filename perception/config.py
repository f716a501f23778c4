"""Perception settings: the ``[perception]`` section of the config file.

HSV values use OpenCV's 8-bit scale: hue 0–179, saturation and value 0–255. A colour is one or
more inclusive ranges ``(h_lo, s_lo, v_lo, h_hi, s_hi, v_hi)``; red wraps around hue 0, so it
needs two.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

from mobile_arm.config import ConfigError, load_section, within

HsvRange = tuple[int, int, int, int, int, int]


@dataclass(frozen=True)
class ColorTable:
    """HSV ranges of the colours the pipeline can segment, by name: each a list of ranges
    [h_lo, s_lo, v_lo, h_hi, s_hi, v_hi] (OpenCV's scale: hue 0-179, saturation and value
    0-255)."""

    # HSV ranges of red: two, as red wraps around hue 0.
    red: tuple[HsvRange, ...] = ((0, 120, 40, 8, 255, 255), (172, 120, 40, 179, 255, 255))
    green: tuple[HsvRange, ...] = ((45, 120, 40, 80, 255, 255),)  # HSV ranges of green
    blue: tuple[HsvRange, ...] = ((100, 120, 40, 130, 255, 255),)  # of blue
    yellow: tuple[HsvRange, ...] = ((22, 120, 40, 35, 255, 255),)  # of yellow

    def ranges(self, name: str) -> tuple[HsvRange, ...]:
        """The HSV ranges of colour `name`."""
        names = [f.name for f in fields(self)]
        if name not in names:
            raise ConfigError(f"perception colour {name!r} is not defined; expected one of {names}")
        return getattr(self, name)


@dataclass(frozen=True)
class MapConfig:
    """Obstacle map: association, temporal fusion, ageing and staleness."""

    merge_distance: float = 0.15  # max centre distance (m) to merge a detection into a track
    process_noise: float = 0.005  # random-walk std of a track per sqrt(second) (m)
    forget_time: float = 1.0  # a track in view but not detected for this long is dropped (s)
    out_of_view_time: float = 30.0  # a track out of the camera's view is kept this long (s)
    stale_time: float = 0.5  # no frame for this long marks the map stale (s)
    confirm_hits: int = 1  # detections needed before a track is reported


@dataclass(frozen=True)
class FreeSpaceConfig:
    """Observed-free space: the voxel grid the depth rays carve."""

    cell: float = 0.05  # voxel side (m)
    ray_stride: int = 4  # every this many pixels (px, in u and in v) carves its ray
    step: float = 1.0  # samples along a ray every step x cell (a voxel it skips stays unknown)
    # a ray carves up to this plus 3 depth-noise sigmas short of its return (m)
    surface_margin: float = 0.01
    # a return at most this, plus 3 sigmas of its height (the depth noise along its ray), plus
    # pose_error times its horizontal distance, above the ground is the floor seen there;
    # anything taller is an obstacle (m)
    floor_tolerance: float = 0.01
    # the camera pose's angular error (rad): FK of the last state, up to a tick behind the frame
    # while the arm or base turns (1.2 deg at the look-around's speeds)
    pose_error: float = 0.025
    box_height: float = 0.1  # unknown boxes' heights are rounded (outward) to this (m)
    max_height: float = 0.8  # free runs end at this height above the ground (fewer boxes) (m)
    # Unseen things stand on the ground (as extend_to_ground assumes): a column whose floor (or a
    # box top under its free space) is observed free is free up to its next return; false: only
    # where rays crossed it
    ground_standing: bool = True

    def __post_init__(self) -> None:
        section = "perception.free_space"  # cells of 1 cm: two bytes each, 32 MB for a room
        within(section, self, {"step": (0.0, 10.0, "cells"), "box_height": (0.0, 2.0, "m"),
                               "max_height": (0.0, 5.0, "m"), "floor_tolerance": (0.0, 0.1, "m")})
        within(section, self, {"pose_error": (0.0, 0.2, "rad")}, low_open=False)
        within(section, self, {"cell": (0.01, 0.5, "m"), "ray_stride": (1, 64, "px"),
                               "surface_margin": (0.0, 0.5, "m")}, low_open=False)


#: Recordings librealsense plays back: ROS 2 bags (``.db3``, the only kind its recorder writes in
#: 2.59) and ROS 1 bags (``.bag``, written by older versions; read only).
PLAYBACK_SUFFIXES = (".db3", ".bag")


@dataclass(frozen=True)
class RealSenseConfig:
    """D435 streams and the SDK's depth post-processing filters (applied before alignment)."""

    width: int = 640  # colour and depth stream width (px)
    height: int = 480  # and height (px)
    fps: int = 30  # stream frame rate (Hz)
    serial: str = ""  # a device's serial number; empty: the first camera found
    playback: str = ""  # a recording (.db3 or .bag) to play instead of a camera; empty: camera
    decimation: int = 1  # decimation filter magnitude; 1 disables it
    spatial: bool = True  # edge-preserving spatial filter (in disparity)
    spatial_alpha: float = 0.5  # its smoothing weight, 0.25..1 (1: no smoothing)
    spatial_delta: float = 20.0  # its edge threshold: steps above it are kept (disparity, 1..50)
    temporal: bool = True  # temporal filter (in disparity)
    temporal_alpha: float = 0.4  # weight of the newest frame, 0..1 (1: no history)
    temporal_delta: float = 20.0  # a step above this restarts the history (disparity, 1..100)
    hole_filling: int = -1  # hole-filling mode 0, 1 or 2; -1 disables it

    def __post_init__(self) -> None:
        if self.playback and Path(self.playback).suffix.lower() not in PLAYBACK_SUFFIXES:
            raise ConfigError(f"perception.realsense.playback must be a RealSense recording "
                              f"({' or '.join(PLAYBACK_SUFFIXES)}), got {self.playback!r}")


@dataclass(frozen=True)
class PerceptionConfig:
    """Colour segmentation, depth filter, box fitting and obstacle map settings."""

    colors: ColorTable = field(default_factory=ColorTable)
    obstacle_colors: tuple[str, ...] = ("red",)  # colours (of [perception.colors]) of obstacles
    target_color: str = "green"  # colour (of [perception.colors]) of the grasp target
    min_blob_area: int = 60  # pixels, after the morphological opening
    morph_kernel: int = 3  # side of the square opening kernel (px); 1 disables it
    min_depth: float = 0.2  # range gate of the depth filter (m)
    max_depth: float = 4.0  # far end of that range gate (m)
    outlier_mads: float = 4.0  # depth outliers: farther than this many MADs from the median
    outlier_floor: float = 0.03  # ... and farther than this from it (m)
    trim_quantile: float = 0.004  # extents are these quantiles of the points, not min/max
    max_blob_pixels: int = 6000  # larger blobs are decimated to about this many pixels
    min_points: int = 30  # valid depth pixels a blob needs to become a box
    depth_noise: float = 0.0026  # sensor model: depth std = depth_noise * z^2 (1/m)
    ground_z: float = 0.0  # world height of the ground plane (m)
    extend_to_ground: bool = True  # obstacles stand on the ground: box bottom at ground_z
    ground_contact: float = 0.03  # a blob whose lowest points are this close stands on it (m)
    min_half_size: float = 0.005  # floor on every fitted half size (m)
    inflation_sigmas: float = 3.0  # inflation = inflation_sigmas * uncertainty + margin
    inflation_margin: float = 0.01  # the margin in that sum (m)
    frame_timeout: float = 0.5  # a source that delivers nothing for this long has stopped (s)
    map: MapConfig = field(default_factory=MapConfig)
    free_space: FreeSpaceConfig = field(default_factory=FreeSpaceConfig)
    realsense: RealSenseConfig = field(default_factory=RealSenseConfig)

    def __post_init__(self) -> None:
        for name in (*self.obstacle_colors, self.target_color):
            self.colors.ranges(name)
        for key in ("min_depth", "max_depth", "frame_timeout", "depth_noise"):
            if getattr(self, key) < 0:
                raise ConfigError(f"perception.{key} must be >= 0, got {getattr(self, key)}")
        if self.min_depth >= self.max_depth:
            raise ConfigError(
                f"perception.min_depth ({self.min_depth}) must be below max_depth "
                f"({self.max_depth})"
            )
        if self.morph_kernel < 1 or self.min_blob_area < 1 or self.max_blob_pixels < 1:
            raise ConfigError(
                "perception.morph_kernel, min_blob_area and max_blob_pixels must be >= 1"
            )
        if not 0.0 <= self.trim_quantile < 0.25:
            raise ConfigError(f"perception.trim_quantile must be in [0, 0.25), got "
                              f"{self.trim_quantile}")
        for rng_name in [f.name for f in fields(self.colors)]:
            for r in self.colors.ranges(rng_name):
                if not (0 <= r[0] <= r[3] <= 179 and all(0 <= x <= 255 for x in r)):
                    raise ConfigError(f"perception.colors.{rng_name} range {r} is not a valid "
                                      "(h_lo, s_lo, v_lo, h_hi, s_hi, v_hi) with hue 0-179")


def load_config(path: str | Path | None = None) -> PerceptionConfig:
    """Read the ``[perception]`` section of `path` (None: defaults)."""
    return load_section("perception", PerceptionConfig, path)
