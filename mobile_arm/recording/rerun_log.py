"""Rerun logging for the model, planning and perception layers: small functions that log into a
stream they are given (the run's `Recorder` owns the stream and calls them; perception logs
through the recorder's methods, `perception.recording`).

Entity paths (README "Recordings"; a path that changes is a breaking change):

- ``world/robot/edge_points`` Points3D, coloured by margin; ``world/robot/links`` LineStrips3D
  (radii = each link's radius, coloured by the smaller margin of its two edge points);
  ``world/robot/tool`` Points3D; ``world/robot/model/<joint>`` Transform3D per tick with the
  URDF collision geometry below it (static, in the joint's frame); ``world/robot`` the edge
  point and joint names (static);
- ``world/obstacles`` Boxes3D (oriented by quaternions); ``world/target`` Points3D;
  ``world/safe_set/current`` and ``world/safe_set/corridor/<i>`` Mesh3D from the polytope's
  vertices plus its edges (LineStrips3D), ``…/ellipsoid`` the inscribed ellipsoid
  (Ellipsoids3D); ``world/goal_region`` Mesh3D on the floor with ``…/outline`` and ``…/poses``
  (static); ``world/workspace`` Points3D (static);
- ``world/camera`` Transform3D + Pinhole, ``world/camera/rgb`` (JPEG), ``world/camera/depth``
  (decimated, uint16 mm), ``world/camera/mask`` SegmentationImage (decimated; its classes
  in the annotation context at ``world``); ``world/camera_decimated`` the same pose with the
  pinhole of the decimated images, whose frame the depth and the mask are in (CoordinateFrame);
- ``control/u_nominal``, ``control/u_safe`` (one named series per joint), ``control/margin/<edge
  point>`` (m), ``control/status`` (index into `STATUS_CODES`), ``control/active`` (the active
  constraints as "point:face" text), ``timing/<stage>_ms`` Scalars; ``log`` TextLog;
  ``run/summary`` TextDocument (the run's JSON summary, static).

Per-tick series go through `TickColumns`, which buffers them and sends them as Arrow record
batches, so recording costs little per tick. Timelines: ``tick`` (sequence) and ``time``
(duration, s).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from mobile_arm.geometry.box import Box
from mobile_arm.geometry.polytope import polytope_vertices
from mobile_arm.jsonout import dumps
from mobile_arm.model.robot import MobileArm
from mobile_arm.safety.cbf import FilterResult, Status
from mobile_arm.safety.safe_sets import Ellipsoid, PartitionedSafeSet, Polytope

OBSTACLE_COLOR = (230, 40, 40)
TARGET_COLOR = (40, 200, 40)
SET_COLOR = (60, 200, 120, 60)  # translucent current region
CORRIDOR_COLOR = (80, 140, 230, 35)
GOAL_COLOR = (240, 200, 40, 90)
WORKSPACE_COLOR = (150, 150, 150)
MODEL_COLOR = (170, 170, 190)
MARGIN_FULL = 0.05  # m: a margin at or above this is drawn green, 0 and below red
FLAT_HEIGHT = 0.05  # m: height at which 2-D boxes and regions (the rod maze) are drawn
#: ``control/status`` values: the index of each filter status.
STATUS_CODES = {s.name: i for i, s in enumerate(Status)}
#: Class ids of ``world/camera/mask``.
MASK_CLASSES = ((0, "background", (0, 0, 0)), (1, "obstacle", OBSTACLE_COLOR),
                (2, "target", TARGET_COLOR))
TIMELINES = ("tick", "time")


# -- per-tick columns ---------------------------------------------------------------------------
#: Component name -> (archetype, component type, encoding) of what `TickColumns` sends.
COMPONENTS: dict[str, tuple[str | None, str | None, str]] = {
    "Points3D:positions": ("Points3D", "Position3D", "vec3"),
    "Points3D:colors": ("Points3D", "Color", "color"),
    "LineStrips3D:strips": ("LineStrips3D", "LineStrip3D", "strips"),
    "LineStrips3D:colors": ("LineStrips3D", "Color", "color"),
    "LineStrips3D:radii": ("LineStrips3D", "Radius", "f32"),
    "Transform3D:translation": ("Transform3D", "Translation3D", "vec3"),
    "Transform3D:mat3x3": ("Transform3D", "TransformMat3x3", "mat3"),
    "Scalars:scalars": ("Scalars", "Scalar", "f64"),
    "SeriesLines:names": ("SeriesLines", "Name", "str"),
    "active": (None, None, "str"),
}
_INDEX_TYPES = {"tick": pa.int64(), "time": pa.duration("ns")}
GROUP = 8  # scalar entities sent together in one turn


class _Rows:
    """The buffered rows of one entity (or of one group of scalar entities)."""

    def __init__(self) -> None:
        self.ticks: list[int] = []
        self.times: list[float] = []
        self.lengths: list[int] = []
        self.values: dict[str, list] = {}

    def add(self, tick: int, time: float, length: int, values: dict[str, Any]) -> None:
        """Append a row; a second row at the same tick replaces the first (last one wins)."""
        if self.ticks and self.ticks[-1] == tick:
            self.ticks.pop()
            self.times.pop()
            self.lengths.pop()
            for v in self.values.values():
                v.pop()
        self.ticks.append(tick)
        self.times.append(time)
        self.lengths.append(length)
        for name, v in values.items():
            self.values.setdefault(name, []).append(v)


class TickColumns:
    """Per-tick rows buffered per entity and sent as Arrow record batches (Rerun splits them
    into one chunk per entity), so a tick costs a few list appends.

    ``row(path, {component: value}, length)`` adds one row at the current tick (component names
    of `COMPONENTS`, each value holding `length` instances); ``scalars(paths, values)`` one
    Scalars row for each of many entities from one (k,) array. Each entity (or group) is sent
    every `batch_ticks` ticks, in turns (the i-th one seen when the tick count ≡ i), so the cost
    is spread over the ticks; `send()` sends everything buffered.
    """

    def __init__(self, stream: rr.RecordingStream, batch_ticks: int = 50) -> None:
        self.stream = stream
        self.batch_ticks = max(1, int(batch_ticks))
        self._rows: dict[str | tuple[str, ...], _Rows] = {}
        self._slots: dict[str | tuple[str, ...], int] = {}
        self._tick, self._time, self._count = 0, 0.0, 0
        self._constants: dict[str, Any] = {}
        self._retired: list[tuple[str | tuple[str, ...], _Rows]] = []  # sent with the next turn

    def set_time(self, tick: int, seconds: float) -> None:
        """Start a new tick, sending the entities whose turn it is."""
        turn = self._count % self.batch_ticks
        self._send([key for key, slot in self._slots.items() if slot == turn])
        self._tick, self._time = int(tick), float(seconds)
        self._count += 1

    def _add(self, key: str | tuple[str, ...], length: int, values: dict[str, Any]) -> None:
        rows = self._rows.get(key)
        if rows is not None and rows.values.keys() != values.keys():
            self._retired.append((key, self._rows.pop(key)))  # components changed: restart
            rows = None
        if rows is None:
            rows = self._rows[key] = _Rows()
            self._slots.setdefault(key, len(self._slots) % self.batch_ticks)
        rows.add(self._tick, self._time, length, values)

    def changed(self, key: str, value: Any) -> bool:
        """True when `value` differs from the last one given for `key`: a value that rarely
        changes (series names) goes in a row only then (Rerun carries it forward)."""
        if key in self._constants and self._constants[key] == value:
            return False
        self._constants[key] = value
        return True

    def row(self, path: str, values: dict[str, Any], length: int = 1) -> None:
        """One row at `path`: {component name: array of `length` instances}."""
        self._add(path, length, values)

    def scalars(self, paths: tuple[str, ...], values: np.ndarray) -> None:
        """One Scalars row at each of `paths` (k,), the values (k,) of this tick (kept in groups
        of `GROUP` entities, each sent in its own turn)."""
        values = np.asarray(values, dtype=float)
        for i in range(0, len(paths), GROUP):
            self._add(paths[i : i + GROUP], 1, {"Scalars:scalars": values[i : i + GROUP]})

    def send(self) -> None:
        """Send every buffered row (the only calls that send: this and `set_time`)."""
        self._send(list(self._rows))

    def _send(self, keys: list[str | tuple[str, ...]]) -> None:
        batches: dict[tuple[int, ...], tuple[list, list, list]] = {}
        items = [(key, self._rows.pop(key)) for key in keys if key in self._rows]
        items, self._retired = items + self._retired, []
        for key, rows in items:
            _, fields, arrays = _batch_for(batches, rows)
            if isinstance(key, str):
                for name, values in rows.values.items():
                    arrays.append(_encode(name, values, rows.lengths))
                    fields.append(_field(name, key, arrays[-1].type))
                continue
            V = np.stack(rows.values["Scalars:scalars"])  # (T, k)
            offsets = pa.array(np.arange(len(V) + 1, dtype=np.int32))
            for j, path in enumerate(key):
                arrays.append(pa.ListArray.from_arrays(offsets, pa.array(V[:, j])))
                fields.append(_field("Scalars:scalars", path, arrays[-1].type))
        for index, fields, arrays in batches.values():
            fields = [pa.field(n, _INDEX_TYPES[n], metadata={"rerun:kind": "index",
                                                            "rerun:index_name": n})
                      for n in TIMELINES] + fields
            batch = pa.RecordBatch.from_arrays([*index, *arrays], schema=pa.schema(fields))
            rr.send_record_batch(batch, recording=self.stream)


def _batch_for(batches: dict, rows: _Rows) -> tuple[list, list, list]:
    """The (index arrays, fields, arrays) of the record batch for `rows`' ticks."""
    key = tuple(rows.ticks)
    if key not in batches:
        ns = np.round(np.asarray(rows.times) * 1e9).astype(np.int64)
        index = [pa.array(rows.ticks, pa.int64()), pa.array(ns, pa.duration("ns"))]
        batches[key] = (index, [], [])
    return batches[key]


def _field(name: str, path: str, dtype: pa.DataType) -> pa.Field:
    """The Arrow field of component `name` at entity `path`, with Rerun's metadata."""
    archetype, component_type, _ = COMPONENTS[name]
    metadata = {"rerun:kind": "data", "rerun:entity_path": path, "rerun:component": name}
    if archetype is not None:
        metadata["rerun:archetype"] = f"rerun.archetypes.{archetype}"
        metadata["rerun:component_type"] = f"rerun.components.{component_type}"
    return pa.field(name, dtype, metadata=metadata)


def _encode(name: str, values: list, lengths: list[int]) -> pa.Array:
    """One list-per-row Arrow column of component `name` from its rows."""
    kind = COMPONENTS[name][2]
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32))
    if kind == "str":
        flat: pa.Array = pa.array([x for v in values for x in v], pa.utf8())
    else:
        X = np.concatenate(values)
        if kind == "color":
            X = X.astype(np.uint32)
            alpha = X[:, 3] if X.shape[1] == 4 else np.uint32(255)
            X = (X[:, 0] << 24) | (X[:, 1] << 16) | (X[:, 2] << 8) | alpha
            flat = pa.array(X, pa.uint32())
        elif kind in ("f32", "f64"):
            flat = pa.array(X.ravel(), pa.float32() if kind == "f32" else pa.float64())
        else:
            flat = _encode_points(kind, X)
    return pa.ListArray.from_arrays(offsets, flat)


def _encode_points(kind: str, X: np.ndarray) -> pa.Array:
    """vec3 (n, 3), mat3 (n, 3, 3) stored column-major, strips (n, 2, 3) as Arrow arrays."""
    if kind == "mat3":
        data = pa.array(X.transpose(0, 2, 1).reshape(-1).astype(np.float32))
        return pa.FixedSizeListArray.from_arrays(data, 9)
    points = pa.FixedSizeListArray.from_arrays(pa.array(X.reshape(-1).astype(np.float32)), 3)
    if kind == "vec3":
        return points
    n_strips, n_points = X.shape[:2]
    offsets = pa.array(np.arange(0, n_strips * n_points + 1, n_points, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, points)


# -- robot ----------------------------------------------------------------------------------------
def _margin_palette(levels: int = 256) -> np.ndarray:
    """(levels, 3) uint8: red (230, 0, 40) at 0, yellow halfway, green (0, 200, 40) at 1."""
    s = np.linspace(0.0, 1.0, levels)
    red = np.minimum(230.0, 460.0 * (1.0 - s))
    green = np.minimum(200.0, 400.0 * s)
    return np.round(np.stack([red, green, np.full(levels, 40.0)], axis=1)).astype(np.uint8)


_PALETTE = _margin_palette()


def margin_colors(margins: np.ndarray) -> np.ndarray:
    """(k, 3) uint8 colours: red at a margin ≤ 0 (or NaN), yellow halfway, green at ≥
    `MARGIN_FULL` (m)."""
    m = np.asarray(margins, dtype=float)
    s = np.minimum(np.where(m > 0.0, m, 0.0) * (1.0 / MARGIN_FULL), 1.0)  # NaN > 0 is False
    return _PALETTE[(s * (len(_PALETTE) - 1) + 0.5).astype(np.intp)]


def log_robot_model(stream: rr.RecordingStream, robot: MobileArm,
                    logged: set[tuple[Any, ...]] | None = None) -> None:
    """The URDF collision geometry (boxes, cylinders, spheres) under ``world/robot/model/<joint>``
    (static, in each joint's frame), and the edge point and joint names at ``world/robot``.
    `logged`: what earlier models logged (updated here); the same shape at the same path and
    placement is not sent again (a reduced model shares most of the full one's)."""
    logged = set() if logged is None else logged
    names = ("names", tuple(robot.edge_names), tuple(robot.joint_names))
    if names not in logged:
        logged -= {e for e in logged if e[0] == "names"}
        logged.add(names)
        stream.log("world/robot", rr.AnyValues(edge_names=list(robot.edge_names),
                                               joint_names=list(robot.joint_names)), static=True)
    for i, (placement, shape) in enumerate(_collision_shapes(robot)):
        path = f"world/robot/model/{robot.model.names[placement[0]]}/geometry_{i}"
        M = placement[1]
        key = (path, M.homogeneous.tobytes(), id(shape))
        if key in logged:
            continue
        logged.add(key)
        stream.log(path, rr.Transform3D(translation=M.translation, mat3x3=M.rotation), static=True)
        stream.log(path, shape, static=True)


@functools.lru_cache(maxsize=8)
def _collision_shapes(robot: MobileArm) -> tuple[tuple[tuple[int, pin.SE3], Any], ...]:
    """(parent joint id, placement in it) and a Rerun shape per collision geometry object of
    `robot` (worked out once per model: its first drawing happens inside a control tick)."""
    model = robot.model
    if not model.existFrame("base_link"):
        return ()
    out = []
    for link, link_T_geometry, shape in _urdf_shapes(robot.config.robot, robot.config.limits):
        if not model.existFrame(link):
            continue
        frame = model.frames[model.getFrameId(link)]
        out.append(((frame.parentJoint, frame.placement * link_T_geometry), shape))
    return tuple(out)


@functools.lru_cache(maxsize=4)
def _urdf_shapes(robot_config: Any, limits: Any) -> tuple[tuple[str, pin.SE3, Any], ...]:
    """(link frame name, placement in that link's frame, Rerun shape) of every collision
    object of the URDF of these [robot] and [limits] sections that Rerun can draw (boxes,
    cylinders, spheres): built and parsed once per configuration, shared by its full and
    reduced models. A reduced model keeps every link's frame (on the joint that now carries
    it), so locked joints' links are placed correctly."""
    import coal

    from mobile_arm.model.urdf import mobile_arm_urdf

    xml = mobile_arm_urdf(robot_config, limits)
    full = pin.buildModelFromXML(xml)
    geom = pin.buildGeomFromUrdfString(full, xml, pin.GeometryType.COLLISION)
    out = []
    for g in geom.geometryObjects:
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
        link = full.frames[g.parentFrame]
        out.append((link.name, link.placement.inverse() * g.placement, shape))
    return tuple(out)


@functools.lru_cache(maxsize=8)
def _geometry_joints(robot: MobileArm) -> tuple[int, ...]:
    """Ids of the joints that carry collision geometry (their transforms are logged per tick)."""
    return tuple(sorted({placement[0] for placement, _ in _collision_shapes(robot)} - {0}))


@dataclass(frozen=True)
class _Drawing:
    """What `robot_rows` needs of a model, worked out once: link index pairs (l, 2) and radii
    (l,), the tool frame id (None without one), the joints carrying geometry and their paths."""

    links: np.ndarray
    link_radii: np.ndarray
    tool: int | None
    joints: tuple[int, ...]
    paths: tuple[str, ...]


@functools.lru_cache(maxsize=8)
def _drawing(robot: MobileArm) -> _Drawing:
    model = robot.model
    joints = _geometry_joints(robot)
    return _Drawing(
        links=np.array(robot.links, dtype=np.intp).reshape(-1, 2),
        link_radii=np.asarray(robot.link_radii, dtype=float),
        tool=model.getFrameId("tool") if model.existFrame("tool") else None,
        joints=joints,
        paths=tuple(f"world/robot/model/{model.names[j]}" for j in joints),
    )


def robot_rows(cols: TickColumns, robot: MobileArm, q: np.ndarray,
               margins: np.ndarray | None = None) -> None:
    """Edge points and links (coloured by `margins` (k,) m when given), the tool point and the
    joint transforms of ``world/robot/model`` at q (nq,)."""
    d = _drawing(robot)
    P = robot.positions(robot.check_configuration(q))
    k = len(P)
    if margins is not None:  # checked before any row is buffered (a bad row spoils its batch)
        margins = _shaped("margins", margins, k)
    colors = margin_colors(margins) if margins is not None else np.full((k, 3), 230, np.uint8)
    cols.row("world/robot/edge_points", {"Points3D:positions": P, "Points3D:colors": colors}, k)
    if len(d.links):
        a, b = d.links[:, 0], d.links[:, 1]
        worse = a if margins is None else np.where(margins[a] <= margins[b], a, b)
        cols.row("world/robot/links", {"LineStrips3D:strips": P[d.links],
                                       "LineStrips3D:radii": d.link_radii,
                                       "LineStrips3D:colors": colors[worse]}, len(d.links))
    model, data = robot.model, robot.data
    if d.tool is not None:
        tool = pin.updateFramePlacement(model, data, d.tool)
        cols.row("world/robot/tool", {"Points3D:positions": np.array([tool.translation])})
    for j, path in zip(d.joints, d.paths, strict=True):
        M = data.oMi[j]  # copies below: Pinocchio's placements are views into its data
        cols.row(path, {"Transform3D:translation": np.array([M.translation]),
                        "Transform3D:mat3x3": np.array([M.rotation])})


@functools.lru_cache(maxsize=8)
def _margin_paths(edge_names: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f"control/margin/{n}" for n in edge_names)


def filter_rows(cols: TickColumns, robot: MobileArm, u_nominal: np.ndarray, res: FilterResult,
                step_ms: float, stage: str = "filter") -> np.ndarray:
    """u_nominal and u_safe (nv,) as named series, the margin of each edge point (m), the
    status, the active constraints and the filter's solve time (ms, at ``timing/<stage>_ms``);
    returns the margins (k,)."""
    names = list(robot.joint_names)
    commands = {"control/u_nominal": _shaped("u_nominal", u_nominal, robot.nv),
                "control/u_safe": _shaped("u_safe", res.u, robot.nv)}
    margins = _shaped("margins", res.margins, len(robot.edge_names))  # a property: read once
    for path, u in commands.items():
        values: dict[str, Any] = {"Scalars:scalars": u}
        if cols.changed(path, names):  # the names go with the first row only (smaller files)
            values["SeriesLines:names"] = names
        cols.row(path, values, robot.nv)
    cols.scalars(_margin_paths(tuple(robot.edge_names)), margins)
    status = np.array([STATUS_CODES[res.status.name]], dtype=float)
    cols.row("control/status", {"Scalars:scalars": status})
    cols.row("control/active", {"active": [",".join(f"{p}:{j}" for p, j in res.active)]})
    cols.row(f"timing/{stage}_ms", {"Scalars:scalars": np.array([step_ms], dtype=float)})
    return margins


def _shaped(name: str, values: Any, n: int) -> np.ndarray:
    """`values` as a float array of shape (n,), or a ValueError naming both shapes."""
    a = np.asarray(values, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a


def timing_rows(cols: TickColumns, timing_ms: dict[str, float]) -> None:
    """``timing/<stage>_ms`` for each stage of one tick."""
    for stage, ms in timing_ms.items():
        cols.row(f"timing/{stage}_ms", {"Scalars:scalars": np.array([ms], dtype=float)})


def log_samples(stream: rr.RecordingStream, stage: str, samples_ms: Sequence[float]) -> None:
    """``timing/<stage>_ms``: several samples (ms) at the stream's current tick, one row each
    (e.g. one per IRIS region of a corridor built in one tick; per-tick series keep one row
    per tick)."""
    for ms in samples_ms:
        stream.log(f"timing/{stage}_ms", rr.Scalars(float(ms)))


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


def polytopes_of(safe_set: Any) -> list[Polytope]:
    """The 3-D polytopes that make up a safe set (one, or each part of a PartitionedSafeSet);
    TypeError for a set that has none."""
    if isinstance(safe_set, PartitionedSafeSet):
        return [p for part in safe_set.sets for p in polytopes_of(part)]
    poly = polytope_of(safe_set)
    if poly is None:
        raise TypeError(f"cannot draw a safe set of type {type(safe_set).__name__}")
    return [poly]


def log_safe_set(stream: rr.RecordingStream, safe_set: Any, path: str,
                 color: Sequence[int] = SET_COLOR, static: bool = False) -> None:
    """A Polytope or region as a Mesh3D from its vertices plus its edges as LineStrips3D (a
    region's inscribed ellipsoid at ``<path>/ellipsoid``), a PartitionedSafeSet as one mesh of
    all its parts, an Ellipsoid as Ellipsoids3D."""
    if isinstance(safe_set, Ellipsoid):
        _log_ellipsoid(stream, path, safe_set.center, safe_set.shape, color, static)
        return
    V: list[np.ndarray] = []
    T: list[np.ndarray] = []
    N: list[np.ndarray] = []
    edges: list[np.ndarray] = []
    for poly in polytopes_of(safe_set):
        v, t, n = polytope_mesh(poly.A, poly.b, poly.vertices())
        T.append(t + sum(len(x) for x in V))  # this part's vertices come after the others'
        V.append(v)
        N.append(n)
        edges += list(poly.edges())
    mesh = rr.Mesh3D(vertex_positions=np.concatenate(V), triangle_indices=np.concatenate(T),
                     vertex_normals=np.concatenate(N), albedo_factor=color)
    stream.log(path, mesh, rr.LineStrips3D(edges, colors=color[:3]), static=static)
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
                 prefix: str = "world/safe_set/corridor", previous: int = 0) -> None:
    """Each region C_i at ``<prefix>/<i>``; clears regions `len(regions)`..`previous` - 1 left
    from the corridor before."""
    for i, region in enumerate(regions):
        log_safe_set(stream, region, f"{prefix}/{i}", CORRIDOR_COLOR)
    for i in range(len(regions), previous):
        for path in (f"{prefix}/{i}", f"{prefix}/{i}/ellipsoid"):
            stream.log(path, rr.Clear(recursive=False))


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
    """(v, 2) vertices of the bounded polygon {x : A x ≤ b} (`regions.polytope_vertices`),
    counter-clockwise."""
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    X = polytope_vertices(A, b)
    if len(X) < 3:
        raise ValueError(f"the goal region {{x : A x <= b}} is empty or unbounded (A {A.tolist()})")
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
#: The camera at the decimated depth's and mask's resolution (`log_camera_pose`).
DECIMATED_CAMERA = "world/camera_decimated"


def log_camera_pose(stream: rr.RecordingStream, world_T_camera: np.ndarray,
                    intrinsics: Sequence[float], depth_decimation: int = 4) -> None:
    """``world/camera``: pose (4, 4) and pinhole (fx, fy, ppx, ppy, width, height; px);
    `DECIMATED_CAMERA`: the same pose and the pinhole of images decimated by
    `depth_decimation` (``[::n, ::n]``), so the depth and the mask are drawn to scale."""
    fx, fy, ppx, ppy, width, height = (float(v) for v in intrinsics)
    T = np.asarray(world_T_camera, dtype=float)
    pose = rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])
    stream.log("world/camera", pose, _pinhole(fx, fy, ppx, ppy, width, height))
    stream.log(DECIMATED_CAMERA, pose, _pinhole(*_decimated(fx, fy, ppx, ppy, width, height,
                                                            max(1, int(depth_decimation)))))


def _decimated(fx: float, fy: float, ppx: float, ppy: float, width: float, height: float,
               n: int) -> tuple[float, ...]:
    """The pinhole of an image sampled ``[::n, ::n]``: its pixel i is the full image's pixel
    n i (Rerun draws pixel i's centre at i + 0.5, hence the half-pixel shifts)."""
    return (fx / n, fy / n, (ppx - 0.5) / n + 0.5, (ppy - 0.5) / n + 0.5,
            len(range(0, int(width), n)), len(range(0, int(height), n)))


def _pinhole(fx: float, fy: float, ppx: float, ppy: float, width: float, height: float
             ) -> rr.Pinhole:
    return rr.Pinhole(focal_length=[fx, fy], principal_point=[ppx, ppy], width=int(width),
                      height=int(height), camera_xyz=rr.ViewCoordinates.RDF)


def log_camera_images(stream: rr.RecordingStream, color_bgr: np.ndarray | None = None,
                      depth_m: np.ndarray | None = None, mask: np.ndarray | None = None,
                      depth_decimation: int = 4, jpeg_quality: int = 80) -> None:
    """Colour (H, W, 3) BGR uint8 as JPEG; depth (H, W) m and the class mask (H, W) (ids of
    `MASK_CLASSES`), both decimated by `depth_decimation` and placed in the frame of
    `DECIMATED_CAMERA` (log its pinhole with the same decimation: `log_camera_pose`)."""
    import cv2

    if color_bgr is not None:
        ok, jpeg = cv2.imencode(".jpg", color_bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if ok:
            stream.log("world/camera/rgb",
                       rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
    d = max(1, int(depth_decimation))
    frame = rr.CoordinateFrame(f"tf#/{DECIMATED_CAMERA}")
    if depth_m is not None:  # millimetres as uint16 (the D435's own format), 0 = no data
        mm = np.nan_to_num(np.asarray(depth_m, dtype=float)[::d, ::d] * 1000.0, posinf=0.0)
        depth = np.clip(np.round(mm), 0, np.iinfo(np.uint16).max).astype(np.uint16)
        stream.log("world/camera/depth", rr.DepthImage(depth, meter=1000.0), frame)
    if mask is not None:
        mask = np.asarray(mask, dtype=np.uint8)[::d, ::d]
        stream.log("world/camera/mask", rr.SegmentationImage(mask), frame)


def log_mask_classes(stream: rr.RecordingStream) -> None:
    """The class names and colours of ``world/camera/mask``: an annotation context at ``world``
    (static; it applies to everything below, and keeps the camera's own entities free of
    static chunks)."""
    stream.log("world",
               rr.AnnotationContext([rr.AnnotationInfo(id=i, label=n, color=c)
                                     for i, n, c in MASK_CLASSES]), static=True)


# -- text, summary, blueprint -------------------------------------------------------------------
def log_text(stream: rr.RecordingStream, message: str, level: str = "INFO",
             **fields: str) -> None:
    """One ``log`` entry with a level (TRACE, DEBUG, INFO, WARN, ERROR, CRITICAL); `fields`
    (e.g. event, status, conflict) go with it as text columns for `mobile_arm.recording.inspect`."""
    extra = [rr.AnyValues(**fields)] if fields else []
    stream.log("log", rr.TextLog(message, level=level), *extra)


def log_summary(stream: rr.RecordingStream, summary: dict[str, Any]) -> None:
    """The run's JSON summary at ``run/summary`` (static: one per recording)."""
    text = dumps(summary, sort_keys=True)
    stream.log("run/summary", rr.TextDocument(text, media_type="text/plain"), static=True)


def default_blueprint() -> rrb.Blueprint:
    """3-D view, camera view, decimated depth and mask, margin plot, timing plot and the
    text log."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="world", origin="world"),
            rrb.Vertical(
                rrb.Spatial2DView(name="camera", origin="world/camera",
                                  contents=["+ $origin/**", "- /world/camera/depth",
                                            "- /world/camera/mask"]),
                rrb.Spatial2DView(name="depth and mask (decimated)", origin=DECIMATED_CAMERA,
                                  contents=["+ /world/camera/depth", "+ /world/camera/mask"]),
                rrb.TimeSeriesView(name="margins (m)", origin="control/margin"),
                rrb.TimeSeriesView(name="timing (ms)", origin="timing"),
                rrb.TextLogView(name="log", origin="log"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )
