"""Rerun logging for the model and planning layers: small functions that log into a stream they
are given (the runtime's `Recorder` owns the stream; perception logs its own data the same way).

Entity paths (DESIGN.md "Recording"; a path that changes is a breaking change):

- ``world/robot/edge_points`` Points3D, coloured by margin; ``world/robot/links`` LineStrips3D
  (radii = link radius, coloured by the smaller margin of their two edge points);
  ``world/robot/tool`` Points3D; ``world/robot/model/<joint>`` Transform3D per tick with the
  URDF collision geometry below it (static, in the joint's frame);
- ``world/obstacles`` Boxes3D (oriented by quaternions); ``world/target`` Points3D;
  ``world/safe_set/current`` and ``world/safe_set/corridor/<i>`` Mesh3D from the polytope's
  vertices (``…/ellipsoid`` the inscribed ellipsoid, Ellipsoids3D); ``world/goal_region``
  (static); ``world/workspace`` Points3D (static);
- ``world/camera`` Transform3D + Pinhole, ``world/camera/rgb`` (JPEG), ``world/camera/depth``
  (decimated), ``world/camera/mask`` SegmentationImage with its annotation context;
- ``control/u_nominal``, ``control/u_safe`` (one named series per joint), ``control/margin/<edge
  point>`` (m), ``control/status`` (index into `STATUS_CODES`), ``control/active`` (the active
  constraints as "point:face" text), ``timing/<stage>_ms`` Scalars; ``log`` TextLog;
  ``run/summary`` TextDocument (the run's JSON summary, static).

Per-tick series go through `TickColumns`, which sends them in columns (one ``send_columns`` per
entity per batch) so recording costs little per tick. Timelines: ``tick`` (sequence) and ``time``
(duration, s).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
import rerun as rr
import rerun.blueprint as rrb

from mobile_arm.box import Box
from mobile_arm.cbf import FilterResult, Status
from mobile_arm.robot import LINKS, MobileArm
from mobile_arm.safe_sets import Ellipsoid, Polytope

OBSTACLE_COLOR = (230, 40, 40)
TARGET_COLOR = (40, 200, 40)
SET_COLOR = (60, 200, 120, 60)  # translucent current region
CORRIDOR_COLOR = (80, 140, 230, 35)
GOAL_COLOR = (240, 200, 40, 90)
WORKSPACE_COLOR = (150, 150, 150)
MODEL_COLOR = (170, 170, 190)
EDGE_RADIUS = 0.008  # m, drawn size of an edge point
MARGIN_FULL = 0.05  # m: a margin at or above this is drawn green, 0 and below red
FLAT_HEIGHT = 0.05  # m: height at which 2-D boxes and regions (the rod maze) are drawn
#: ``control/status`` values: the index of each filter status.
STATUS_CODES = {s.name: i for i, s in enumerate(Status)}
#: Class ids of ``world/camera/mask``.
MASK_CLASSES = ((0, "background", (0, 0, 0)), (1, "obstacle", OBSTACLE_COLOR),
                (2, "target", TARGET_COLOR))
TIMELINES = ("tick", "time")


# -- per-tick columns ---------------------------------------------------------------------------
class TickColumns:
    """Per-tick rows buffered per entity and sent with ``send_columns`` every `batch_ticks`.

    ``row(path, archetype, lengths, **components)`` adds one row at the current tick; each
    component is an array with `lengths` instances (1 for a single value). The buffer is sent
    when `batch_ticks` ticks have been added, and by `send()`.
    """

    def __init__(self, stream: rr.RecordingStream, batch_ticks: int = 25) -> None:
        self.stream = stream
        self.batch_ticks = max(1, int(batch_ticks))
        self._rows: dict[str, tuple[list[int], list[float], list[int], dict]] = {}
        self._tick, self._time, self._ticks_since_send = 0, 0.0, 0

    def set_time(self, tick: int, seconds: float) -> None:
        """Start a new tick (sends the buffer when the batch is full)."""
        if self._ticks_since_send >= self.batch_ticks:
            self.send()
        self._tick, self._time = int(tick), float(seconds)
        self._ticks_since_send += 1

    def row(self, path: str, archetype: Any, lengths: int = 1,
            extra: dict[Any, dict[str, Any]] | None = None, **components: Any) -> None:
        """One row of `archetype` (e.g. ``rr.Scalars``) at `path` for the current tick; `extra`
        adds components of other archetypes to the same row ({archetype: {name: value}})."""
        parts = {archetype: components, **(extra or {})}
        entry = self._rows.get(path)
        if entry is None:
            comps = {(a, k): [] for a, c in parts.items() for k in c}
            entry = self._rows[path] = ([], [], [], comps)
        ticks, times, lens, comps = entry
        ticks.append(self._tick)
        times.append(self._time)
        lens.append(lengths)
        for a, c in parts.items():
            for name, value in c.items():
                comps[(a, name)].append(value)

    def send(self) -> None:
        """Send every buffered row (one ``send_columns`` call per entity)."""
        rows, self._rows, self._ticks_since_send = self._rows, {}, 0
        for path, (ticks, times, lens, comps) in rows.items():
            by_archetype: dict[Any, dict[str, Any]] = {}
            for (a, name), values in comps.items():
                by_archetype.setdefault(a, {})[name] = _concat(values)
            columns = [c for a, data in by_archetype.items() for c in _columns(a, data, lens)]
            self.stream.send_columns(
                path,
                indexes=[rr.TimeColumn("tick", sequence=ticks),
                         rr.TimeColumn("time", duration=times)],
                columns=columns,
            )


def _columns(archetype: Any, data: dict[str, Any], lens: list[int]) -> Any:
    """`archetype`'s columns of `data`, partitioned into rows of `lens` instances."""
    columns = archetype.columns(**data)
    return columns.partition(lens) if any(n != 1 for n in lens) else columns


def _concat(values: list) -> Any:
    """Stack one component's rows: arrays along axis 0, lists of strips or strings joined."""
    first = values[0]
    if isinstance(first, np.ndarray):
        return np.concatenate([np.atleast_1d(v) if v.ndim < 2 else v for v in values])
    if isinstance(first, list):
        return [x for v in values for x in v]
    return np.asarray(values)


# -- robot ----------------------------------------------------------------------------------------
def margin_colors(margins: np.ndarray) -> np.ndarray:
    """(k, 3) uint8 colours: red at a margin ≤ 0, yellow halfway, green at ≥ `MARGIN_FULL` (m)."""
    s = np.clip(np.asarray(margins, dtype=float) / MARGIN_FULL, 0.0, 1.0)
    s = np.nan_to_num(s, nan=0.0)
    red = np.where(s < 0.5, 230.0, 230.0 * (1.0 - s) * 2.0)
    green = np.where(s < 0.5, 400.0 * s, 200.0)
    return np.stack([red, green, np.full_like(s, 40.0)], axis=1).astype(np.uint8)


def log_robot_model(stream: rr.RecordingStream, robot: MobileArm) -> None:
    """The URDF collision geometry (boxes, cylinders, spheres) under ``world/robot/model/<joint>``
    (static, in each joint's frame), and the edge point and joint names at ``world/robot``."""
    stream.log("world/robot", rr.AnyValues(edge_names=list(robot.edge_names),
                                           joint_names=list(robot.joint_names)), static=True)
    for i, (placement, shape) in enumerate(_collision_shapes(robot)):
        joint = robot.model.names[placement[0]]
        path = f"world/robot/model/{joint}/geometry_{i}"
        M = placement[1]
        stream.log(path, rr.Transform3D(translation=M.translation, mat3x3=M.rotation), static=True)
        stream.log(path, shape, static=True)


def _collision_shapes(robot: MobileArm) -> list[tuple[tuple[int, pin.SE3], Any]]:
    """(parent joint id, placement in it) and a Rerun shape per collision geometry object."""
    import coal

    out = []
    geom = _geometry_model(robot)
    for g in geom.geometryObjects if geom is not None else ():
        s = g.geometry
        if isinstance(s, coal.Box):
            shape = rr.Boxes3D(half_sizes=[s.halfSide], colors=MODEL_COLOR)
        elif isinstance(s, coal.Cylinder):
            shape = rr.Cylinders3D(lengths=[2 * s.halfLength], radii=[s.radius],
                                   colors=MODEL_COLOR)
        elif isinstance(s, coal.Sphere):
            shape = rr.Ellipsoids3D(half_sizes=[[s.radius] * 3], colors=MODEL_COLOR)
        else:
            continue
        out.append(((g.parentJoint, g.placement), shape))
    return out


def _geometry_model(robot: MobileArm) -> pin.GeometryModel | None:
    """The collision geometry of the default URDF (None for a model without it, e.g. the rod)."""
    from mobile_arm.urdf import mobile_arm_urdf

    if not robot.model.existFrame("base_link"):
        return None
    config = robot.config
    xml = mobile_arm_urdf(config.robot, config.limits)
    full = pin.buildModelFromXML(xml)
    geom = pin.buildGeomFromUrdfString(full, xml, pin.GeometryType.COLLISION)
    # Re-attach each object to the joint of the same name in this (possibly reduced) model.
    for g in geom.geometryObjects:
        name = full.names[g.parentJoint]
        g.parentJoint = robot.model.getJointId(name) if robot.model.existJointName(name) else 0
    return geom


def robot_rows(cols: TickColumns, robot: MobileArm, q: np.ndarray,
               margins: np.ndarray | None = None) -> None:
    """Edge points and links (coloured by `margins` (k,) m when given), the tool point and the
    joint transforms of ``world/robot/model`` at q (nq,)."""
    P = robot.positions(robot.check_configuration(q))
    k = len(P)
    colors = margin_colors(margins) if margins is not None else np.full((k, 3), 230, np.uint8)
    cols.row("world/robot/edge_points", rr.Points3D, k, positions=P, colors=colors,
             radii=np.full(k, EDGE_RADIUS))
    worse = [i if margins is None or margins[i] <= margins[j] else j for i, j in LINKS]
    cols.row("world/robot/links", rr.LineStrips3D, len(LINKS),
             strips=[P[[i, j]] for i, j in LINKS],
             radii=np.full(len(LINKS), robot.config.robot.link_radius),
             colors=colors[worse])
    if robot.model.existFrame("tool"):
        tool = pin.updateFramePlacement(robot.model, robot.data, robot.model.getFrameId("tool"))
        cols.row("world/robot/tool", rr.Points3D, 1, positions=tool.translation[None, :])
    for j in range(1, robot.model.njoints):
        M = robot.data.oMi[j]
        cols.row(f"world/robot/model/{robot.model.names[j]}", rr.Transform3D,
                 translation=M.translation[None, :], mat3x3=M.rotation[None, :, :])


def filter_rows(cols: TickColumns, robot: MobileArm, u_nominal: np.ndarray, res: FilterResult,
                step_ms: float) -> None:
    """u_nominal and u_safe (nv,), the margin of each edge point (m), the status, the active
    constraints and the filter's solve time (ms)."""
    nv, names = robot.nv, {rr.SeriesLines: {"names": list(robot.joint_names)}}
    for path, u in (("control/u_nominal", u_nominal), ("control/u_safe", res.u)):
        cols.row(path, rr.Scalars, nv, names, scalars=np.asarray(u, dtype=float))
    for name, m in zip(robot.edge_names, res.margins, strict=True):
        cols.row(f"control/margin/{name}", rr.Scalars, scalars=np.array([m], dtype=float))
    cols.row("control/status", rr.Scalars, scalars=np.array([STATUS_CODES[res.status.name]], float))
    active = ",".join(f"{p}:{j}" for p, j in res.active)
    cols.row("control/active", rr.AnyValues, active=[active])
    cols.row("timing/filter_ms", rr.Scalars, scalars=np.array([step_ms], dtype=float))


def timing_rows(cols: TickColumns, timing_ms: dict[str, float]) -> None:
    """``timing/<stage>_ms`` for each stage of one tick."""
    for stage, ms in timing_ms.items():
        cols.row(f"timing/{stage}_ms", rr.Scalars, scalars=np.array([ms], dtype=float))


# -- sets, boxes, points ------------------------------------------------------------------------
def polytope_mesh(A: np.ndarray, b: np.ndarray, vertices: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat-shaded triangle mesh of {p : A p ≤ b} (3-D) from its `vertices` (v, 3): positions
    (n, 3), triangles (t, 3) wound outward, normals (n, 3)."""
    positions, triangles, normals = [], [], []
    for a, bj in zip(A, b, strict=True):
        on = vertices[np.abs(vertices @ a - bj) <= 1e-7]
        if len(on) < 3:
            continue
        c = on.mean(axis=0)
        u = on[0] - c if np.linalg.norm(on[0] - c) > 1e-12 else np.cross(a, [1.0, 0.0, 0.0])
        u = u / np.linalg.norm(u)
        w = np.cross(a, u)
        ring = on[np.argsort(np.arctan2((on - c) @ w, (on - c) @ u))]
        base = len(positions)
        positions.extend(ring)
        normals.extend([a] * len(ring))
        triangles.extend((base, base + i, base + i + 1) for i in range(1, len(ring) - 1))
    return np.array(positions), np.array(triangles, dtype=np.uint32), np.array(normals)


def polytope_of(safe_set: Any) -> Polytope | None:
    """The 3-D `Polytope` of a safe set: a Polytope itself, a region (``.polytope()``), or None."""
    if isinstance(safe_set, Polytope):
        return safe_set
    if hasattr(safe_set, "polytope"):
        return safe_set.polytope()
    return None


def log_safe_set(stream: rr.RecordingStream, safe_set: Any, path: str,
                 color: Sequence[int] = SET_COLOR, static: bool = False) -> None:
    """A Polytope or region as a Mesh3D from its vertices plus its edges as LineStrips3D (a
    region's inscribed ellipsoid at ``<path>/ellipsoid``), an Ellipsoid as Ellipsoids3D."""
    if isinstance(safe_set, Ellipsoid):
        _log_ellipsoid(stream, path, safe_set.center, safe_set.shape, color, static)
        return
    poly = polytope_of(safe_set)
    if poly is None:
        raise TypeError(f"cannot draw a safe set of type {type(safe_set).__name__}")
    V, T, N = polytope_mesh(poly.A, poly.b, poly.vertices())
    mesh = rr.Mesh3D(vertex_positions=V, triangle_indices=T, vertex_normals=N, albedo_factor=color)
    edges = rr.LineStrips3D(list(poly.edges()), colors=color[:3])
    stream.log(path, mesh, edges, static=static)
    if hasattr(safe_set, "C") and hasattr(safe_set, "d"):
        C, d = np.asarray(safe_set.C, float), np.asarray(safe_set.d, float)
        if len(d) == 2:  # lift the planar ellipse to a flat ellipsoid
            C = np.block([[C, np.zeros((2, 1))], [np.zeros((1, 2)), np.full((1, 1), 1e-3)]])
            d = np.array([*d, FLAT_HEIGHT / 2])
        _log_ellipsoid(stream, f"{path}/ellipsoid", d, C, color, static)


def _log_ellipsoid(stream: rr.RecordingStream, path: str, center: np.ndarray, C: np.ndarray,
                   color: Sequence[int], static: bool) -> None:
    """{C x + center : ‖x‖ ≤ 1} as one Ellipsoids3D (half sizes and axes from the SVD of C)."""
    U, s, _ = np.linalg.svd(np.asarray(C, dtype=float))
    if np.linalg.det(U) < 0:
        U[:, -1] *= -1
    quat = pin.Quaternion(U).coeffs()  # x, y, z, w
    stream.log(path, rr.Ellipsoids3D(centers=[center], half_sizes=[s], quaternions=[quat],
                                     colors=[color[:3]], fill_mode="MajorWireframe"), static=static)


def log_corridor(stream: rr.RecordingStream, regions: Sequence[Any],
                 prefix: str = "world/safe_set/corridor") -> None:
    """Each region C_i at ``<prefix>/<i>``; clears the previous corridor first."""
    stream.log(prefix, rr.Clear(recursive=True))
    for i, region in enumerate(regions):
        log_safe_set(stream, region, f"{prefix}/{i}", CORRIDOR_COLOR)


def box_fields(boxes: Sequence[Box]) -> dict[str, np.ndarray]:
    """centers (n, 3), half_sizes (n, 3), quaternions (n, 4) xyzw; 2-D boxes drawn on the floor
    up to `FLAT_HEIGHT`."""
    lifted = [b if b.dim == 3 else b.to_3d(0.0, FLAT_HEIGHT) for b in boxes]
    return {
        "centers": np.array([b.center for b in lifted]).reshape(-1, 3),
        "half_sizes": np.array([b.half_sizes for b in lifted]).reshape(-1, 3),
        "quaternions": np.array([b.quaternion_xyzw() for b in lifted]).reshape(-1, 4),
    }


def log_boxes(stream: rr.RecordingStream, boxes: Sequence[Box], path: str = "world/obstacles",
              color: Sequence[int] = OBSTACLE_COLOR, static: bool = False) -> None:
    """Oriented boxes as Boxes3D (an empty list clears `path`)."""
    if not boxes:
        stream.log(path, rr.Clear(recursive=False), static=static)
        return
    stream.log(path, rr.Boxes3D(**box_fields(boxes), colors=[color] * len(boxes)), static=static)


def log_points(stream: rr.RecordingStream, path: str, points: np.ndarray,
               color: Sequence[int], radius: float, static: bool = False) -> None:
    """Points (k, 3) (or (k, 2), drawn on the floor) as Points3D."""
    P = np.atleast_2d(np.asarray(points, dtype=float))
    if P.shape[1] == 2:
        P = np.hstack([P, np.zeros((len(P), 1))])
    stream.log(path, rr.Points3D(P, colors=color, radii=radius), static=static)


def polygon(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(v, 2) vertices of the bounded polygon {x : A x ≤ b}, counter-clockwise."""
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    i, j = np.triu_indices(len(b), 1)
    M = np.stack([A[i], A[j]], axis=1)
    ok = np.abs(np.linalg.det(M)) > 1e-12
    X = np.linalg.solve(M[ok], np.stack([b[i[ok]], b[j[ok]]], axis=1)[..., None])[..., 0]
    X = X[np.all(b + 1e-9 >= X @ A.T, axis=1)]
    if len(X) < 3:
        raise ValueError(f"the goal region {{x : A x <= b}} is empty or unbounded (A {A.tolist()})")
    X = np.unique(np.round(X, 12), axis=0)
    c = X.mean(axis=0)
    return X[np.argsort(np.arctan2(X[:, 1] - c[1], X[:, 0] - c[0]))]


def log_goal_region(stream: rr.RecordingStream, A: np.ndarray, b: np.ndarray,
                    path: str = "world/goal_region",
                    poses: np.ndarray | None = None) -> None:
    """The base (x, y) goal region {A x ≤ b} as a filled polygon on the floor (static), and
    optional sampled goal base poses (k, 2|3) at ``<path>/poses``."""
    V = polygon(A, b)
    V3 = np.hstack([V, np.zeros((len(V), 1))])
    tris = [(0, i, i + 1) for i in range(1, len(V) - 1)]
    mesh = rr.Mesh3D(vertex_positions=V3, triangle_indices=tris, albedo_factor=GOAL_COLOR)
    stream.log(path, mesh, static=True)
    outline = rr.LineStrips3D([np.vstack([V3, V3[:1]])], colors=GOAL_COLOR[:3])
    stream.log(f"{path}/outline", outline, static=True)
    if poses is not None and len(poses):
        log_points(stream, f"{path}/poses", np.asarray(poses)[:, :2], GOAL_COLOR[:3], 0.01, True)


# -- camera -------------------------------------------------------------------------------------
def log_camera_pose(stream: rr.RecordingStream, world_T_camera: np.ndarray,
                    intrinsics: Sequence[float]) -> None:
    """``world/camera``: pose (4, 4) and pinhole (fx, fy, ppx, ppy, width, height; px)."""
    fx, fy, ppx, ppy, width, height = (float(v) for v in intrinsics)
    T = np.asarray(world_T_camera, dtype=float)
    stream.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
    stream.log("world/camera", rr.Pinhole(focal_length=[fx, fy], principal_point=[ppx, ppy],
                                          width=int(width), height=int(height),
                                          camera_xyz=rr.ViewCoordinates.RDF))


def log_camera_images(stream: rr.RecordingStream, color_bgr: np.ndarray | None = None,
                      depth_m: np.ndarray | None = None, mask: np.ndarray | None = None,
                      depth_decimation: int = 4, jpeg_quality: int = 80) -> None:
    """Colour (H, W, 3) BGR uint8 as JPEG, depth (H, W) m decimated, class mask (H, W) (ids of
    `MASK_CLASSES`)."""
    import cv2

    if color_bgr is not None:
        ok, jpeg = cv2.imencode(".jpg", color_bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if ok:
            stream.log("world/camera/rgb",
                       rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
    if depth_m is not None:
        d = max(1, int(depth_decimation))
        depth = np.nan_to_num(np.asarray(depth_m, dtype=np.float32)[::d, ::d])
        stream.log("world/camera/depth", rr.DepthImage(depth, meter=1.0))
    if mask is not None:
        stream.log("world/camera/mask", rr.SegmentationImage(np.asarray(mask, dtype=np.uint8)))


def log_mask_classes(stream: rr.RecordingStream) -> None:
    """The annotation context of ``world/camera/mask`` (static)."""
    stream.log("world/camera/mask",
               rr.AnnotationContext([rr.AnnotationInfo(id=i, label=n, color=c)
                                     for i, n, c in MASK_CLASSES]), static=True)


# -- text, summary, blueprint -------------------------------------------------------------------
def log_text(stream: rr.RecordingStream, message: str, level: str = "INFO") -> None:
    """One ``log`` entry with a level (TRACE, DEBUG, INFO, WARN, ERROR, CRITICAL)."""
    stream.log("log", rr.TextLog(message, level=level))


def log_summary(stream: rr.RecordingStream, summary: dict[str, Any]) -> None:
    """The run's JSON summary at ``run/summary`` (static: one per recording)."""
    text = json.dumps(summary, default=_jsonable, sort_keys=True)
    stream.log("run/summary", rr.TextDocument(text, media_type="text/plain"), static=True)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def default_blueprint() -> rrb.Blueprint:
    """3-D view, camera view, margin plot, timing plot and the text log."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="world", origin="world"),
            rrb.Vertical(
                rrb.Spatial2DView(name="camera", origin="world/camera"),
                rrb.TimeSeriesView(name="margins (m)", origin="control/margin"),
                rrb.TimeSeriesView(name="timing (ms)", origin="timing"),
                rrb.TextLogView(name="log", origin="log"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )
