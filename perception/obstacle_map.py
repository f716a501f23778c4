"""World obstacle map: merges detections over frames, inflates them, ages out the unseen."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.boxes import Box, aligned, yaw_rotation
from perception.config import PerceptionConfig
from perception.deprojection import project, transform
from perception.frame import Frame, Status
from perception.pipeline import Detection

_OCCLUSION_MARGIN = 0.1  # something this much closer than a track hides it (m)


@dataclass
class Track:
    """One obstacle followed over frames: the fused box and its uncertainties."""

    box: Box  # fused estimate, not inflated
    variance: float  # variance of the fused faces (m^2): the temporal filter's state
    measurement_variance: float  # running mean of single-frame variances (m^2)
    innovation: float  # running mean of squared frame-to-track disagreement (m^2)
    first_seen: float
    last_seen: float
    hits: int = 1

    @property
    def sigma(self) -> float:
        """Uncertainty (m) the map inflates this track by: its measured scatter and accuracy."""
        return float(np.sqrt(self.variance + self.measurement_variance + self.innovation))


class ObstacleMap:
    """Fuses world boxes from successive `Detection`s (time in seconds, any monotonic clock).

    A detection merges into the nearest track within `merge_distance` (a variance-weighted
    temporal filter on centre, size and yaw), otherwise starts a track. A track the camera
    should see but doesn't is dropped after `forget_time`; one out of view is kept for
    `out_of_view_time`. Without an update for `stale_time` the map is stale: don't move.
    """

    def __init__(self, config: PerceptionConfig | None = None) -> None:
        self.config = config or PerceptionConfig()
        self.tracks: list[Track] = []
        self.last_update: float | None = None

    def update(self, detection: Detection, now: float, frame: Frame | None = None,
               world_T_camera: np.ndarray | None = None) -> None:
        """Merge `detection` (taken at `now`); an unusable one changes nothing.

        An unusable detection (see `Detection.usable`, e.g. an obstacle blob without depth)
        neither refreshes the map nor counts tracks as missed, so it can't make the map
        forget obstacles; only usable ones keep the map from going stale.
        With the frame and its pose, tracks outside the view or hidden behind something
        closer are not counted as missed.
        """
        if not detection.usable:
            return
        m = self.config.map
        free = list(range(len(self.tracks)))
        for box in detection.obstacles:
            j = self._nearest(box, free)
            if j is None:
                var = box.uncertainty**2
                self.tracks.append(Track(box, var, var, 0.0, now, now))
            else:
                free.remove(j)
                self._fuse(self.tracks[j], box, now)
        keep = []
        for i, t in enumerate(self.tracks):
            unseen = now - t.last_seen
            if i in free and self._in_view(t, frame, world_T_camera):
                if unseen > m.forget_time:
                    continue
            elif unseen > m.out_of_view_time:
                continue
            keep.append(t)
        self.tracks = keep
        self.last_update = now

    def boxes(self) -> list[Box]:
        """Confirmed obstacles, inflated by inflation_sigmas x uncertainty + inflation_margin."""
        c = self.config
        return [t.box.inflated(c.inflation_sigmas * t.sigma + c.inflation_margin)
                for t in self.tracks if t.hits >= c.map.confirm_hits]

    def is_stale(self, now: float) -> bool:
        """True if no detection arrived within `stale_time` of `now` (or ever)."""
        return self.last_update is None or now - self.last_update > self.config.map.stale_time

    def status(self, now: float) -> Status:
        return Status.STALE if self.is_stale(now) else Status.OK

    def _nearest(self, box: Box, free: list[int]) -> int | None:
        if not free:
            return None
        d = [np.linalg.norm(self.tracks[j].box.center - box.center) for j in free]
        i = int(np.argmin(d))
        return free[i] if d[i] <= self.config.map.merge_distance else None

    def _fuse(self, t: Track, box: Box, now: float) -> None:
        q = self.config.map.process_noise**2 * max(now - t.last_seen, 0.0)
        prior = t.variance + q
        meas = max(box.uncertainty**2, 1e-12)
        gain = prior / (prior + meas)
        b = aligned(box, t.box.yaw)
        center = t.box.center + gain * (b.center - t.box.center)
        half = t.box.half_sizes + gain * (b.half_sizes - t.box.half_sizes)
        yaw = t.box.yaw + gain * (b.yaw - t.box.yaw)
        disagreement = float(np.max(np.abs(np.r_[b.center - t.box.center,
                                                 b.half_sizes - t.box.half_sizes])))
        rate = 1.0 / min(t.hits + 1, 10)  # running means over about the last ten frames
        t.innovation += rate * (disagreement**2 * (1.0 - gain) - t.innovation)
        t.measurement_variance += rate * (meas - t.measurement_variance)
        t.box = Box(center, half, yaw_rotation(yaw), float(np.sqrt((1.0 - gain) * prior)))
        t.variance = (1.0 - gain) * prior
        t.last_seen = now
        t.hits += 1

    def _in_view(self, t: Track, frame: Frame | None, world_T_camera: np.ndarray | None) -> bool:
        """Whether the camera should have seen track `t` (True when that can't be told)."""
        if frame is None or world_T_camera is None:
            return True
        k = frame.intrinsics
        camera_T_world = np.linalg.inv(world_T_camera)
        cam = transform(camera_T_world, t.box.center[None])[0]
        nearest = transform(camera_T_world, t.box.corners())[:, 2].min()
        c = self.config
        if not c.min_depth <= cam[2] <= c.max_depth:
            return False
        u, v = project(cam, k)
        if not (0 <= u < k.width and 0 <= v < k.height):
            return False
        r, col = round(float(v)), round(float(u))
        patch = frame.depth_m[max(r - 2, 0):r + 3, max(col - 2, 0):col + 3]
        valid = patch[np.isfinite(patch) & (patch > 0)]
        return not (valid.size and np.median(valid) < nearest - _OCCLUSION_MARGIN)
