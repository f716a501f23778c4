"""Observed-free space: a voxel grid over the floor carved by the camera's depth rays.

A voxel is **observed free** once a depth ray has crossed it on its way to a return at least
`surface_margin` plus three standard deviations of the depth noise (`depth_noise` z^2 at depth
z, along the ray) beyond it (2 cm short at 1 m, 6 cm at 2.5 m: no ray carves past the true
surface), or holds a return on the ground (at most `floor_tolerance` plus three standard
deviations of its height plus `pose_error` times its horizontal distance d above `ground_z`:
the floor seen there; the depth noise along its ray moves a return's height by `depth_noise` z
|h| at depth z, h the camera's height above it, an error of the camera's pose angle by about
d `pose_error`; a thing less tall counts as floor, anything taller is an obstacle: 2.5 cm at
0.55 m, 3.6 cm at 1 m from 0.43 m up), and no return off the ground has ever fallen in it, and
every voxel next to it is
carved too: a surface may cross part of a voxel that rays pass through (beside a box's edge, or
a face seen edge-on; the inside of a box is never carved), and a return wins for good. A face
seen head-on so leaves unknown the voxel holding it and, where the rays that reach it stop
short of it, the one in front. A pixel without depth, or with depth outside
`min_depth..max_depth`, carves nothing. Returns on the grasp target (its detected box) occupy
nothing: the robot reaches for it. The volumes given to `mark_free` (the robot's own, at the
start) are free without being seen. Everything else is unknown. Observations do not expire: the
room is taken as static apart from what the camera sees again.

With `ground_standing` (the world model of `perception.extend_to_ground`: whatever the camera
has not seen stands on the ground), a column observed free at its floor is free from the floor
up to its lowest return: nothing unseen can hang above a floor the camera has seen; so is one
whose lowest free run starts on a return (the top of a box seen from above, such as the
grasp target's support), from there up to its next return. Without it, a column is free only
where rays have crossed it.

For planning, the unknown space is a few boxes (`unknown_boxes`): per floor column, the
lowest run of free voxels [lo, hi) is kept (ending at most at `max_height`, rounded inward to
`box_height` steps) and the
column below it and above it is unknown; columns with the same run merge into rectangles.
Space outside every returned box is observed free (or below the ground, or outside the grid).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from perception.boxes import Box
from perception.config import FreeSpaceConfig, PerceptionConfig
from perception.frame import Frame

BELOW_GROUND = 0.2  # m: an unknown column reaches this far below the ground plane


@dataclass(frozen=True)
class Grid:
    """Voxel lattice: `lower` (3,) corner (m), cubic `cell` (m), `shape` (nx, ny, nz)."""

    lower: np.ndarray
    cell: float
    shape: tuple[int, int, int]

    @classmethod
    def over(cls, lower: np.ndarray, upper: np.ndarray, cell: float) -> Grid:
        """The grid covering lower..upper (3,) with voxels of side `cell`."""
        lo, hi = np.asarray(lower, float), np.asarray(upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo) or not cell > 0:
            raise ValueError(f"free-space grid needs lower < upper (3,) and cell > 0, got "
                             f"{lo}, {hi}, {cell}")
        n = np.ceil((hi - lo) / cell - 1e-9).astype(int)
        return cls(lo, float(cell), (int(n[0]), int(n[1]), int(n[2])))

    def index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, 3) voxel indices of points (k, 3) and (k,) whether each lies in the grid."""
        ijk = np.floor((points - self.lower) / self.cell).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.shape)), axis=1)
        return ijk, inside

    def z(self, k: np.ndarray | int) -> np.ndarray:
        """Height (m) of the bottom of voxel layer k."""
        return self.lower[2] + self.cell * np.asarray(k, float)


class FreeSpace:
    """The observed-free voxels of `grid` (see the module text): `carved` and `occupied` (nx,
    ny, nz) bool, free = carved and not occupied."""

    def __init__(self, grid: Grid, config: PerceptionConfig | None = None) -> None:
        self.grid = grid
        self.perception = config or PerceptionConfig()
        self.config: FreeSpaceConfig = self.perception.free_space
        self.carved = np.zeros(grid.shape, dtype=bool)
        self.occupied = np.zeros(grid.shape, dtype=bool)

    @property
    def free(self) -> np.ndarray:
        """(nx, ny, nz) bool: the observed-free voxels: carved, with every neighbour carved
        (a voxel beside one never carved, such as the inside of a box, may hold part of it;
        outside the grid counts as carved), and not occupied."""
        padded = np.pad(self.carved, 1, constant_values=True)
        n = self.carved.shape
        out = ~self.occupied
        for i, j, k in itertools.product(range(3), repeat=3):
            out &= padded[i:i + n[0], j:j + n[1], k:k + n[2]]
        return out

    @classmethod
    def over(cls, lower: np.ndarray, upper: np.ndarray,
             config: PerceptionConfig | None = None) -> FreeSpace:
        cfg = config or PerceptionConfig()
        return cls(Grid.over(lower, upper, cfg.free_space.cell), cfg)

    def mark_free(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Declare every voxel meeting the axis-aligned box lower..upper (3,) free."""
        g = self.grid
        lo = np.clip(np.floor((np.asarray(lower) - g.lower) / g.cell), 0, g.shape).astype(int)
        hi = np.clip(np.ceil((np.asarray(upper) - g.lower) / g.cell), 0, g.shape).astype(int)
        self.carved[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True

    def carve(self, frame: Frame, world_T_camera: np.ndarray, target: Box | None = None) -> None:
        """Carve the rays of every `ray_stride`-th pixel with depth (see the module text);
        returns on the `target` box (the thing to grasp, grown by `cell`) occupy nothing."""
        p = self.perception
        c = self.config
        k = frame.intrinsics
        depth = np.asarray(frame.depth_m, float)[::c.ray_stride, ::c.ray_stride]
        v, u = np.mgrid[0:k.height:c.ray_stride, 0:k.width:c.ray_stride]
        ok = np.isfinite(depth) & (depth >= p.min_depth) & (depth <= p.max_depth)
        z, u, v = depth[ok], u[ok], v[ok]
        cam = np.stack([(u - k.ppx) / k.fx * z, (v - k.ppy) / k.fy * z, z], axis=1)
        T = np.asarray(world_T_camera, float)
        ends = cam @ T[:3, :3].T + T[:3, 3]  # (r, 3) world returns
        origin = T[:3, 3]
        length = np.linalg.norm(ends - origin, axis=1)
        # on the ground: within floor_tolerance plus 3 sigma of the return's height (depth std
        # depth_noise z^2 along the ray, which rises |h| / z per metre of depth, h the return's
        # height below the camera) plus the pose's angular error over its horizontal distance
        rise = np.abs(ends[:, 2] - origin[2])
        d = np.linalg.norm(ends[:, :2] - origin[:2], axis=1)
        ground = ends[:, 2] <= (p.ground_z + c.floor_tolerance + 3.0 * p.depth_noise * z * rise
                                + c.pose_error * d)
        # carved length (m): short of the return by the margin and 3 sigma of its depth along
        # the ray (sigma = depth_noise z^2 in depth, times length / z along the ray)
        reach = length - c.surface_margin - 3.0 * p.depth_noise * z * length
        step = c.step * self.grid.cell
        n = np.maximum(np.ceil(reach / step).astype(np.int64) + 1, 0)
        n[reach <= 0] = 0
        ray = np.repeat(np.arange(len(n)), n)
        first = np.repeat(np.cumsum(n) - n, n)
        t = np.minimum((np.arange(len(ray)) - first) * step, reach[ray]) / length[ray]
        samples = origin + t[:, None] * (ends[ray] - origin)
        _set(self.carved, self.grid, samples)
        _set(self.carved, self.grid, ends[ground])  # the floor seen there
        solid = ends[~ground]
        if target is not None:
            solid = solid[~target.inflated(self.grid.cell).contains(solid)]
        _set(self.occupied, self.grid, solid)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(k,) bool: which points (k, 3) lie in an observed-free voxel."""
        ijk, inside = self.grid.index(np.asarray(points, float).reshape(-1, 3))
        out = np.zeros(len(ijk), dtype=bool)
        i = ijk[inside]
        out[inside] = self.free[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def runs(self) -> tuple[np.ndarray, np.ndarray]:
        """(nx, ny) int layers [lo, hi) of each column's lowest free run (with
        `ground_standing`, a run from the floor or from a return just below it is free up to
        the column's next return),
        ending at most at `max_height`, rounded inward to `box_height` steps (lo == hi: the
        column is unknown)."""
        f = self.free
        nz = f.shape[2]
        any_free = f.any(axis=2)
        lo = np.where(any_free, np.argmax(f, axis=2), 0)
        above = np.arange(nz)[None, None, :] >= lo[..., None]
        gap = above & ~f
        hi = np.where(gap.any(axis=2), np.argmax(gap, axis=2), nz)
        hi = np.where(any_free, hi, 0)
        if self.config.ground_standing:  # a run seen from its bottom up: up to a return
            floor = min(max(int((self.perception.ground_z - self.grid.lower[2])
                                // self.grid.cell), 0), nz - 1)
            seen = (f[:, :, floor] & (lo == 0)) | (any_free & self._on_return(lo))
            hit = self.occupied & (np.arange(nz) >= np.maximum(lo, floor)[..., None])
            top = np.where(hit.any(axis=2), np.argmax(hit, axis=2), nz)
            hi = np.where(seen, top, hi)
        cap = np.floor((self.perception.ground_z + self.config.max_height - self.grid.lower[2])
                       / self.grid.cell)
        hi = np.minimum(hi, max(int(cap), 0))
        s = max(1, round(self.config.box_height / self.grid.cell))
        lo_r = np.where(lo > 0, -(-lo // s) * s, 0)  # up to a step (0 stays: the ground)
        hi_r = np.where(hi < nz, (hi // s) * s, nz)
        empty = hi_r <= lo_r
        return np.where(empty, 0, lo_r), np.where(empty, 0, hi_r)

    def _on_return(self, lo: np.ndarray) -> np.ndarray:
        """(nx, ny) bool: whether layer lo (nx, ny) lies on a return, just above it or above
        one carved voxel on it (the one the every-neighbour rule leaves unknown)."""
        def at(voxels: np.ndarray, k: np.ndarray) -> np.ndarray:
            return np.take_along_axis(voxels, np.maximum(k, 0)[..., None], 2)[..., 0] & (k >= 0)
        return at(self.occupied, lo - 1) | (at(self.carved, lo - 1) & at(self.occupied, lo - 2))

    def unknown_boxes(self) -> list[Box]:
        """Axis-aligned boxes covering every voxel that is not observed free (see the module
        text): below each column's free run down to `BELOW_GROUND` under the ground, above it
        up to the grid's top."""
        g = self.grid
        lo, hi = self.runs()
        nz = g.shape[2]
        bottom = self.perception.ground_z - BELOW_GROUND
        boxes = []
        full = hi == 0  # nothing free in the column
        for below, mask, key in ((True, (lo > 0) | full, np.where(full, nz, lo)),
                                 (False, (hi < nz) & ~full, hi)):
            for i0, i1, j0, j1, layer in _rectangles(mask, key):
                zlo, zhi = (bottom, g.z(layer)) if below else (g.z(layer), g.z(nz))
                lower = np.r_[g.lower[:2] + g.cell * np.array([i0, j0]), zlo]
                upper = np.r_[g.lower[:2] + g.cell * np.array([i1, j1]), zhi]
                boxes.append(Box((lower + upper) / 2, (upper - lower) / 2))
        return boxes


def _set(voxels: np.ndarray, grid: Grid, points: np.ndarray) -> None:
    """Set the voxels holding points (k, 3) (those in the grid)."""
    ijk, inside = grid.index(points)
    ijk = ijk[inside]
    voxels[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True


def _rectangles(mask: np.ndarray, key: np.ndarray) -> list[tuple[int, int, int, int, int]]:
    """Rectangles (i0, i1, j0, j1, key) [i0, i1) x [j0, j1) covering the True cells of mask
    (nx, ny), each of one key value: runs along x per row, merged across consecutive rows."""
    open_: dict[tuple[int, int, int], int] = {}  # (i0, i1, key) -> j0
    out = []
    ny = mask.shape[1]
    for j in range(ny + 1):
        runs: set[tuple[int, int, int]] = set()
        if j < ny:
            col = np.where(mask[:, j], key[:, j], -1)
            cuts = np.flatnonzero(np.diff(np.r_[-1, col, -1]) != 0)
            for a, b in itertools.pairwise(cuts):
                if col[a] >= 0:
                    runs.add((int(a), int(b), int(col[a])))
        for r in [r for r in open_ if r not in runs]:
            out.append((r[0], r[1], open_.pop(r), j, r[2]))
        for r in runs:
            open_.setdefault(r, j)
    return out
