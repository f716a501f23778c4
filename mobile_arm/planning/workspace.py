"""The arm's workspace W: every point the tool can reach, in the arm-base frame, as voxels.

W comes from the Pinocchio model's joint placements and limits (which derive from the DH table):

* The wrist point (origin of the first joint after which the tool is at most `WRIST_LEVER` m
  away, J4 for the Mirobot) is swept over a grid of the joints between J1 and the wrist (J2, J3),
  batched; J1 is a rotation about a fixed axis, so the sweep over its range is taken exactly in
  cylindrical coordinates about that axis.
* The tool lies within ℓ (the wrist lever, 0.02 m for the Mirobot, 0.07 m with a 5 cm tool
  offset) of the wrist point, so W is contained in the wrist set grown by ℓ; the two are
  equal only where the wrist (J4, J5 within their limits) can point the tool that way.
* A voxel is occupied when its centre is within R = ℓ + ε + Y + h√3/2 of the swept set, where ε
  bounds the grid's error (Σ lever_i · step_i / 2 over the gridded joints), Y the wrist's largest
  offset from the plane of J1's axis, h the voxel size; the distance to the set swept by J1 is
  exact (law of cosines in cylindrical coordinates, also beyond J1's range). Every reachable
  tool point therefore lies in an occupied voxel (W is never too small); every occupied centre
  lies within R of a reachable tool point where the wrist can point the tool toward it, within
  R + ℓ elsewhere (a superset: the goal region's IK decides).

W(x) for a base pose x = (x, y, yaw) is W moved with the base: `to_arm_frame` maps world points
into the arm-base frame. The grid is cached on disk (``$XDG_CACHE_HOME/mobile-arm`` or
``~/.cache/mobile-arm``, created on demand), keyed by a hash of the arm chain, its limits, the
tool frame and the resolution, and rebuilt only when one of them changes.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mobile_arm.geometry.angles import wrap_angle
from mobile_arm.model.robot import MobileArm

ARM_BASE = "arm_base"  # the arm-base frame (DH frame 0)
TOOL = "tool"
WRIST_LEVER = 0.15  # m: the first joint whose origin stays this close to the tool is the wrist
GRID_ERROR = 0.25  # grid error bound ε as a fraction of the voxel size
FORMAT = 2  # bump when the construction changes: old cache files are then ignored
CACHE_ENV = "MOBILE_ARM_CACHE_DIR"  # overrides the cache directory (tests, read-only homes)
#: What reading a damaged cache file raises (truncated, empty, not a zip): it is then rebuilt.
CACHE_ERRORS = (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile)

_MEMORY: dict[tuple[str, str], Workspace] = {}


def cache_dir() -> Path:
    """The user's cache directory for mobile-arm (not created here)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "mobile-arm"


def write_cache(path: Path, **arrays: object) -> None:
    """Save `arrays` as the npz file `path` (its folder created on demand) by way of a
    temporary file beside it renamed over it, so that a reader never sees a part-written file.
    An OSError (read-only or full disk) skips the cache: it only costs the rebuild next time."""
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(tmp, **arrays)
        tmp.replace(path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


@dataclass(frozen=True)
class _Chain:
    """The arm as Pinocchio placements: arm-base frame → J1 … wrist joint → tool."""

    joints: tuple[int, ...]  # Pinocchio joint ids J1.., root to tool
    q_index: tuple[int, ...]  # their indices in q
    base_M_j1: np.ndarray  # (4, 4) J1's joint frame (before its rotation) in the arm-base frame
    placements: tuple[np.ndarray, ...]  # (4, 4) each later joint in its parent joint's frame
    lower: np.ndarray  # (n,) joint limits (rad)
    upper: np.ndarray
    tool_local: np.ndarray  # (3,) tool point in the last joint's frame
    wrist: int  # index in `joints` of the wrist joint
    lever: float  # ℓ: largest tool distance from the wrist joint's origin (m)
    mount: np.ndarray  # (4, 4) arm-base frame in the base's (yaw joint's) frame

    @classmethod
    def of(cls, robot: MobileArm) -> _Chain:
        model = robot.model
        for name in (ARM_BASE, TOOL):
            if not model.existFrame(name):
                raise ValueError(f"the robot model has no {name!r} frame; the workspace needs it")
        base = model.frames[model.getFrameId(ARM_BASE)]
        tool = model.frames[model.getFrameId(TOOL)]
        joints = []
        j = tool.parentJoint
        while j != base.parentJoint:
            if j == 0:
                raise ValueError("the tool frame does not hang below the arm-base frame")
            joints.append(j)
            j = model.parents[j]
        joints.reverse()
        for j in joints:
            if model.joints[j].shortname() != "JointModelRZ":
                raise ValueError(
                    f"joint {model.names[j]} is {model.joints[j].shortname()}; the workspace "
                    "needs revolute joints about z (as the URDF generator writes them)"
                )
        first = base.placement.inverse() * model.jointPlacements[joints[0]]
        rest = tuple(model.jointPlacements[j].homogeneous for j in joints[1:])
        q_index = tuple(model.joints[j].idx_q for j in joints)
        tool_local = tool.placement.translation.copy()
        # Lever from joint i's origin to the tool: the later translations, summed.
        tails = [float(np.linalg.norm(tool_local))]
        for M in reversed(rest):
            tails.append(tails[-1] + float(np.linalg.norm(M[:3, 3])))
        tails.reverse()  # tails[i]: bound on |tool − origin of joint i|
        wrist = next(i for i, t in enumerate(tails) if t <= WRIST_LEVER)
        return cls(
            tuple(joints), q_index, first.homogeneous, rest,
            model.lowerPositionLimit[list(q_index)], model.upperPositionLimit[list(q_index)],
            tool_local, wrist, tails[wrist], base.placement.homogeneous.copy(),
        )

    def key(self, resolution: float) -> str:
        """Hash of everything that shapes W."""
        h = hashlib.sha256(f"workspace v{FORMAT} h={resolution!r}".encode())
        arrays = (self.base_M_j1, *self.placements, self.lower, self.upper, self.tool_local,
                  self.mount)
        for a in arrays:
            h.update(np.round(np.asarray(a, dtype=float), 12).tobytes())
        return h.hexdigest()[:20]

    def wrist_points(self, q: np.ndarray) -> np.ndarray:
        """(N, 3) wrist origins in J1's joint frame at J1 = 0, batched over the rows of q.

        q (N, wrist − 1): column i is the joint i + 2 of the chain (J2, J3, …).
        """
        n = len(q)
        T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        for i in range(self.wrist):
            T = T @ self.placements[i]
            if i + 1 < self.wrist:
                T = T @ _rot_z(q[:, i])
        return T[:, :3, 3]


def _rot_z(theta: np.ndarray) -> np.ndarray:
    """(N, 4, 4) rotations about z by theta (N,)."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros((len(theta), 4, 4))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, -s, s, c
    R[:, 2, 2] = R[:, 3, 3] = 1.0
    return R


class Workspace:
    """Voxel occupancy of the tool's reachable set W in the arm-base frame.

    `origin` (3,) is the corner of voxel (0, 0, 0), `resolution` h (m) the voxel edge, `grid`
    (nx, ny, nz) bool the occupancy; `points` (p, 3) the centres of W's boundary voxels (for
    display); `radius` the growth R of the swept wrist set (see the module docstring).
    """

    def __init__(
        self, grid: np.ndarray, origin: np.ndarray, resolution: float, radius: float,
        arm_mount: np.ndarray, key: str = "",
    ) -> None:
        self.grid = np.asarray(grid, dtype=bool)
        self.origin = np.asarray(origin, dtype=float)
        self.resolution = float(resolution)
        self.radius = float(radius)
        self.arm_mount = np.asarray(arm_mount, dtype=float)  # (4, 4) arm base in the base frame
        self.key = key
        self._points: np.ndarray | None = None

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def load(
        cls, robot: MobileArm, config: object | None = None, *, resolution: float | None = None,
        cache: Path | str | None = None,
    ) -> Workspace:
        """W of `robot`, from memory, the disk cache, or built (and cached) when neither has it.

        `resolution` (m) defaults to `config.workspace_resolution` (a `GraspConfig`) or 0.01;
        `cache` is the cache directory (default `cache_dir()`); a cache that cannot be written
        is skipped.
        """
        h = float(getattr(config, "workspace_resolution", 0.01) if resolution is None
                  else resolution)
        if not (math.isfinite(h) and 1e-3 <= h <= 0.1):
            raise ValueError(f"workspace resolution {h!r} m: expected 0.001 … 0.1 m")
        chain = _Chain.of(robot)
        key = chain.key(h)
        folder = Path(cache) if cache is not None else cache_dir()
        memo = (str(folder), key)
        if memo in _MEMORY:
            return _MEMORY[memo]
        path = folder / f"workspace-{key}.npz"
        ws = cls._read(path, key)
        if ws is None:
            ws = build(chain, h, key)
            ws._write(path)
        _MEMORY[memo] = ws
        return ws

    @classmethod
    def _read(cls, path: Path, key: str) -> Workspace | None:
        try:
            with np.load(path) as f:
                if str(f["key"]) != key:
                    return None
                shape = tuple(int(v) for v in f["shape"])
                grid = np.unpackbits(f["bits"], count=math.prod(shape)).reshape(shape)
                return cls(grid, f["origin"], float(f["resolution"]), float(f["radius"]),
                           f["arm_mount"], key)
        except CACHE_ERRORS:
            return None

    def _write(self, path: Path) -> None:
        write_cache(
            path, key=self.key, shape=np.array(self.grid.shape), bits=np.packbits(self.grid),
            origin=self.origin, resolution=self.resolution, radius=self.radius,
            arm_mount=self.arm_mount,
        )

    # -- queries -----------------------------------------------------------------------------
    def contains(self, points_arm_frame: np.ndarray) -> np.ndarray:
        """(m,) bool: which points (m, 3) in the arm-base frame lie in occupied voxels."""
        P = np.atleast_2d(np.asarray(points_arm_frame, dtype=float))
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"points must have shape (m, 3), got {P.shape}")
        idx = np.floor((P - self.origin) / self.resolution)
        ok = np.all((idx >= 0) & (idx < self.grid.shape), axis=1) & np.all(np.isfinite(P), axis=1)
        out = np.zeros(len(P), dtype=bool)
        i = idx[ok].astype(int)
        out[ok] = self.grid[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def world_T_arm(self, base_pose: np.ndarray) -> np.ndarray:
        """(4, 4) arm-base frame in the world for a base pose (x, y, yaw)."""
        x, y, yaw = _base_pose(base_pose)
        T = np.eye(4)
        c, s = math.cos(yaw), math.sin(yaw)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:2, 3] = (x, y)
        return T @ self.arm_mount

    def to_arm_frame(self, points_world: np.ndarray, base_pose: np.ndarray) -> np.ndarray:
        """(m, 3) world points (m, 3) in the arm-base frame of base pose (x, y, yaw)."""
        T = self.world_T_arm(base_pose)
        return (np.atleast_2d(points_world) - T[:3, 3]) @ T[:3, :3]

    def contains_world(self, points_world: np.ndarray, base_pose: np.ndarray) -> np.ndarray:
        """(m,) bool: which world points lie in W(x) for base pose x = (x, y, yaw)."""
        return self.contains(self.to_arm_frame(points_world, base_pose))

    @property
    def points(self) -> np.ndarray:
        """(p, 3) centres of the occupied voxels with a free neighbour (W's shell), arm frame."""
        if self._points is None:
            g = np.pad(self.grid, 1)
            inner = g[1:-1, 1:-1, 1:-1].copy()
            for axis in range(3):
                for shift in (-1, 1):
                    inner &= np.roll(g, shift, axis=axis)[1:-1, 1:-1, 1:-1]
            shell = np.argwhere(self.grid & ~inner)
            self._points = self.origin + (shell + 0.5) * self.resolution
        return self._points

    def centers(self) -> np.ndarray:
        """(n, 3) centres of every occupied voxel (arm frame)."""
        return self.origin + (np.argwhere(self.grid) + 0.5) * self.resolution

    def points_world(self, base_pose: np.ndarray) -> np.ndarray:
        """(p, 3) `points` moved with the base: the shell of W(x) in the world."""
        T = self.world_T_arm(base_pose)
        return self.points @ T[:3, :3].T + T[:3, 3]


def _base_pose(base_pose: np.ndarray) -> tuple[float, float, float]:
    x = np.asarray(base_pose, dtype=float).reshape(-1)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ValueError(f"base pose must be finite (x, y, yaw), got {x.tolist()}")
    return float(x[0]), float(x[1]), float(x[2])


def build(chain: _Chain, resolution: float, key: str = "") -> Workspace:
    """Sweep the wrist over its joints (batched) and voxelise W at `resolution` (m)."""
    h = resolution
    # Grid over the joints between J1 and the wrist: steps with Σ lever_i step_i / 2 ≤ ε.
    n_grid = chain.wrist - 1
    eps = GRID_ERROR * h
    levers = _levers(chain)
    axes = []
    for i in range(n_grid):
        lo, hi = chain.lower[i + 1], chain.upper[i + 1]
        step = 2.0 * eps / (n_grid * max(levers[i], 1e-9))
        axes.append(np.linspace(lo, hi, max(2, math.ceil((hi - lo) / step) + 1)))
    mesh = np.meshgrid(*axes, indexing="ij") if axes else []
    q = np.stack([m.ravel() for m in mesh], axis=1) if axes else np.zeros((1, 0))
    P = chain.wrist_points(q)  # J1 frame at J1 = 0; J1 turns about its z axis
    lateral = float(np.abs(P[:, 1]).max())
    radius = chain.lever + eps + lateral + h * math.sqrt(3.0) / 2.0
    u, z = P[:, 0], P[:, 2]
    lo1, hi1 = float(chain.lower[0]), float(chain.upper[0])
    # Voxel grid covering the swept set grown by `radius`, in the arm-base frame.
    reach = float(np.abs(u).max()) + radius
    box_j1 = np.array([[sx * reach, sy * reach, zz] for sx in (-1, 1) for sy in (-1, 1)
                       for zz in (z.min() - radius, z.max() + radius)])
    M = chain.base_M_j1
    corners = box_j1 @ M[:3, :3].T + M[:3, 3]
    origin = np.floor(corners.min(axis=0) / h) * h
    shape = tuple(int(v) for v in np.ceil((corners.max(axis=0) - origin) / h))
    idx = np.indices(shape).reshape(3, -1).T
    centers = origin + (idx + 0.5) * h
    local = (centers - M[:3, 3]) @ M[:3, :3]  # voxel centres in J1's frame
    rho = np.hypot(local[:, 0], local[:, 1])
    phi = np.arctan2(local[:, 1], local[:, 0])
    occupied = np.zeros(len(centers), dtype=bool)
    # Wrist points behind J1's axis (u < 0) sweep the same wedge turned by π. A section point
    # (ρ_s, z_s) turned over J1's range comes within d of a centre (ρ, φ, z) at angle gap from
    # the range when d² = (ρ sin gap)² + |(ρ cos gap, z) − (ρ_s, z_s)|² (the law of cosines).
    for side, turn in ((u >= 0, 0.0), (u < 0, math.pi)):
        if not side.any():
            continue
        gap = _angle_gap(phi, lo1 + turn, hi1 + turn)
        d = _section_distance(np.abs(u[side]), z[side], rho * np.cos(gap), local[:, 2], radius,
                              h / 2.0)
        occupied |= d**2 + (rho * np.sin(gap)) ** 2 <= radius**2 + 1e-12
    return Workspace(occupied.reshape(shape), origin, h, radius, chain.mount, key)


def _levers(chain: _Chain) -> list[float]:
    """Bound on the wrist's distance from each gridded joint's axis (m): later translations."""
    out = []
    for i in range(chain.wrist - 1):  # gridded joint i + 1 (J2, J3, …)
        later = chain.placements[i + 1 : chain.wrist]
        out.append(sum(float(np.linalg.norm(M[:3, 3])) for M in later))
    return out


def _section_distance(
    rho_s: np.ndarray, z_s: np.ndarray, rho: np.ndarray, z: np.ndarray, radius: float, g: float
) -> np.ndarray:
    """(n,) a lower bound on the distance (m) from (rho, z) to the samples (rho_s, z_s); inf
    beyond radius + 2g of them.

    Samples are marked on a (rho, z) raster of cell size g and the distance transform gives the
    distance between cell centres; less g√2 (both the point and the sample are within g√2/2 of
    their cell centres) it never exceeds the true distance, so no true neighbour is missed.
    """
    pad = radius + 2 * g
    r0, z0 = float(rho_s.min()) - pad, float(z_s.min()) - pad
    nr = math.ceil((float(rho_s.max()) + pad - r0) / g) + 1
    nz = math.ceil((float(z_s.max()) + pad - z0) / g) + 1
    free = np.full((nz, nr), 255, np.uint8)
    free[((z_s - z0) // g).astype(int), ((rho_s - r0) // g).astype(int)] = 0
    dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * g
    ir, iz = np.floor((rho - r0) / g).astype(int), np.floor((z - z0) / g).astype(int)
    inside = (ir >= 0) & (ir < nr) & (iz >= 0) & (iz < nz)
    out = np.full(len(rho), np.inf)
    out[inside] = np.maximum(dist[iz[inside], ir[inside]] - g * math.sqrt(2.0), 0.0)
    return out


def _angle_gap(phi: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(n,) angular distance (rad, 0 … π) from angles phi to the interval [lo, hi]."""
    if hi - lo >= 2 * math.pi:
        return np.zeros_like(phi)
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    off = np.abs(wrap_angle(phi - mid))
    return np.maximum(off - half, 0.0)


__all__ = ["Workspace", "build", "cache_dir", "write_cache"]
