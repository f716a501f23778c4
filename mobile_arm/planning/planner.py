"""Reach-avoid: a corridor of IRIS regions from the robot to the goal region, QP1 waypoints and
set switching, one `ReachAvoidPlanner.step(q)` per control tick (simulation and daemon alike).

1. Travel path. The robot in its travel posture (the arm as it starts) is moved over a grid of
   base poses (x, y; and the heading θ for the rod) by a breadth-first search from the goal
   region. A pose is free when, for every obstacle, the bounding box (in the body frame, with
   the edge points' radii) of the robot's bodies within the obstacle's height range, grown by
   the corridor radius plus half the largest edge-point move between grid neighbours, stays
   clear of the obstacle's footprint (exact separating-axis test), and the robot is inside
   the workspace by `margin` (a turn of the rod: plus its sweep): consecutive poses then sweep
   free space, with room for the regions. A start closer than that to a box may step to a
   neighbour that keeps only ρ (below) from the boxes. When that grid has no path, a refined
   one (`FINE_STEP`) keeps only `waypoint_margin` (plus the sweep in the plane) beyond the
   bodies, in height as in the plane, and separates tilted boxes from the bodies' box exactly
   (3-D separating axes, not by their bounding boxes): narrow doors, low tables, beams.
2. Corridor. Region C_0 is grown by `regions.iris` around the edge points at the first two path
   poses and the robot where it is, with radius ρ = max edge radius + `margin` (half the seeds'
   clearance when that is less than ρ, as on a refined path); the farthest path pose whose edge
   points all lie in it is the overlap pose, whose edge points seed C_1 (with the pose after
   it), and so on until a region holds the path's last pose: consecutive regions share a pose of
   the whole robot. The safe set the filter gets is the region with each obstacle's face moved
   back by the clearance it has (≤ ρ; faces that keep no obstacle out stay), intersected with
   the workspace: it is still free of obstacles, and an edge point of radius r inside the region
   has its ball inside it with ≥ ρ − r to spare.
3. Per tick. In C_i, QP1 puts each edge point's waypoint x_{i+1} in C_i ∩ C_{i+1} (eroded by the
   point's radius and `waypoint_margin`) nearest to that point at the path pose `lookahead`
   beyond the overlap; u_p = k_p (x_{i+1} − x_i) is mapped to joint and base velocities by
   damped least squares over all edge points (a weak pull toward the travel posture on the other
   joints), scaled into the velocity limits. The set switches to C_{i+1} only when every edge
   point is inside it by `switch_margin`. No progress for `stall_time` first drops the lookahead,
   then rebuilds the corridor from where the robot is, at most `max_replans` times.

Outcomes: "reached" (base x, y in the goal region), "no_corridor" (no path or no regions, with
why), "stalled". Units: m, rad, s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mobile_arm.config import Config, load_section, require, within
from mobile_arm.errors import NoRegionError
from mobile_arm.geometry.angles import wrap_angle
from mobile_arm.geometry.box import Box, same_box
from mobile_arm.geometry.polytope import polytope_vertices
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.regions import Region, iris
from mobile_arm.safety.qp import NO_BOUND, OPTIMAL, least_violation, solve_qp
from mobile_arm.safety.safe_sets import Polytope
from mobile_arm.text import plural

FLOOR_DEPTH = 0.1  # m: regions reach this far below z = 0 (the floor carries the base)
LIFT_Z = 1.0  # m: a planar (rod) region is lifted to a prism over |z| ≤ this
GRID_NODES = 90  # at most this many grid steps across the workspace (the step grows beyond)
FINE_STEP = 0.015  # m, the refined travel-path grid (when the coarse one finds no path)
FINE_NODES = 150_000  # at most this many nodes (x, y, heading) on the refined grid
TURN_STEPS = 16  # a quarter turn of the base on the refined grid is checked in this many steps
TURN_EVERY = 3  # the base may turn at every this many-th node of the refined grid (x and y)
LOOK_TOLERANCE = 0.05  # rad: a frontier look turns the base when J1 leaves more than this
# rad: a frontier look's camera bearings, in turn, from the goal's (the camera's field of view
# is ±35°: the robot's footprint at the goal spans more)
LOOK_SWEEP = (0.0, 0.6, -0.6)
RADIUS_HALVINGS = 4  # the first region's IRIS radius is halved at most this often (to ρ/16)


@dataclass(frozen=True)
class PlannerConfig:
    """Reach-avoid planner: gains, margins and limits."""

    k_p: float = 2.0  # 1/s, u_p = k_p (x_{i+1} − x_i)
    posture_gain: float = 1.0  # 1/s, pull of the joints not on the path toward the travel posture
    damping: float = 0.05  # m, least-squares damping of the velocity map
    margin: float = 0.02  # m, regions keep every edge point's ball this far from obstacles
    waypoint_margin: float = 0.015  # m, QP1 waypoints lie this deep inside both regions
    switch_margin: float = 0.01  # m, switch to C_{i+1} when every edge point is this deep in it
    lookahead: float = 0.3  # m along the travel path beyond the overlap pose, for QP1 targets
    grid_step: float = 0.1  # m, travel-path grid over base x, y (coarser for large workspaces)
    heading_step: float = math.pi / 16  # rad, travel-path grid over the rod's heading
    goal_margin: float = 0.05  # m, the travel path ends this deep inside the goal region
    stall_time: float = 2.0  # s without `stall_progress` toward the waypoints is a stall
    stall_progress: float = 0.01  # m, less progress than this within stall_time is a stall
    max_replans: int = 3  # corridors rebuilt after stalls before the run gives up
    max_regions: int = 80  # convex regions one corridor may have at most
    frontier_time: float = 30.0  # s on frontier paths (goal beyond unknown space) before giving up

    def __post_init__(self) -> None:
        for key in ("k_p", "damping", "margin", "grid_step", "heading_step", "stall_time",
                    "stall_progress", "frontier_time"):
            v = getattr(self, key)
            require("planner", key, v, v > 0, "a positive number")
        for key in ("posture_gain", "lookahead", "goal_margin"):
            v = getattr(self, key)
            require("planner", key, v, v >= 0, "a number ≥ 0")
        require("planner", "switch_margin", self.switch_margin,
                0 < self.switch_margin < self.waypoint_margin <= self.margin,
                "0 < switch_margin < waypoint_margin ≤ margin")
        require("planner", "max_replans", self.max_replans, self.max_replans >= 0, "an int ≥ 0")
        require("planner", "max_regions", self.max_regions, self.max_regions >= 1, "an int ≥ 1")
        within("planner", self, {  # physically plausible (1e-9 m or 1e10 m failed only later)
            "k_p": (0.0, 100.0, "1/s"), "damping": (0.0, 1.0, "m"), "margin": (0.0, 0.5, "m"),
            "lookahead": (0.0, 5.0, "m"), "grid_step": (0.01, 1.0, "m"),
            "heading_step": (0.0, math.pi / 2, "rad"), "goal_margin": (0.0, 0.5, "m"),
            "stall_time": (0.0, 600.0, "s"), "stall_progress": (0.0, 0.5, "m"),
            "frontier_time": (0.0, 3600.0, "s")}, low_open=False)

    @classmethod
    def load(cls, path: str | Path | None = None) -> PlannerConfig:
        return load_section("planner", cls, path)


# -- goal ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Goal:
    """Goal region of the base: {xy : A xy ≤ b}, A (m, 2) (rows normalised), b (m,)."""

    A: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        A = np.array(self.A, dtype=float)
        b = np.array(self.b, dtype=float).reshape(-1)
        if A.ndim != 2 or A.shape[1] != 2 or A.shape[0] != len(b) or len(b) < 3:
            raise ValueError(f"Goal needs A (m, 2) and b (m,) with m ≥ 3, got {A.shape}, {b.shape}")
        norms = np.linalg.norm(A, axis=1)
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b)) and np.all(norms > 1e-12)):
            raise ValueError("Goal A and b must be finite with non-zero rows")
        object.__setattr__(self, "A", A / norms[:, None])
        object.__setattr__(self, "b", b / norms)

    @classmethod
    def from_box(cls, lower: Sequence[float], upper: Sequence[float]) -> Goal:
        """The rectangle lower ≤ xy ≤ upper."""
        lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        if lo.shape != (2,) or hi.shape != (2,) or not np.all(hi > lo):
            raise ValueError(f"goal box needs lower < upper, both (2,), got {lo} and {hi}")
        return cls(np.vstack([np.eye(2), -np.eye(2)]), np.concatenate([hi, -lo]))

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray | bool:
        """Whether xy (2,) (or each of (k, 2)) lies inside, `margin` (m) deep."""
        P = np.asarray(xy, dtype=float)
        inside = np.all(P.reshape(-1, 2) @ self.A.T <= self.b - margin, axis=1)
        return bool(inside[0]) if P.ndim == 1 else inside


# -- the robot seen by the planner ---------------------------------------------------------------
class _Body:
    """Which joints of `robot` move it over the plane (base x, y; the rod's heading), its edge
    points in n = 2 or 3 dimensions and its bodies' boxes in the body frame."""

    def __init__(self, robot: MobileArm, dim: int) -> None:
        names = robot.joint_names
        xy = ("base_x", "base_y") if "base_x" in names else ("x", "y")
        if not set(xy) <= set(names):
            raise ValueError(f"the planner needs base x, y joints; the model has {list(names)}")
        self.robot, self.dim = robot, dim
        self.xy = np.array([robot.index(n) for n in xy])
        self.heading = robot.index("theta") if "theta" in names else None
        self.guide = np.r_[self.xy, [] if self.heading is None else [self.heading]].astype(int)
        self.radius = float(robot.edge_radii.max())

    def yaw(self, q: np.ndarray) -> float:
        return float(q[self.heading]) if self.heading is not None else self.robot.base_yaw(q)

    def points(self, q: np.ndarray) -> np.ndarray:
        """(k, dim) edge points at q."""
        return self.robot.positions(q)[:, : self.dim]

    def parts(self, q: np.ndarray) -> np.ndarray:
        """(p, 6) bounding boxes in the body frame at q of the robot's bodies (each link, each
        box of corner points, each other edge point), with the edge points' radii: x lo, y lo,
        x hi, y hi, z lo, z hi (m). A body's points are in its box, so an obstacle out of a
        body's height range is clear of that body."""
        P = self.robot.positions(q)
        c, s = math.cos(self.yaw(q)), math.sin(self.yaw(q))
        local = (P[:, :2] - q[self.xy]) @ np.array([[c, -s], [s, c]])
        r = self.robot.edge_radii[:, None]
        z = P[:, 2:3] if P.shape[1] > 2 else np.zeros((len(P), 1))
        groups = [np.array(link) for link in self.robot.links]
        groups += [np.asarray(idx) for idx in self.robot.boxes.values()]
        used = set(np.concatenate(groups).tolist()) if groups else set()
        groups += [np.array([k]) for k in range(len(P)) if k not in used]
        return np.array([np.r_[(local[g] - r[g]).min(axis=0), (local[g] + r[g]).max(axis=0),
                               (z[g] - r[g]).min(), (z[g] + r[g]).max()] for g in groups])


def _bounds(parts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The bounding box of `parts` (Body.parts): centre (2,), half sizes (2,), z lo, z hi."""
    lo, hi = parts[:, 0:2].min(axis=0), parts[:, 2:4].max(axis=0)
    return (lo + hi) / 2, (hi - lo) / 2, float(parts[:, 4].min()), float(parts[:, 5].max())


# -- travel path ----------------------------------------------------------------------------------
@dataclass
class TravelPath:
    """Poses of the robot in its travel posture from the start to the goal region: `ok`, `reason`
    (why not), `configurations` (T, nq) of the model."""

    ok: bool
    reason: str
    configurations: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    frontier: bool = False  # the path ends at the observed-free pose nearest the goal
    refined: bool = False  # on the refined grid: its poses may keep less than ρ from the boxes


def travel_path(
    robot: MobileArm,
    q: np.ndarray,
    goal: Goal,
    obstacles: Sequence[Box],
    lower: np.ndarray,
    upper: np.ndarray,
    config: PlannerConfig | None = None,
    unknown: Sequence[Box] = (),
    refine: bool = True,
) -> TravelPath:
    """Grid path of the robot, posture fixed at q, from q's base pose into `goal` (see module),
    clear of `obstacles` and of the boxes of space not observed free (`unknown`). When only
    the unknown space blocks it, the path to the reachable pose nearest the goal (in grid steps
    through poses clear of the obstacles alone; if that is no nearer the goal's centre than the
    start, the one nearest it): a `frontier` path, from whose end the camera sees on.

    The grid step is `grid_step` (coarser for large workspaces: `GRID_NODES`) with the regions'
    full clearance. When that finds no path and `refine`, a fine grid (`FINE_STEP`, coarser
    beyond `FINE_NODES` nodes) keeps only `waypoint_margin` beyond the robot's bodies (the
    regions then shrink their radius to the path's clearance), in height as in the plane, and
    checks tilted boxes exactly (3-D separating axes): narrow doors, low tables, tilted beams."""
    cfg = config or PlannerConfig()
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    body = _Body(robot, len(lower))
    q = robot.check_configuration(q)
    start_parts = body.parts(q)
    _, _, z_lo, z_hi = _bounds(start_parts)
    if len(lower) == 3 and not (z_lo >= lower[2] - FLOOR_DEPTH and z_hi + cfg.margin <= upper[2]):
        return TravelPath(False, f"the robot (z from {z_lo:.3f} to {z_hi:.3f} m with its radii) "
                          f"does not fit between the workspace's z bounds {lower[2]}..{upper[2]} "
                          f"with the planner's {cfg.margin:g} m margin")
    span = upper[:2] - lower[:2]
    coarse = max(cfg.grid_step, float(np.max(span)) / GRID_NODES)
    turns = 1 if body.heading is None else 2 * math.pi / cfg.heading_step
    fine = max(FINE_STEP, math.sqrt(float(np.prod(span)) * turns / FINE_NODES))
    steps = [(coarse, False)] + ([(fine, True)] if refine and fine <= coarse / 2 else [])
    postures = _postures(robot, q) if refine else [q]
    turns = len(steps) > 1 and body.heading is None and "base_yaw" in robot.joint_names
    first, best = None, None  # the failure to report; a frontier path a finer grid may beat
    for turning in (False, True) if turns else (False,):
        for posture in postures:
            parts = start_parts if posture is q else body.parts(posture)
            for step, tight in steps[1:] if turning else steps:
                path = _grid_path(body, posture, parts, goal, tuple(obstacles), tuple(unknown),
                                  lower, upper, cfg, step, tight, turning)
                if path.ok:
                    path.configurations[0] = q
                    if not path.frontier:
                        return path
                    best = path if best is None or _nearer(goal, path, best, body.xy) else best
                    continue
                first = path if first is None or (tight and posture is q and not turning) \
                    else first
            if best is not None:
                return best
    assert first is not None
    if len(steps) == 1 and len(postures) == 1:
        return first
    also = [f"none on the {coarse:.3g} m grid with the regions' full clearance either"]
    also += ["nor with the arm folded (its joints at 0)"] if len(postures) > 1 else []
    also += ["nor turning the base by quarter turns"] if turns else []
    refined = " (the refined grid keeps [planner] waypoint_margin and half a step's sweep; "
    return TravelPath(False, first.reason + (refined if len(steps) > 1 else " (")
                      + ", ".join(also) + ")")


def _nearer(goal: Goal, a: TravelPath, b: TravelPath, xy: np.ndarray) -> bool:
    """Whether path a ends nearer the goal region's centre than path b (base x, y: joints
    `xy` (2,) of their configurations)."""
    centre = polytope_vertices(goal.A, goal.b).mean(axis=0)
    return bool(np.linalg.norm(a.configurations[-1, xy] - centre)
                < np.linalg.norm(b.configurations[-1, xy] - centre))


def _postures(robot: MobileArm, q: np.ndarray) -> list[np.ndarray]:
    """Travel postures to try from q (nq,): q's own, then (if different) the arm folded: its
    joints at 0 (within their limits), the base where q has it."""
    arm = [i for i, n in enumerate(robot.joint_names) if n.startswith("joint")]
    folded = q.copy()
    folded[arm] = np.clip(0.0, robot.lower[arm], robot.upper[arm])
    return [q] if np.allclose(folded, q) else [q, folded]


def _grid_path(body: _Body, q: np.ndarray, parts: np.ndarray, goal: Goal,
               obstacles: tuple[Box, ...],
               unknown: tuple[Box, ...], lower: np.ndarray, upper: np.ndarray,
               cfg: PlannerConfig, step: float, tight: bool,
               turning: bool = False) -> TravelPath:
    """`travel_path` on one grid of `step` (m): keeping the regions' radius plus the sweep
    beyond the robot's bounding boxes in the plane and in height, tilted boxes by their
    bounding boxes; or, `tight`, `waypoint_margin` plus the sweep in the plane and
    `waypoint_margin` in height, tilted boxes exactly. `turning` (the mobile arm's base yaw):
    the base's heading is the start's or a quarter, half or three-quarter turn from it, and
    it turns in place (checked in `TURN_STEPS` steps per quarter turn) at every
    `TURN_EVERY`-th node where the turn's sweep is clear."""
    robot = body.robot
    center, half, _, _ = _bounds(parts)
    axes = [_axis(q[i], lower[k], upper[k], step) for k, i in enumerate(body.xy)]
    reach = float(np.linalg.norm(np.abs(center) + half))  # farthest point of the box from xy
    sweep = step * math.sqrt(2.0)
    if turning:  # quarter turns of the base, each a layer of the grid
        axes.append(body.yaw(q) + np.arange(4) * math.pi / 2)
    elif body.heading is None:
        axes.append(np.array([body.yaw(q)]))  # one heading: the base keeps its yaw
    else:
        j = body.heading
        axes.append(_axis(q[j], max(robot.lower[j], q[j] - math.pi),
                          min(robot.upper[j], q[j] + math.pi), cfg.heading_step))
        sweep += reach * cfg.heading_step
    # beyond the box, which holds the radii
    least = cfg.waypoint_margin if tight else body.radius + cfg.margin
    clearance = least + sweep / 2
    height = least if tight else clearance
    # The workspace is convex: a translation between two poses inside it stays inside, so only
    # a turn (the rod's heading steps) needs room beyond `margin` at the bounds.
    room = cfg.margin + (0.0 if body.heading is None else reach * cfg.heading_step / 2)
    sat = _Clearance(axes, center, half, parts, room, lower, upper, exact=tight)
    free = sat.free(obstacles + unknown, clearance, height)
    turn = None
    if turning:  # turn[i, j, l]: the base turns from layer l to l + 1 (mod 4) at node i, j
        dtheta = math.pi / 2 / TURN_STEPS
        headings = body.yaw(q) + np.arange(4 * TURN_STEPS) * dtheta
        sub = [axes[0][::TURN_EVERY], axes[1][::TURN_EVERY], headings]
        turning_free = _Clearance(sub, center, half, parts, cfg.margin + reach * dtheta / 2,
                                  lower, upper, exact=True).free(
            obstacles + unknown, least + reach * dtheta / 2, height)
        quarter = np.roll(turning_free, -TURN_STEPS, axis=2)[..., :: TURN_STEPS]  # ends
        spans = turning_free.reshape(*turning_free.shape[:2], 4, TURN_STEPS).all(axis=-1)
        turn = np.zeros(free.shape, dtype=bool)
        turn[::TURN_EVERY, ::TURN_EVERY] = spans & quarter
    here = [q[i] for i in body.xy] + [body.yaw(q)]
    start = tuple(int(np.argmin(np.abs(a - x))) for a, x in zip(axes, here, strict=True))
    cramped = "" if free[start] else (
        f" (the start itself is within the planning clearance, {clearance:.3f} m beyond the "
        "robot's bounding box, of an obstacle or the workspace bounds)")
    if not free[start]:  # the robot is there (coal checks its real clearance): let it step
        # to a neighbour that keeps only the least clearance, without the sweep allowance
        tight_free = sat.free(obstacles + unknown, least, min(least, height))
        near = np.zeros_like(free)
        near[start] = True
        free |= _shifted_or(near, 2) & tight_free
        free[start] = True
    xy = np.stack(np.meshgrid(axes[0], axes[1], indexing="ij"), axis=-1)
    in_goal = _in_goal(goal, xy, cfg.goal_margin)[..., None]
    if not in_goal.any():
        return TravelPath(False, f"no base position of the {step:.3g} m grid over the workspace "
                          "lies in the goal region: it is outside the workspace or too small")
    goal_nodes = free & in_goal
    if not goal_nodes.any() and not unknown:
        return TravelPath(False, f"the goal region is blocked: no base position of the "
                          f"{step:.3g} m grid in it keeps the robot (in its travel posture) "
                          f"{clearance:.3f} m beyond its bounding box clear of every obstacle and "
                          f"{room:.3f} m inside the workspace")
    dist = _wavefront(free, goal_nodes, turn)
    frontier = False
    if not np.isfinite(dist[start]) and unknown:
        seen = sat.free(obstacles, clearance, height)
        hope = _wavefront(seen | free, (seen | free) & in_goal, turn)
        reach_ = np.isfinite(_wavefront(free, _at(free.shape, start), turn))
        if np.isfinite(hope[reach_]).any():
            nearest = np.where(reach_, hope, np.inf)
            end = np.unravel_index(int(np.argmin(nearest)), free.shape)
            aim = xy[in_goal[..., 0]].mean(axis=0)
            crow = np.linalg.norm(xy - aim, axis=-1)[..., None] + np.zeros(free.shape)
            if crow[end] >= crow[start]:  # the hoped-for way leads away: as the crow flies
                end = np.unravel_index(int(np.argmin(np.where(reach_, crow, np.inf))),
                                       free.shape)
            dist, frontier = _wavefront(free, _at(free.shape, end), turn), True
    if not np.isfinite(dist[start]):
        return TravelPath(False, "no collision-free path for the robot (in its travel posture) "
                          f"from the start to the goal region on the {step:.3g} m grid keeping "
                          f"{clearance:.3f} m beyond its bounding box from every obstacle"
                          + cramped)
    nodes = np.array(_descend(dist, start, turn))
    Q = np.repeat(q[None], len(nodes), axis=0)
    for a, i, column in zip(axes, body.guide, nodes.T, strict=False):
        Q[:, i] = a[column]
    if turning:
        Q = _turned(Q, nodes[:, 2], robot.index("base_yaw"), body.yaw(q))
    Q[0] = q
    why = ("the goal region lies beyond space not observed free: to the nearest observed-free "
           "approach" if frontier else "")
    return TravelPath(True, why, Q, frontier, refined=tight)


def _at(shape: tuple[int, ...], node: tuple[int, ...]) -> np.ndarray:
    """Bool grid of `shape`, True at `node` only."""
    out = np.zeros(shape, dtype=bool)
    out[node] = True
    return out


def _axis(x0: float, lo: float, hi: float, step: float) -> np.ndarray:
    """Grid coordinates x0 + k step within [lo, hi], and x0 itself."""
    k = np.arange(math.ceil((lo - x0) / step), math.floor((hi - x0) / step) + 1)
    return x0 + step * np.union1d(k, [0])


def _in_goal(goal: Goal, xy: np.ndarray, margin: float) -> np.ndarray:
    """Grid nodes `margin` deep in the goal, or less deep (never on its edge, which the robot
    would approach without entering) for a goal region narrower than twice the margin."""
    flat = xy.reshape(-1, 2)
    for depth in (margin, margin / 2, margin / 5, margin / 20):
        inside = np.asarray(goal.contains(flat, depth))
        if inside.any():
            break
    return inside.reshape(xy.shape[:-1])


def _footprints(obstacles: Sequence[Box]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Obstacles as planar rectangles: centres (B, 2), half sizes (B, 2), rotations (B, 2, 2) and
    z ranges (B, 2). A box turned about z keeps its exact footprint; any other rotation is
    covered by the axis-aligned rectangle around its corners. Planar boxes span all heights."""
    centers, halves, rots, zs = [], [], [], []
    for b in obstacles:
        if b.dim == 2:
            centers.append(b.center), halves.append(b.half_sizes), rots.append(b.rotation)
            zs.append((-np.inf, np.inf))
            continue
        C = b.corners()
        zs.append((C[:, 2].min(), C[:, 2].max()))
        if abs(b.rotation[2, 2]) > 1 - 1e-9:
            centers.append(b.center[:2]), halves.append(b.half_sizes[:2])
            rots.append(b.rotation[:2, :2] * np.sign(b.rotation[2, 2]))
        else:
            lo, hi = C[:, :2].min(axis=0), C[:, :2].max(axis=0)
            centers.append((lo + hi) / 2), halves.append((hi - lo) / 2), rots.append(np.eye(2))
    n = len(centers)
    return (np.array(centers).reshape(n, 2), np.array(halves).reshape(n, 2),
            np.array(rots).reshape(n, 2, 2), np.array(zs).reshape(n, 2))


def _tilted(box: Box) -> bool:
    """Whether a 3-D box is turned about more than the z axis."""
    return box.dim == 3 and abs(box.rotation[2, 2]) <= 1 - 1e-9


class _Clearance:
    """Grid poses (x (nx,), y (ny,), heading (nh,) axes) of the robot: its rectangle (`center`,
    `half` in the body frame) grown by `room` inside the workspace, and its bodies' boxes
    (`parts`, Body.parts) clear of boxes (`free`). With `exact`, a tilted box is tested
    against the bodies' box by 3-D separating axes; else by its footprint and height range."""

    def __init__(self, axes: list[np.ndarray], center: np.ndarray, half: np.ndarray,
                 parts: np.ndarray, room: float, lower: np.ndarray, upper: np.ndarray,
                 exact: bool) -> None:
        self.x, self.y = axes[0][:, None, None], axes[1][None, :, None]
        c, s = np.cos(axes[2]), np.sin(axes[2])
        self.R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (nh, 2, 2)
        offset = self.R @ center  # (nh, 2)
        extent = np.abs(self.R) @ (half + room)  # (nh, 2) half widths along x, y
        x, y = self.x, self.y
        self.inside = ((x + offset[:, 0] - extent[:, 0] >= lower[0])
                       & (x + offset[:, 0] + extent[:, 0] <= upper[0])
                       & (y + offset[:, 1] - extent[:, 1] >= lower[1])
                       & (y + offset[:, 1] + extent[:, 1] <= upper[1]))
        self.parts, self.exact = parts, exact

    def free(self, obstacles: Sequence[Box], clearance: float, height: float) -> np.ndarray:
        """Bool grid (nx, ny, nh): inside the workspace, and for every obstacle the box around
        the parts within its height range (± `height`), grown by `clearance` in the plane
        (and `height` in z for an exactly tested tilted box), disjoint from it."""
        free = self.inside.copy()
        oc, oh, oR, oz = _footprints(obstacles)
        parts = self.parts
        for j, box in enumerate(obstacles):
            near = parts[(parts[:, 4] <= oz[j, 1] + height) & (parts[:, 5] >= oz[j, 0] - height)]
            if not len(near):
                continue  # above or below every body of the robot
            lo, hi = near[:, 0:2].min(axis=0), near[:, 2:4].max(axis=0)
            half = (hi - lo) / 2 + clearance
            if self.exact and _tilted(box):
                z = np.array([near[:, 4].min(), near[:, 5].max()])
                free &= self._apart(box, np.r_[(lo + hi) / 2, z.mean()],
                                    np.r_[half, (z[1] - z[0]) / 2 + height])
                continue
            offset = self.R @ ((lo + hi) / 2)  # (nh, 2)
            # Separating axes (nh, 4, 2): the robot's two and the obstacle's two.
            axis = np.concatenate([np.swapaxes(self.R, 1, 2),
                                   np.broadcast_to(oR[j].T, self.R.shape)], 1)
            reach = np.abs(axis @ self.R) @ half + np.abs(axis @ oR[j]) @ oh[j]  # (nh, 4)
            base = np.einsum("hki,hi->hk", axis, oc[j] - offset)  # axis · (c_obstacle − offset)
            free &= self._separated(base, axis, reach)
        return free

    def _apart(self, box: Box, center: np.ndarray, half: np.ndarray) -> np.ndarray:
        """Bool grid: the box (`center`, `half` (3,) in the body frame) disjoint from the 3-D
        `box` (15 separating axes: each box's three and their nine cross products)."""
        nh = len(self.R)
        R = np.zeros((nh, 3, 3))
        R[:, :2, :2], R[:, 2, 2] = self.R, 1.0
        B = np.broadcast_to(box.rotation, R.shape)
        cross = np.cross(np.swapaxes(R, 1, 2)[:, :, None], np.swapaxes(B, 1, 2)[:, None])
        axis = np.concatenate([np.swapaxes(R, 1, 2), np.swapaxes(B, 1, 2),
                               cross.reshape(nh, 9, 3)], 1)  # (nh, 15, 3)
        reach = np.abs(axis @ R) @ half + np.abs(axis @ B) @ box.half_sizes  # (nh, 15)
        base = np.einsum("hki,hi->hk", axis, box.center - R @ center)
        return self._separated(base, axis, reach)

    def _separated(self, base: np.ndarray, axis: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """Bool grid: some axis (nh, a, ≥2) with |base − (x, y)·axis| > reach (base, reach
        (nh, a): the obstacle's centre and both extents along each axis)."""
        gap = np.abs(base[None, None] - self.x[..., None] * axis[:, :, 0]
                     - self.y[..., None] * axis[:, :, 1])  # (nx, ny, nh, a)
        return np.any(gap > reach, axis=-1)


def _turned(Q: np.ndarray, layers: np.ndarray, yaw: int, yaw0: float) -> np.ndarray:
    """Path Q (T, nq) with the base yaw (joint `yaw`) of each pose's quarter-turn layer (T,)
    from `yaw0`, unwrapped, and `TURN_STEPS` poses turning in place at each change of layer."""
    rows, heading = [Q[0]], yaw0
    for k in range(1, len(Q)):
        turn = int((layers[k] - layers[k - 1] + 1) % 4) - 1  # -1, 0 or +1 quarter turn
        for i in range(1, TURN_STEPS if turn else 1):
            row = Q[k - 1].copy()
            row[yaw] = heading + turn * i * math.pi / 2 / TURN_STEPS
            rows.append(row)
        heading += turn * math.pi / 2
        row = Q[k].copy()
        row[yaw] = heading
        rows.append(row)
    return np.array(rows)


def _shifted_or(mask: np.ndarray, axes: int | None = None) -> np.ndarray:
    """mask dilated by one grid step in every direction (diagonals included) of its first
    `axes` axes (all by default), no wrap."""
    out = mask.copy()
    for axis in range(mask.ndim if axes is None else axes):
        grown = out.copy()
        lead = [slice(None)] * mask.ndim
        trail = [slice(None)] * mask.ndim
        lead[axis], trail[axis] = slice(1, None), slice(None, -1)
        grown[tuple(lead)] |= out[tuple(trail)]
        grown[tuple(trail)] |= out[tuple(lead)]
        out = grown
    return out


def _wavefront(free: np.ndarray, goal: np.ndarray, turn: np.ndarray | None = None
               ) -> np.ndarray:
    """Grid steps from each free node to the nearest goal node through free nodes (inf if
    none); neighbours include diagonals. With `turn` (bool, free's shape (nx, ny, L)), the
    last axis is a ring of layers: a node's neighbours are those of its layer in x, y, and
    the next layer's (previous layer's) node where `turn` (the previous layer's `turn`)."""
    dist = np.full(free.shape, np.inf)
    frontier = goal & free
    reached = frontier.copy()
    level = 0
    while frontier.any():
        dist[frontier] = level
        if turn is None:
            grown = _shifted_or(frontier)
        else:
            grown = (_shifted_or(frontier, 2) | np.roll(frontier & turn, 1, axis=2)
                     | (np.roll(frontier, -1, axis=2) & turn))
        grown &= free & ~reached
        reached |= grown
        frontier = grown
        level += 1
    return dist


def _descend(dist: np.ndarray, start: tuple[int, ...], turn: np.ndarray | None = None
             ) -> list[tuple[int, ...]]:
    """Nodes from `start` to a goal node, each a neighbour one step nearer (`turn`: see
    `_wavefront`); keeps heading and direction when it can (straight moves first, then the
    previous move)."""
    shape = np.array(dist.shape)
    moves = np.array(np.meshgrid(*[[-1, 0, 1]] * dist.ndim, indexing="ij")).reshape(dist.ndim, -1).T
    if turn is not None:  # moves in x, y within a layer, or to a neighbouring layer in place
        moves = moves[(moves[:, 2] == 0) | np.all(moves[:, :2] == 0, axis=1)]
    moves = moves[np.any(moves != 0, axis=1)]
    moves = moves[np.argsort(np.abs(moves).sum(axis=1), kind="stable")]
    node, last = np.array(start), None
    path = [tuple(int(i) for i in node)]
    while dist[tuple(node)] > 0:
        order = moves if last is None else np.vstack([last[None], moves])
        for m in order:
            nxt = node + m
            if turn is not None:
                nxt[2] %= shape[2]
                if m[2] and not turn[tuple(node if m[2] > 0 else nxt)]:
                    continue
            inside = np.all(nxt >= 0) and np.all(nxt < shape)
            if inside and dist[tuple(nxt)] == dist[tuple(node)] - 1:
                node, last = nxt, m
                break
        path.append(tuple(int(i) for i in node))
    return path


# -- corridor -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CorridorRegion:
    """One region of the corridor: the IRIS `region`, the filter's `safe_set` (3-D Polytope),
    `exit` (index of the path pose shared with the next region, or the last pose) and the
    IRIS time (ms)."""

    region: Region
    safe_set: Polytope
    exit: int
    iris_ms: float


@dataclass
class Corridor:
    """Regions C_0..C_N along a travel path; `reason` says why it is empty."""

    regions: list[CorridorRegion]
    path: np.ndarray  # (T, nq) travel path
    points: np.ndarray  # (T, k, 3) edge points along the path
    reason: str = ""
    frontier: bool = False  # the path ends short of the goal, where observed-free space ends


def safe_set(region: Region, obstacles: Sequence[Box], rho: float, lower: np.ndarray,
             upper: np.ndarray) -> Polytope | None:
    """The filter's 3-D safe set from an IRIS region eroded by `rho`: each face that keeps an
    obstacle out is moved back by that obstacle's clearance (≤ rho), then the workspace bounds
    are added. None if an obstacle is kept out by no face (the region may touch it)."""
    A, b = region.A, region.b
    shift = np.full(len(b), np.inf)
    for box in obstacles:
        excess = (box.corners() @ A.T).min(axis=0) - b  # (m,) how far beyond each face
        i = int(np.argmax(excess))
        if excess[i] < 0:
            return None
        shift[i] = min(shift[i], excess[i])
    b = b + np.where(np.isinf(shift), 0.0, np.minimum(shift, rho))
    n = A.shape[1]
    if n == 2:
        A = np.hstack([A, np.zeros((len(b), 1))])
        lo3, hi3 = np.r_[lower, -LIFT_Z], np.r_[upper, LIFT_Z]
    else:
        lo3, hi3 = np.r_[lower[:2], lower[2] - FLOOR_DEPTH], np.asarray(upper, float)
    A = np.vstack([A, np.eye(3), -np.eye(3)])
    return Polytope(A, np.concatenate([b, hi3, -lo3]))


def seed_radius(points: np.ndarray, boxes: Sequence[Box], rho: float) -> float:
    """The erosion radius of a region seeded at the robot's points (k, n): `rho`, or half
    the robot's clearance from the boxes when that is less (its safe set is still free)."""
    gap = min((float(np.min(b.distance(points))) for b in boxes), default=np.inf)
    return rho if gap > rho else gap / 2


def iris_lower(lower: np.ndarray) -> np.ndarray:
    """The regions' lower bound: the workspace's, `FLOOR_DEPTH` lower in z (3-D)."""
    lo = np.array(lower, float)
    if len(lo) == 3:
        lo[2] -= FLOOR_DEPTH
    return lo


def clear_of(S: Polytope, boxes: Sequence[Box], tol: float = 1e-9) -> bool:
    """Whether the 3-D polytope S misses every 3-D box: all its corners beyond one face of S,
    else an LP (the least violation of S's and the box's faces together) finds no common
    point within `tol` (m). A failed LP counts as a common point."""
    boxes = [b for b in boxes]
    if not boxes:
        return True
    corners = np.array([b.corners() for b in boxes])  # (B, 8, 3)
    beyond = (corners @ S.A.T >= S.b).all(axis=1).any(axis=1)
    for j in np.flatnonzero(~beyond):
        box = boxes[j]
        local = box.rotation.T @ box.center
        C = np.vstack([S.A, box.rotation.T, -box.rotation.T])
        up = np.concatenate([S.b, local + box.half_sizes, box.half_sizes - local])
        lo, hi = corners[j].min(axis=0), corners[j].max(axis=0)
        t, _ = least_violation(C, up, lo, hi)
        if not tol < t < np.inf:
            return False
    return True


# -- the per-tick planner -----------------------------------------------------------------------
@dataclass
class PlanStep:
    """One tick's plan: nominal command `u_nominal` (nv,) for the filter with `safe_set`, the
    corridor region it is in, and whether the run is over (`done`, `outcome`, `reason`)."""

    u_nominal: np.ndarray
    safe_set: Polytope | None
    region_index: int
    done: bool = False
    outcome: str | None = None
    reason: str = ""


class ReachAvoidPlanner:
    """Corridor + QP1 waypoints + set switching for `robot` toward `goal` inside lower..upper
    (n = 2 for a planar robot such as the rod, 3 for the mobile arm); see the module text."""

    def __init__(self, robot: MobileArm, goal: Goal, lower: np.ndarray, upper: np.ndarray,
                 config: Config | None = None, planner: PlannerConfig | None = None) -> None:
        self.robot, self.goal = robot, goal
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.body = _Body(robot, len(self.lower))
        config = config or robot.config
        self.cfg = planner or config.section("planner", PlannerConfig)
        self.dt = config.filter.dt
        self.filter_margin = config.filter.margin
        self.gamma = config.filter.gamma  # 1/s, the filter's class-K gain (`enters`)
        self.rho = self.body.radius + self.cfg.margin
        self.obstacles: tuple[Box, ...] = ()
        self.unknown: tuple[Box, ...] = ()  # boxes of space not observed free
        self.corridor: Corridor | None = None
        self.index = 0
        self.replans = 0
        self.posture: np.ndarray | None = None  # travel posture: q at the first step
        self.iris_ms: list[float] = []
        self._waypoints: np.ndarray | None = None
        self._lookahead = self.cfg.lookahead
        self._best, self._best_tick, self._tick = np.inf, 0, 0
        self._stale = True
        self._limit: int | None = None  # regions beyond this one are not checked on the map
        self._looking = False  # stalled on a frontier path: turning the camera to the goal
        # With `deferred`, a stall's rebuild is not done in `step`: `rebuild_wanted` asks the
        # caller for one (`replan` without a corridor to keep, then `adopt`).
        self.deferred = False
        self.rebuild_wanted = False
        self._frontier_ticks = 0  # ticks spent on frontier paths
        self._sweep = 0  # the frontier look's bearing (index into LOOK_SWEEP)
        self._goal_centre = polytope_vertices(goal.A, goal.b).mean(axis=0)

    # -- obstacles and corridor ------------------------------------------------------------------
    def update_obstacles(self, boxes: Sequence[Box], unknown: Sequence[Box] = ()) -> None:
        """Use these obstacles and boxes of space not observed free from now on; the corridor
        is rebuilt at the next step when they changed."""
        boxes, unknown = self._checked(boxes), self._checked(unknown)
        if not (_same(boxes, self.obstacles) and _same(unknown, self.unknown)):
            self.obstacles, self.unknown, self._stale = boxes, unknown, True

    def _checked(self, boxes: Sequence[Box]) -> tuple[Box, ...]:
        boxes = tuple(boxes)
        bad = [i for i, b in enumerate(boxes) if b.dim != len(self.lower)]
        if bad:
            raise ValueError(f"obstacles {bad} are not {len(self.lower)}-D boxes")
        return boxes

    def current_set_clear(self, boxes: Sequence[Box]) -> bool:
        """Whether the safe set the robot is in misses every box (3-D; exact, `clear_of`);
        False before there is a corridor."""
        c = self.corridor
        return c is not None and bool(c.regions) and clear_of(c.regions[self.index].safe_set,
                                                              boxes)

    def hold(self, boxes: Sequence[Box], unknown: Sequence[Box] = ()) -> None:
        """Use these obstacles from now on without a rebuild: the current safe set misses them
        (`current_set_clear`), so the robot stays in it, switching to no further region,
        until `adopt` switches in a corridor built on them."""
        self.obstacles, self.unknown = self._checked(boxes), self._checked(unknown)
        self._limit = self.index

    def adopt(self, corridor: Corridor, q: np.ndarray,
              velocity: np.ndarray | None = None) -> bool | None:
        """Switch to `corridor` (from `replan` on the current obstacles) between ticks if the
        robot at q, moving at `velocity` (nv,) (None: at rest), can enter its first safe set
        (`enters`; the current corridor: all its regions are valid again): True; False if
        not; None if it has no regions (the next step ends the run with its reason)."""
        if corridor is self.corridor:
            self._limit = None
            return True
        if not corridor.regions:
            self.corridor, self._stale = corridor, False
            return None
        if not self.enters(corridor.regions[0].safe_set, q, velocity):
            return False
        self.corridor, self._limit, self._stale, self._looking = corridor, None, False, False
        self._travel_posture()
        self.index, self._waypoints, self._lookahead = 0, None, self.cfg.lookahead
        self._reset_stall()
        return True

    def replan(self, q: np.ndarray, robot: MobileArm, obstacles: tuple[Box, ...],
               unknown: tuple[Box, ...], corridor: Corridor | None, index: int) -> Corridor:
        """Off the control thread: `corridor` itself if it is no frontier path and its safe
        sets from `index` on all miss the obstacles and unknown boxes, else a new one
        (`build` from q with `robot`, a model with its own FK data)."""
        if corridor is not None and corridor.regions and not corridor.frontier:
            everything = obstacles + unknown
            if all(clear_of(r.safe_set, everything) for r in corridor.regions[index:]):
                return corridor
        return self.build(q, robot, obstacles, unknown)

    def build(self, q: np.ndarray, robot: MobileArm | None = None,
              obstacles: tuple[Box, ...] | None = None,
              unknown: tuple[Box, ...] | None = None) -> Corridor:
        """Travel path and regions from configuration q (see the module text), on the planner's
        obstacles (or those given); `robot`: a model with its own FK data, off the control
        thread."""
        robot = robot or self.robot
        obstacles = self.obstacles if obstacles is None else obstacles
        unknown = self.unknown if unknown is None else unknown
        posture = q.copy() if self.posture is None else self.posture.copy()
        posture[self.body.guide] = q[self.body.guide]
        path = travel_path(robot, posture, self.goal, obstacles, self.lower, self.upper,
                           self.cfg, unknown)
        if not path.ok:
            return Corridor([], np.zeros((0, robot.nq)), np.zeros((0, 0, 3)), path.reason)
        points = np.array([robot.positions(p) for p in path.configurations])
        regions, k, T = [], 0, len(points)
        current = robot.positions(q)
        everything = obstacles + unknown
        dim = self.body.dim
        # The robot where it is seeds the first region too; when it or the path's first poses
        # are within rho of a box, that region keeps only half their clearance (its safe set
        # is obstacle-free all the same), so that a robot close to a wall can drive away.
        while True:
            if len(regions) >= self.cfg.max_regions:
                return Corridor([], path.configurations, points,
                                f"more than {self.cfg.max_regions} regions along the path")
            seeds = points[k: k + 2].reshape(-1, 3)[:, :dim]
            if not regions:
                seeds = np.vstack([seeds, current[:, :dim]])
            t0 = time.perf_counter()
            try:
                region = self._region(everything, seeds, not regions or path.refined)
            except NoRegionError as e:
                return Corridor([], path.configurations, points, f"region {len(regions)}: {e}")
            ms = 1e3 * (time.perf_counter() - t0)
            self.iris_ms.append(ms)
            S = safe_set(region, everything, self.rho, self.lower, self.upper)
            if S is None:
                return Corridor([], path.configurations, points,
                                f"region {len(regions)} does not keep every obstacle out")
            later = points[k:, :, :dim]
            inside = region.contains(later.reshape(-1, dim)).reshape(later.shape[:2]).all(axis=1)
            j = k + (int(np.argmin(inside)) - 1 if not inside.all() else T - k - 1)
            if not regions and not self._holds(S, current, self.filter_margin):
                return Corridor([], path.configurations, points,
                                "the robot is not inside the first region (too close to an "
                                "obstacle or to the workspace bounds)")
            regions.append(CorridorRegion(region, S, j, ms))
            if j >= T - 1:
                return Corridor(regions, path.configurations, points, path.reason, path.frontier)
            if j <= k:
                return Corridor([], path.configurations, points,
                                f"region {len(regions) - 1} holds no further pose of the path")
            k = j

    def _region(self, boxes: tuple[Box, ...], seeds: np.ndarray, shrink: bool) -> Region:
        """The IRIS region around `seeds` (k, dim) with radius ρ; to `shrink` (the robot where
        it is among the seeds, or a refined path's poses, which may keep less than ρ from a
        box), half the seeds' clearance when that is less, halved again up to
        `RADIUS_HALVINGS` times while the seeds' hull comes closer than that to a box (the
        safe set keeps every box out all the same)."""
        if not shrink:
            return iris(boxes, seeds, self._iris_lower(), self.upper, self.rho)
        radius = seed_radius(seeds, boxes, self.rho)
        for _ in range(RADIUS_HALVINGS):
            try:
                return iris(boxes, seeds, self._iris_lower(), self.upper, radius)
            except NoRegionError:
                radius /= 2
        return iris(boxes, seeds, self._iris_lower(), self.upper, radius)

    def _iris_lower(self) -> np.ndarray:
        return iris_lower(self.lower)

    def enters(self, S: Polytope, q: np.ndarray, velocity: np.ndarray | None = None) -> bool:
        """Whether a robot at q (nq,) moving at `velocity` (nv,; None: at rest) may take S as
        its safe set: every edge point inside S (eroded by its radius) by the filter's margin
        δ both at q and at q + velocity / γ. For a face h that is h ≥ δ and ḣ ≥ −γ (h − δ):
        the motion already meets S's barrier rows, so the filter need not stop it at once (a
        base that ramps its speed down would coast out of a set entered close to a face it
        moves toward)."""
        if not self._holds(S, self.robot.positions(q), self.filter_margin):
            return False
        if velocity is None or not np.any(velocity):
            return True
        ahead = q + np.asarray(velocity, float) / self.gamma
        return self._holds(S, self.robot.positions(ahead), self.filter_margin)

    def _holds(self, S: Polytope, P: np.ndarray, margin: float) -> bool:
        """Every edge point (k, 3) inside S eroded by its radius and `margin`."""
        return bool(S.barrier_values(P, self.robot.edge_radii).min() >= margin)

    # -- per tick ----------------------------------------------------------------------------------
    def step(self, q: np.ndarray) -> PlanStep:
        """The nominal command and safe set for configuration q (nq,), or the run's outcome."""
        q = self.robot.check_configuration(q)
        if self.posture is None:
            self.posture = q.copy()
        self._tick += 1
        if self._stale:
            self._stale = False
            if not self._rebuild(q):
                return self._end("no_corridor", self.corridor.reason)
        if not self.corridor.regions:
            return self._end("no_corridor", self.corridor.reason)
        if self.corridor.frontier:
            self._frontier_ticks += 1
            if self._frontier_ticks * self.dt > self.cfg.frontier_time:
                return self._end("no_corridor", f"{self.corridor.reason}: after "
                                 f"{self.cfg.frontier_time:g} s of approaching and looking the "
                                 "goal region is still beyond space not observed free")
        regions = self.corridor.regions
        P, J = self.robot.kinematics(q)
        S = regions[self.index].safe_set
        if self.goal.contains(q[self.body.xy]):
            what = "base" if self.body.heading is None else "midpoint"
            return self._end("reached", f"{what} at {np.round(q[self.body.xy], 3).tolist()} is "
                             f"inside the goal region after {plural(len(regions), 'region')}", S)
        last = len(regions) - 1 if self._limit is None else self._limit
        while (self.index < last
               and self._holds(regions[self.index + 1].safe_set, P, self.cfg.switch_margin)):
            self.index += 1
            self._waypoints = None
            self._reset_stall()
        if self._waypoints is None:
            self._waypoints = self._qp1()
        gap = float(np.max(np.linalg.norm(self._waypoints - P, axis=1)))
        if self._stall(gap):
            end = self._recover(q, gap)
            if end is not None:
                return end
            if self._waypoints is None:
                self._waypoints = self._qp1()
        u = self._velocity(q, P, J, self._waypoints)
        if self.corridor.frontier and (self._looking or self._at_end(q)):
            u = self._look(q)
        return PlanStep(u, self.corridor.regions[self.index].safe_set, self.index)

    def _at_end(self, q: np.ndarray) -> bool:
        """Whether the base is at the last pose of the travel path (within `goal_margin`)."""
        end = self.corridor.path[-1, self.body.xy]
        return bool(np.linalg.norm(q[self.body.xy] - end) <= self.cfg.goal_margin)

    def _look(self, q: np.ndarray) -> np.ndarray:
        """(nv,) at the end of a frontier path (or stalled on one): J1 turns the camera toward
        the goal region's centre and to either side of it in turn (`LOOK_SWEEP`, within J1's
        range) and the base yaw the rest of the way (the travel posture takes the new
        heading), the rest still; the map then grows or the run stalls."""
        u = np.zeros(self.robot.nv)
        names = self.robot.joint_names
        d = self._goal_centre - q[self.body.xy]
        bearing = math.atan2(d[1], d[0]) - self.body.yaw(q) + LOOK_SWEEP[self._sweep]
        rest = wrap_angle(bearing)  # rad the camera must turn
        turned = True
        if "joint1" in names:
            j = self.robot.index("joint1")
            target = float(np.clip(rest, self.robot.lower[j], self.robot.upper[j]))
            u[j] = self._toward(j, target - q[j])
            rest -= target
            turned = abs(target - q[j]) < LOOK_TOLERANCE
        if "base_yaw" in names and abs(rest) > LOOK_TOLERANCE:
            j = self.robot.index("base_yaw")
            u[j] = self._toward(j, rest)
            turned = False
            if self.posture is not None:
                self.posture[j] = q[j]
        if turned:  # on to the next bearing of the sweep
            self._sweep = (self._sweep + 1) % len(LOOK_SWEEP)
        return u

    def _toward(self, j: int, error: float) -> float:
        """Joint j's velocity (rad/s) `k_p` x error (rad) within its velocity limit."""
        v = self.robot.velocity_limit[j]
        return float(np.clip(self.cfg.k_p * error, -v, v))

    def _recover(self, q: np.ndarray, gap: float) -> PlanStep | None:
        """After a stall: drop the lookahead, else rebuild the corridor from q, else give up
        (the run's end as a PlanStep; None while there is something left to try)."""
        self._reset_stall()
        if self._lookahead > 0:
            self._lookahead, self._waypoints = 0.0, None
            return None
        if self.corridor.frontier and not self._looking:  # look toward the goal first
            self._looking = True
            return None
        if self.replans >= self.cfg.max_replans:
            return self._end("stalled", f"no progress toward the waypoints of region "
                             f"{self.index} for {self.cfg.stall_time:g} s ({gap:.3f} m away) "
                             f"after {plural(self.replans, 'replan')}",
                             self.corridor.regions[self.index].safe_set)
        self.replans += 1
        if self.deferred:  # the caller rebuilds off its control thread (`replan`)
            self.rebuild_wanted = True
            return None
        if not self._rebuild(q):
            return self._end("no_corridor", f"replan {self.replans}: {self.corridor.reason}")
        return None

    def _rebuild(self, q: np.ndarray) -> bool:
        self.corridor = self.build(q)
        self._travel_posture()
        self.index, self._waypoints, self._lookahead = 0, None, self.cfg.lookahead
        self._limit, self._looking = None, False
        self._reset_stall()
        return bool(self.corridor.regions)

    def _travel_posture(self) -> None:
        """The travel posture becomes the corridor's path's (the arm folded when its own
        posture found no path) on the joints that do not move the base."""
        c = self.corridor
        if c is not None and c.regions and self.posture is not None:
            rest = np.setdiff1d(np.arange(self.robot.nq), self.body.guide)
            self.posture[rest] = c.path[-1, rest]

    def _end(self, outcome: str, reason: str, S: Polytope | None = None) -> PlanStep:
        if self.corridor is not None and self.corridor.frontier and outcome == "stalled":
            outcome = "no_corridor"  # not a stall: the known space ends short of the goal
            reason = (f"{self.corridor.reason}, reached and looked from; the goal region is "
                      f"still beyond it ({reason})")
        return PlanStep(np.zeros(self.robot.nv), S, self.index, True, outcome, reason)

    def _reset_stall(self) -> None:
        self._best, self._best_tick = np.inf, self._tick

    def _stall(self, gap: float) -> bool:
        """True after `stall_time` without `stall_progress` of the largest waypoint gap."""
        if gap < self._best - self.cfg.stall_progress:
            self._best, self._best_tick = gap, self._tick
            return False
        return (self._tick - self._best_tick) * self.dt > self.cfg.stall_time

    def _qp1(self) -> np.ndarray:
        """(k, 3) waypoints: each edge point's target (at the path pose `lookahead` beyond the
        exit pose) projected into C_i ∩ C_{i+1}, eroded by its radius + waypoint_margin; the
        point at the exit pose (inside both, `margin` deep) if that QP has no solution."""
        c = self.corridor
        i = self.index
        last = i + 1 >= len(c.regions)
        exit_pose = c.regions[i].exit
        stop = len(c.points) - 1 if last else c.regions[i + 1].exit
        along = np.cumsum(np.r_[0.0, np.linalg.norm(np.diff(c.path[:, self.body.xy], axis=0),
                                                   axis=1)])
        t = int(np.searchsorted(along, along[exit_pose] + self._lookahead))
        targets = c.points[min(t, stop)]
        sets = [c.regions[i].safe_set] + ([] if last else [c.regions[i + 1].safe_set])
        A = np.vstack([s.A for s in sets])
        b = np.concatenate([s.b for s in sets])
        W = c.points[exit_pose].copy()
        for k, (target, r) in enumerate(zip(targets, self.robot.edge_radii, strict=True)):
            ub = b - r - self.cfg.waypoint_margin
            x, flag = solve_qp(np.eye(3), -target, A, ub, np.full(len(ub), -NO_BOUND))
            if flag == OPTIMAL:
                W[k] = x
        return W

    def _velocity(self, q: np.ndarray, P: np.ndarray, J: np.ndarray, W: np.ndarray) -> np.ndarray:
        """u_p (nv,): damped least squares of J u = k_p (W − P) over every edge point, with a
        weak pull toward the travel posture on the joints that do not move the base, scaled into
        the velocity limits."""
        nv = self.robot.nv
        Jf = J.reshape(-1, nv)
        v = (self.cfg.k_p * (W - P)).reshape(-1)
        u_post = self.cfg.posture_gain * (self.posture - q)
        u_post[self.body.guide] = 0.0
        lam = self.cfg.damping ** 2
        H = Jf.T @ Jf + lam * np.eye(nv)
        u = np.linalg.solve(H, Jf.T @ v + lam * u_post)
        scale = float(np.max(np.abs(u) / self.robot.velocity_limit))
        return u / scale if scale > 1.0 else u


def _same(a: tuple[Box, ...], b: tuple[Box, ...]) -> bool:
    return len(a) == len(b) and all(map(same_box, a, b))


__all__ = [
    "Corridor",
    "Goal",
    "PlanStep",
    "PlannerConfig",
    "ReachAvoidPlanner",
    "TravelPath",
    "clear_of",
    "iris_lower",
    "safe_set",
    "seed_radius",
    "travel_path",
]
