"""Synthetic RGB-D: ray-cast coloured boxes on a ground plane, with D435-like sensor noise."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from perception.boxes import Box, yaw_rotation
from perception.deprojection import project, transform
from perception.frame import Frame, Intrinsics

#: Pure BGR colours of the scene's objects; segmentation defaults: red obstacles, green target.
COLORS_BGR = {"red": (0, 0, 255), "green": (0, 255, 0), "blue": (255, 0, 0),
              "yellow": (0, 255, 255)}
_LIGHT = np.array([0.35, 0.5, 0.8]) / np.linalg.norm([0.35, 0.5, 0.8])
_SKY_BGR = np.array([70.0, 75.0, 80.0])


@dataclass(frozen=True)
class SceneObject:
    """A box of one pure colour standing in the scene."""

    box: Box
    color: str  # key of COLORS_BGR


@dataclass(frozen=True)
class Scene:
    """Boxes on the ground plane z = 0 (world frame, z up)."""

    objects: tuple[SceneObject, ...]

    def boxes(self, color: str) -> list[Box]:
        return [o.box for o in self.objects if o.color == color]


@dataclass(frozen=True)
class NoiseModel:
    """D435-like depth and colour imperfections; `NoiseModel.exact()` turns them all off."""

    depth_noise: float = 0.0026  # depth std = depth_noise * z^2 (1/m): 0.08 px subpixel at 5 cm
    min_range: float = 0.2  # closer than this: no depth (m)
    max_range: float = 6.0  # farther than this: no depth (m)
    edge_holes: float = 0.6  # probability of a hole on a depth discontinuity pixel
    speckle: float = 0.003  # probability of a random hole anywhere
    depth_unit: float = 0.001  # depth quantum (m); 0 disables
    color_noise: float = 3.0  # colour std (8-bit levels)

    @classmethod
    def exact(cls) -> NoiseModel:
        return cls(0.0, 0.0, np.inf, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class GroundTruth:
    """What the synthetic camera saw: the scene, its pose, and (H, W) object ids (-1: none)."""

    scene: Scene
    world_T_camera: np.ndarray
    object_ids: np.ndarray

    def visible_pixels(self) -> np.ndarray:
        """(n_objects,) pixel count of each object in the image."""
        ids = self.object_ids[self.object_ids >= 0]
        return np.bincount(ids, minlength=len(self.scene.objects))


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) world_T_camera at `eye` with the optical axis (z) through `target`, x level."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def render(scene: Scene, world_T_camera: np.ndarray, k: Intrinsics,
           noise: NoiseModel | None = None, rng: np.random.Generator | None = None,
           timestamp: float = 0.0, number: int = 0) -> Frame:
    """Ray-cast `scene` from `world_T_camera` into an aligned colour + depth `Frame`.

    One ray per pixel centre (u, v integers), pinhole `k` (distortion ignored); Lambert
    shading; the ground is a grey checkerboard; nothing beyond it (sky) has no depth.
    """
    noise = noise or NoiseModel()
    rng = rng or np.random.default_rng(0)
    h, w = k.height, k.width
    R, o = world_T_camera[:3, :3], world_T_camera[:3, 3]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([(u - k.ppx) / k.fx, (v - k.ppy) / k.fy, np.ones_like(u)], axis=-1)
    dirs = rays @ R.T  # world direction per unit of camera depth
    depth = np.full((h, w), np.inf)
    ids = np.full((h, w), -1, dtype=np.int32)
    shade = np.ones((h, w))
    with np.errstate(divide="ignore", invalid="ignore"):  # ground plane z = 0
        t_ground = np.where(dirs[..., 2] < 0, -o[2] / dirs[..., 2], np.inf)
    depth = np.minimum(depth, t_ground)
    ground_hit = np.isfinite(t_ground)
    for i, obj in enumerate(scene.objects):
        rows, cols = _image_window(obj.box, world_T_camera, k)
        if rows.stop <= rows.start or cols.stop <= cols.start:
            continue
        t, normal = _ray_box(o, dirs[rows, cols], obj.box)
        closer = t < depth[rows, cols]
        depth[rows, cols] = np.where(closer, t, depth[rows, cols])
        ids[rows, cols] = np.where(closer, i, ids[rows, cols])
        lam = 0.45 + 0.55 * np.clip(normal @ _LIGHT, 0.0, 1.0)
        shade[rows, cols] = np.where(closer, lam, shade[rows, cols])
    color = np.empty((h, w, 3))
    hit = ground_hit & (ids < 0)
    gp = o + dirs * np.where(np.isfinite(t_ground), t_ground, 0.0)[..., None]
    checker = (np.floor(gp[..., 0] / 0.25) + np.floor(gp[..., 1] / 0.25)) % 2
    color[:] = _SKY_BGR
    color[hit] = (110.0 + 40.0 * checker[hit])[:, None] * (0.9 + 0.1 * _LIGHT[2])
    palette = np.array([COLORS_BGR[obj.color] for obj in scene.objects] or [(0, 0, 0)], float)
    on_obj = ids >= 0
    color[on_obj] = palette[ids[on_obj]] * shade[on_obj, None]
    depth = np.where(np.isfinite(depth), depth, 0.0)
    color, depth = _add_noise(color, depth, ids, noise, rng)
    truth = GroundTruth(scene, world_T_camera.copy(), ids)
    return Frame(color, depth, k, timestamp, number, world_T_camera.copy(), truth)


def _image_window(box: Box, world_T_camera: np.ndarray, k: Intrinsics) -> tuple[slice, slice]:
    """Pixel rows and columns that can see `box` (the whole image if it straddles the camera)."""
    cam = transform(np.linalg.inv(world_T_camera), box.corners())
    if np.any(cam[:, 2] <= 1e-3):
        if np.all(cam[:, 2] <= 1e-3):
            return slice(0, 0), slice(0, 0)
        return slice(0, k.height), slice(0, k.width)
    px = project(cam, k)
    c0, r0 = np.floor(px.min(axis=0)).astype(int) - 1
    c1, r1 = np.ceil(px.max(axis=0)).astype(int) + 2
    return slice(max(r0, 0), min(r1, k.height)), slice(max(c0, 0), min(c1, k.width))


def _ray_box(origin: np.ndarray, dirs: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
    """Slab test: ray parameter of the first hit (inf: miss) and the world normal there."""
    o = box.rotation.T @ (origin - box.center)
    d = dirs @ box.rotation
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-box.half_sizes - o) * inv
        t2 = (box.half_sizes - o) * inv
    t_near = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf)
    t_far = np.nan_to_num(np.maximum(t1, t2), nan=np.inf)
    axis = np.argmax(t_near, axis=-1)
    t_in = np.take_along_axis(t_near, axis[..., None], -1)[..., 0]
    t_out = t_far.min(axis=-1)
    t = np.where((t_in <= t_out) & (t_in > 0), t_in, np.inf)
    sign = -np.sign(np.take_along_axis(d, axis[..., None], -1)[..., 0])
    normal_local = np.zeros(d.shape)
    np.put_along_axis(normal_local, axis[..., None], sign[..., None], -1)
    return t, normal_local @ box.rotation.T


def _add_noise(color: np.ndarray, depth: np.ndarray, ids: np.ndarray, n: NoiseModel,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Colour noise, and depth noise growing with z^2, holes at edges, speckle, range limits."""
    if n.color_noise > 0:
        color = color + rng.normal(0.0, n.color_noise, color.shape)
    color_u8 = np.clip(np.rint(color), 0, 255).astype(np.uint8)
    z = depth.copy()
    valid = z > 0
    if n.edge_holes > 0:  # stereo matching fails across depth jumps and object borders
        edge = np.zeros(z.shape, bool)
        for axis in (0, 1):
            dz = np.abs(np.diff(z, axis=axis))
            jump = (dz > 0.02 + 0.03 * np.minimum(z[:-1] if axis == 0 else z[:, :-1],
                                                  z[1:] if axis == 0 else z[:, 1:]))
            jump |= np.diff(ids, axis=axis) != 0
            if axis == 0:
                edge[:-1] |= jump
                edge[1:] |= jump
            else:
                edge[:, :-1] |= jump
                edge[:, 1:] |= jump
        valid &= ~(edge & (rng.random(z.shape) < n.edge_holes))
    if n.speckle > 0:
        valid &= rng.random(z.shape) >= n.speckle
    if n.depth_noise > 0:
        z = z + rng.normal(0.0, 1.0, z.shape) * n.depth_noise * z * z
    if n.depth_unit > 0:
        z = np.rint(z / n.depth_unit) * n.depth_unit
    valid &= (depth >= n.min_range) & (depth <= n.max_range)
    return color_u8, np.where(valid, z, 0.0)


@dataclass(frozen=True)
class View:
    """A random scene with the camera pose it is seen from."""

    scene: Scene
    world_T_camera: np.ndarray


def random_view(rng: np.random.Generator, k: Intrinsics, distance: tuple[float, float] = (0.4, 2.0),
                obstacles: tuple[int, int] = (1, 3), target: bool = True, distractors: int = 1,
                tries: int = 200) -> View:
    """Boxes (red obstacles, a green target, other-coloured distractors) fully in view.

    Every object's centre is `distance` (m) from the camera, all its corners project inside
    the image, and objects' image rectangles don't overlap (so none hides another).
    """
    for _ in range(tries):
        view = _try_view(rng, k, distance, obstacles, target, distractors)
        if view is not None:
            return view
    raise RuntimeError(f"no valid random view found in {tries} tries")


def _try_view(rng: np.random.Generator, k: Intrinsics, distance: tuple[float, float],
              obstacles: tuple[int, int], target: bool, distractors: int) -> View | None:
    cam_h = rng.uniform(0.3, 0.7)
    d_main = rng.uniform(*distance)
    yaw = rng.uniform(-np.pi, np.pi)
    eye = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), cam_h])
    ground_d = np.sqrt(max(d_main**2 - (cam_h - 0.08) ** 2, 0.05**2))
    aim = eye[:2] + ground_d * np.array([np.cos(yaw), np.sin(yaw)])
    T = look_at(eye, np.array([*aim, 0.08]))
    colors = ["red"] * int(rng.integers(obstacles[0], obstacles[1] + 1))
    colors += ["green"] * int(target) + [str(c) for c in rng.choice(["blue", "yellow"],
                                                                    distractors)]
    placed: list[SceneObject] = []
    rects: list[np.ndarray] = []
    for color in colors:
        for _ in range(30):
            obj = _random_object(rng, color, eye, yaw, d_main, distance, cam_h)
            rect = _image_rect(obj.box, T, k, distance)
            if rect is not None and not any(_overlap(rect, r) for r in rects):
                placed.append(obj)
                rects.append(rect)
                break
        else:
            return None
    return View(Scene(tuple(placed)), T)


def _random_object(rng: np.random.Generator, color: str, eye: np.ndarray, yaw: float,
                   d_main: float, distance: tuple[float, float], cam_h: float) -> SceneObject:
    small = color == "green"
    half_xy = rng.uniform(0.015, 0.03, 2) if small else rng.uniform(0.03, 0.12, 2)
    half_z = rng.uniform(0.015, 0.03) if small else rng.uniform(0.03, min(0.15, cam_h / 2 - 0.03))
    d = float(np.clip(d_main * rng.uniform(0.8, 1.25), *distance))
    ground_d = np.sqrt(max(d**2 - (cam_h - half_z) ** 2, 0.0))
    bearing = yaw + rng.uniform(-0.4, 0.4)
    c = eye[:2] + ground_d * np.array([np.cos(bearing), np.sin(bearing)])
    box = Box(np.array([*c, half_z]), np.array([*half_xy, half_z]),
              yaw_rotation(rng.uniform(-np.pi, np.pi)))
    return SceneObject(box, color)


def _image_rect(box: Box, T: np.ndarray, k: Intrinsics,
                distance: tuple[float, float]) -> np.ndarray | None:
    """Image rectangle (u0, v0, u1, v1) of a box fully in view at the allowed distance, or None."""
    cam = transform(np.linalg.inv(T), box.corners())
    centre_d = np.linalg.norm(transform(np.linalg.inv(T), box.center[None])[0])
    if np.any(cam[:, 2] < 0.25) or not distance[0] <= centre_d <= distance[1]:
        return None
    px = project(cam, k)
    m = 4.0
    if px[:, 0].min() < m or px[:, 1].min() < m or px[:, 0].max() > k.width - 1 - m or (
            px[:, 1].max() > k.height - 1 - m):
        return None
    return np.array([*px.min(axis=0), *px.max(axis=0)])


def _overlap(a: np.ndarray, b: np.ndarray, pad: float = 6.0) -> bool:
    return not (a[2] + pad < b[0] or b[2] + pad < a[0] or a[3] + pad < b[1] or b[3] + pad < a[1])


@dataclass
class SyntheticSource:
    """Renders `scene` from each pose in turn (cycling), `fps` frames per simulated second."""

    scene: Scene
    poses: Sequence[np.ndarray]
    intrinsics: Intrinsics = field(default_factory=Intrinsics.d435)
    noise: NoiseModel = field(default_factory=NoiseModel)
    seed: int = 0
    fps: float = 30.0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._poses = itertools.cycle(self.poses)
        self._count = 0

    def read(self, timeout: float = 1.0) -> Frame | None:
        """The next rendered frame (never None: a synthetic camera doesn't stop)."""
        n = self._count
        self._count += 1
        return render(self.scene, next(self._poses), self.intrinsics, self.noise, self._rng,
                      n / self.fps, n)

    def close(self) -> None:
        """Nothing to release."""


def demo_source(seed: int = 0, intrinsics: Intrinsics | None = None, frames: int = 60,
                noise: NoiseModel | None = None) -> SyntheticSource:
    """A random scene watched by a camera sweeping its yaw back and forth by ±5°."""
    k = intrinsics or Intrinsics.d435()
    view = random_view(np.random.default_rng(seed), k)
    T0 = view.world_T_camera
    poses = []
    for a in np.radians(5.0) * np.sin(np.linspace(0.0, 2.0 * np.pi, frames, endpoint=False)):
        T = T0.copy()
        T[:3, :3] = yaw_rotation(a) @ T0[:3, :3]
        poses.append(T)
    return SyntheticSource(view.scene, poses, k, noise or NoiseModel(), seed)
