"""The mobile arm as a Pinocchio model: edge points, their Jacobians, frames and exact distances.

Configuration ``q = [x, y, yaw, θ1 … θ6]`` (nq = nv = 9, u = q̇). Edge points are the paper's
a_1..a_5 (centres of J1, J2, J3, J5, J6), then the eight corners of every box the robot carries:
``base_corner_<i>``, ``camera_corner_<i>`` (camera body on link 3), ``tool_corner_<i>`` (gripper
beyond J6). Links are capsules between pairs of edge points (J1-J2, J2-J3, J3-J5, J5-J6), each
with its own radius; an edge point's ball has the largest radius of its links, so a safe set
that holds the balls holds the capsules (it is convex), and one that holds a box's corners holds
the box. ``[robot] protect = "paper"`` drops the camera and tool corners (the paper's model).

Any other model names its edge points explicitly (the rod of the maze: two points, one link):
``MobileArm(model, config, edge_frames=(...), edge_radii=(...), links=((0, 1),))``.
"""

from __future__ import annotations

import ctypes
import functools
import math
import re
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
import pinocchio as pin

from mobile_arm.config import Config, RobotConfig
from mobile_arm.model.dh import EDGE_JOINTS
from mobile_arm.model.urdf import BASE_JOINTS, mobile_arm_urdf

if TYPE_CHECKING:  # at run time coal is imported where distances need it (its bindings take
    import coal  # ~30 ms to import, and the safety filter never needs them)

#: The mobile arm's links as pairs of edge-point indices: J1-J2, J2-J3, J3-J5, J5-J6.
ARM_LINKS = ((0, 1), (1, 2), (2, 3), (3, 4))

#: Boxes whose corners are edge points by default; "paper" keeps only the base.
CARRIED_BOXES = {"whole_robot": ("base", "camera", "tool"), "paper": ("base",)}
_CORNER = re.compile(r"(\w+)_corner_(\d+)")
Z_EXTRUSION = 10.0  # m: a planar (n = 2) obstacle is a prism over |z| ≤ this for `distances`

# −[p]× = [[0, p2, −p1], [−p2, 0, p0], [p1, −p0, 0]] as P[:, index] * sign.
_SKEW_INDEX = np.array([[0, 2, 1], [2, 0, 0], [1, 0, 0]])
_SKEW_SIGN = np.array([[0.0, 1.0, -1.0], [-1.0, 0.0, 1.0], [1.0, -1.0, 0.0]])


class BoxLike(Protocol):
    """An oriented box of dimension `dim` (2: a planar box, the prism over it; or 3): centre
    (dim,), half sizes (dim,), rotation (dim, dim) box → world, and `distance` (m,) from points
    (m, dim) (0 inside), as `mobile_arm.geometry.box.Box` has them."""

    @property
    def center(self) -> np.ndarray: ...

    @property
    def half_sizes(self) -> np.ndarray: ...

    @property
    def rotation(self) -> np.ndarray: ...  # read-only, as a frozen Box's fields

    @property
    def dim(self) -> int: ...

    def distance(self, points: np.ndarray) -> np.ndarray: ...


def default_edge_points(
    model: pin.Model, robot: RobotConfig
) -> tuple[tuple[str, ...], np.ndarray, tuple[tuple[int, int], ...], np.ndarray]:
    """The mobile arm's (edge frames, edge radii (k,), links, link radii) found in `model`:
    J1, J2, J3, J5, J6 with the config's capsule radii, then the corners of the carried boxes
    (radius 0) that `robot.protect` selects."""
    names = [f.name for f in model.frames]
    links, link_radii = ARM_LINKS, np.array(robot.capsule_radii)
    joint_radii = [max(r for (i, j), r in zip(links, link_radii, strict=True) if k in (i, j))
                   for k in range(len(EDGE_JOINTS))]
    corners = []
    for body in CARRIED_BOXES[robot.protect]:
        found = [(int(m[2]), n) for n in names if (m := _CORNER.fullmatch(n)) and m[1] == body]
        corners += [n for _, n in sorted(found)]
    radii = np.array([*joint_radii, *[0.0] * len(corners)])
    return (*EDGE_JOINTS, *corners), radii, links, link_radii


class MobileArm:
    """Kinematics of the mobile arm (or of a reduced model of it, or of any model whose edge
    points are named) from Pinocchio.

    `edge_frames` (k names of model frames), `edge_radii` (k,) in m, `links` (pairs of edge-point
    indices) and `link_radii` (one per link, m; default: the smaller radius of its two ends) are
    discovered for the mobile arm when `edge_frames` is None. Frames named ``<body>_corner_<i>``
    (i = 0..7, ordered as `mobile_arm.model.urdf.box_corners`) form the box `body` for `distances`.
    """

    def __init__(
        self,
        model: pin.Model,
        config: Config | None = None,
        locked_yaw: float = 0.0,
        *,
        edge_frames: Sequence[str] | None = None,
        edge_radii: Sequence[float] | np.ndarray | None = None,
        links: Sequence[tuple[int, int]] | None = None,
        link_radii: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.locked_yaw = locked_yaw  # base yaw (rad) when base_yaw is not a joint of the model
        self._data = model.createData()
        # frame_pose has its own data and lock: other threads (perception) may ask for the
        # camera pose while the control thread runs the filter on `data`.
        self._frame_data, self._frame_lock = model.createData(), threading.Lock()
        self.config = config or Config()
        if edge_frames is None:
            edge_frames, edge_radii, links, link_radii = default_edge_points(
                model, self.config.robot
            )
        self.edge_names: tuple[str, ...] = tuple(edge_frames)
        #: (k,) radius (m) around each edge point that must stay free (0 at box corners).
        self.edge_radii = _radii("edge_radii", edge_radii, len(self.edge_names))
        #: Links as pairs of edge-point indices, and their capsule radii (m).
        self.links: tuple[tuple[int, int], ...] = _links(links, len(self.edge_names))
        self.link_radii = self._link_radii(link_radii)
        missing = [n for n in self.edge_names if not model.existFrame(n)]
        if missing or not self.edge_names:
            raise ValueError(f"edge frames {missing or '()'} are not frames of the model")
        self.edge_frame_ids = [model.getFrameId(n) for n in self.edge_names]
        #: Boxes made of edge points: body name → indices of its 8 corners in `edge_names`.
        self.boxes = _corner_boxes(self.edge_names)
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self._parent_joints = [model.frames[i].parentJoint for i in self.edge_frame_ids]
        self._placements = _placement_view(model, self._data)  # (njoints, 4, 3), zero copy
        # Edge points = L @ placements: row k holds the point's homogeneous coordinates in its
        # parent joint's frame, in that joint's 4 columns.
        L = np.zeros((len(self.edge_names), model.njoints, 4))
        for k, fid in enumerate(self.edge_frame_ids):
            L[k, self._parent_joints[k]] = [*model.frames[fid].placement.translation, 1.0]
        self._lift = L.reshape(len(self.edge_names), -1)
        #: The same edge points by parent joint (k,) and offset in its frame (k, 3): edge point
        #: k = the placement of joint edge_parents[k] (`placements`) applied to edge_offsets[k].
        self.edge_parents = np.array(self._parent_joints, dtype=np.int64)
        self.edge_offsets = np.ascontiguousarray(L[np.arange(len(L)), self._parent_joints, :3])
        # (k, 1, nv) 1 where joint velocity v moves edge point k (v supports its parent joint).
        support = np.zeros((len(self.edge_names), 1, model.nv))
        for k, j in enumerate(self._parent_joints):
            for s in model.supports[j][1:]:
                iv, nv = model.joints[s].idx_v, model.joints[s].nv
                support[k, 0, iv : iv + nv] = 1.0
        self.support = support
        self._jac = np.empty((len(self.edge_names), 3, model.nv))
        #: FK with joint Jacobians (`update_motion(q)`) or FK alone (`update_positions(q)`)
        #: into `data`, nothing returned: read through `placements` and `jacobian_columns`.
        self.update_motion = functools.partial(pin.computeJointJacobians, model, self._data)
        self.update_positions = functools.partial(pin.forwardKinematics, model, self._data)
        self._base_idx = {n: self.index(n) for n in BASE_JOINTS if n in self.joint_names}

    def _link_radii(self, link_radii: Sequence[float] | np.ndarray | None) -> np.ndarray:
        ends = np.array([min(self.edge_radii[i], self.edge_radii[j]) for i, j in self.links])
        if link_radii is None:
            return ends
        radii = _radii("link_radii", link_radii, len(self.links))
        if np.any(radii > ends + 1e-12):
            raise ValueError(
                f"link_radii {radii.tolist()} exceed the radii of their edge points "
                f"{ends.tolist()}: the safe set would not hold those capsules"
            )
        return radii

    @property
    def data(self) -> pin.Data:
        """Pinocchio data of `kinematics`, `motion`, `positions` and `edge_points` (one thread
        at a time; `frame_pose` is safe from any thread). Read-only: the edge points are read
        through a view of its joint placements."""
        return self._data

    @property
    def placements(self) -> np.ndarray:
        """(njoints, 4, 3) view of the last FK's joint placements in `data` (per joint
        the rotation's columns, then the translation), valid for the robot's lifetime."""
        return self._placements

    @property
    def jacobian_columns(self) -> np.ndarray:
        """(nv, 6) view of the last `update_motion`'s world joint Jacobian in `data`, per joint
        velocity its linear, then angular, column (C-contiguous), valid for the robot's
        lifetime."""
        Jt: np.ndarray = self._data.J.T
        if not Jt.flags.c_contiguous:
            raise RuntimeError("Pinocchio's joint Jacobian is not column-major")
        return Jt

    @classmethod
    def load(cls, urdf: str | Path | None = None, config: Config | None = None) -> MobileArm:
        """Load `urdf` (default: generated from `config`, identical to urdf/mobile_arm.urdf)."""
        config = config or Config()
        if urdf is None:
            model = pin.buildModelFromXML(mobile_arm_urdf(config.robot, config.limits))
        else:
            model = pin.buildModelFromUrdf(str(urdf))
        return cls(model, config)

    # -- configuration space ---------------------------------------------------------------
    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @property
    def lower(self) -> np.ndarray:
        """(nq,) lower position limits."""
        return np.array(self.model.lowerPositionLimit, dtype=float)

    @property
    def upper(self) -> np.ndarray:
        """(nq,) upper position limits."""
        return np.array(self.model.upperPositionLimit, dtype=float)

    @property
    def velocity_limit(self) -> np.ndarray:
        """(nv,) |q̇| limits (m/s, rad/s)."""
        return np.array(self.model.velocityLimit, dtype=float)

    def neutral(self) -> np.ndarray:
        """(nq,) base at the origin, every arm joint at zero."""
        return np.asarray(pin.neutral(self.model), dtype=float)

    def random_configuration(self, rng: np.random.Generator, base_range: float = 1.0) -> np.ndarray:
        """(nq,) uniform within the joint limits; base x, y within ±base_range, yaw within ±π."""
        lo, hi = self.lower, self.upper
        for name, bound in (("base_x", base_range), ("base_y", base_range), ("base_yaw", np.pi)):
            if name in self.joint_names:
                i = self.index(name)
                lo[i], hi[i] = -bound, bound
        return rng.uniform(lo, hi)

    def index(self, joint: str) -> int:
        """Index in q (and u) of a joint: base_x, base_y, base_yaw, joint1..6 or J1..J6."""
        name = f"joint{joint[1:]}" if joint in {f"J{i}" for i in range(1, 7)} else joint
        if name not in self.joint_names:
            raise KeyError(f"no joint {joint!r} in this model; joints: {list(self.joint_names)}")
        return int(self.model.joints[self.model.getJointId(name)].idx_q)

    def check_configuration(self, q: np.ndarray) -> np.ndarray:
        """Return `q` as a (nq,) float array; raise ValueError on a wrong shape or NaN/inf."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"q must have shape ({self.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"q must be finite, got {q}")
        return q

    # -- kinematics --------------------------------------------------------------------------
    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Edge points (k, 3) and their Jacobians (k, 3, nv), from one FK pass.

        ``computeJointJacobians`` gives every joint's motion in the world frame; the velocity of
        point p moved by joint v is ``J_lin[:, v] + J_ang[:, v] × p`` where v supports p's joint.
        The returned Jacobian is a buffer reused by the next call.
        """
        pin.computeJointJacobians(self.model, self._data, q)
        P = self._points()
        J = self._jac
        # J_lin + J_ang × p = J_lin − [p]× J_ang, for every point at once.
        J6 = self._data.J
        np.matmul(P[:, _SKEW_INDEX] * _SKEW_SIGN, J6[3:], out=J)
        J += J6[:3]
        J *= self.support
        return P, J

    def motion(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Edge points (k, 3) and the world-frame joint Jacobian (6, nv) (linear rows, then
        angular) of one FK pass: edge point k moves at ``(J[:3] + J[3:] × p_k) * support[k]``.
        Both are Pinocchio's or reused buffers, valid until the next call (q is not checked)."""
        pin.computeJointJacobians(self.model, self._data, q)
        return self._points(), self._data.J

    def motion_bounds(self, v_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds, over every configuration and every |u| ≤ v_max (nv,), on each edge point's
        speed ‖ṗ_k‖ (m/s) and, with u held constant, acceleration ‖p̈_k‖ (m/s²); (k,) each.

        ∂p/∂q_b is the unit axis e_b (prismatic b) or z_b × (p − o_b) (revolute b), of norm
        g_kb ≤ 1 or ρ_kb, the length of the chain from joint b's origin to the point (sum of
        the joint offsets, a triangle inequality). ∂²p/∂q_a∂q_b (a an ancestor of b, or a = b)
        is 0 for a prismatic a and z_a × ∂p/∂q_b for a revolute a, so of norm ≤ g_kb. Hence
        ‖ṗ‖ ≤ Σ_b v_b g_kb and ‖p̈‖ ≤ Σ_b g_kb v_b (v_b [b revolute] + 2 Σ_{revolute a < b} v_a).
        """
        model = self.model
        v = np.asarray(v_max, dtype=float)
        speed, accel = np.zeros(len(self.edge_names)), np.zeros(len(self.edge_names))
        for k, fid in enumerate(self.edge_frame_ids):
            chain = list(model.supports[self._parent_joints[k]])[1:]  # root first
            reach = np.linalg.norm(model.frames[fid].placement.translation)
            rotating = 0.0  # Σ v_a over the revolute joints above the current one
            lengths = [np.linalg.norm(model.jointPlacements[c].translation) for c in chain]
            for i, b in enumerate(chain):
                kind = _joint_kind(model.joints[b])
                vb = v[model.joints[b].idx_v]
                g = 1.0 if kind == "prismatic" else reach + sum(lengths[i + 1 :])
                speed[k] += vb * g
                accel[k] += g * vb * ((vb if kind == "revolute" else 0.0) + 2.0 * rotating)
                rotating += vb if kind == "revolute" else 0.0
        return speed, accel

    def positions(self, q: np.ndarray) -> np.ndarray:
        """(k, 3) edge points from FK alone (no Jacobians; q is not checked)."""
        pin.forwardKinematics(self.model, self._data, q)
        return self._points()

    def _points(self) -> np.ndarray:
        """(k, 3) edge points from the joint placements of the last FK."""
        P: np.ndarray = self._lift.dot(self._placements.reshape(-1, 3))
        return P

    def edge_points(self, q: np.ndarray) -> np.ndarray:
        """(k, 3) world positions of the edge points, order `edge_names`."""
        return self.positions(self.check_configuration(q))

    def edge_jacobians(self, q: np.ndarray) -> np.ndarray:
        """(k, 3, nv) world-frame Jacobians of the edge points (a fresh array)."""
        return self.kinematics(self.check_configuration(q))[1].copy()

    def frame_pose(self, name: str, q: np.ndarray) -> np.ndarray:
        """(4, 4) world pose of a named frame (e.g. "camera", "tool", "J3")."""
        if not self.model.existFrame(name):
            raise KeyError(f"no frame {name!r} in the model")
        q = self.check_configuration(q)
        with self._frame_lock:
            pin.framesForwardKinematics(self.model, self._frame_data, q)
            return np.array(self._frame_data.oMf[self.model.getFrameId(name)].homogeneous)

    def reduced(self, joints: Sequence[str], q_ref: np.ndarray | None = None) -> MobileArm:
        """Model with only base x, y and `joints` (e.g. ["J1", "J2"]) free; the rest locked at
        `q_ref` (default neutral). The paper's cases: J1; J1,J2; J1,J2,J3; J1,J2,J3,J5."""
        keep = set(BASE_JOINTS[:2]) | {self.joint_names[self.index(j)] for j in joints}
        lock = [self.model.getJointId(n) for n in self.joint_names if n not in keep]
        q_ref = self.neutral() if q_ref is None else self.check_configuration(q_ref)
        reduced = pin.buildReducedModel(self.model, lock, q_ref)
        return MobileArm(
            reduced, self.config, locked_yaw=self.base_yaw(q_ref), edge_frames=self.edge_names,
            edge_radii=self.edge_radii, links=self.links, link_radii=self.link_radii,
        )

    def base_yaw(self, q: np.ndarray) -> float:
        """Base yaw (rad) at q: q's base_yaw, or the locked value in a reduced model."""
        i = self._base_idx.get("base_yaw")
        return self.locked_yaw if i is None else float(q[i])

    def base_velocity_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(M_cos, M_sin, M_const), each (3, nv), with the map from u to the base's body velocity
        (vx, vy, ω) M(yaw) = M_cos cos(yaw) + M_sin sin(yaw) + M_const; None without base x, y."""
        idx = self._base_idx
        if "base_x" not in idx or "base_y" not in idx:
            return None
        M_cos, M_sin, M_const = (np.zeros((3, self.nv)) for _ in range(3))
        ix, iy = idx["base_x"], idx["base_y"]
        M_cos[0, ix] = M_cos[1, iy] = 1.0  # vx = c ẋ + s ẏ, vy = −s ẋ + c ẏ
        M_sin[0, iy], M_sin[1, ix] = 1.0, -1.0
        if "base_yaw" in idx:
            M_const[2, idx["base_yaw"]] = 1.0
        return M_cos, M_sin, M_const

    def base_velocity_map(self, q: np.ndarray) -> np.ndarray | None:
        """(3, nv) map from u to the base's body velocity (vx, vy, ω), or None without a base."""
        terms = self.base_velocity_terms()
        if terms is None:
            return None
        yaw = self.base_yaw(q)
        M: np.ndarray = terms[0] * math.cos(yaw) + terms[1] * math.sin(yaw) + terms[2]
        return M

    # -- exact distances (coal) ------------------------------------------------------------
    def body_names(self) -> list[str]:
        """Names of the bodies `distances` reports: the links ("J1-J2", ...), then the boxes
        made of edge points ("base", "camera", "tool")."""
        names = [f"{self.edge_names[i]}-{self.edge_names[j]}" for i, j in self.links]
        return [*names, *self.boxes]

    def clearance(self, q: np.ndarray, obstacles: Sequence[BoxLike]) -> float:
        """Exact smallest coal distance (m, < 0 in penetration) from the robot's bodies at q to
        the obstacles (inf without any), the minimum of `distances`. Boxes that provably lie
        farther than another box's upper bound are skipped: a box is measured unless its
        distance to the robot's bounding ball exceeds the smallest distance of an edge point's
        ball to a box (a point of a body, so an upper bound)."""
        if not obstacles:
            return math.inf
        P = self.positions(q)
        n = obstacles[0].dim
        radii = self.edge_radii
        center = P.mean(axis=0)
        R = float(np.max(np.linalg.norm(P - center, axis=1) + radii))
        lower = np.array([b.distance(center[:n])[0] for b in obstacles]) - R
        upper = np.array([np.min(b.distance(P[:, :n]) - radii) for b in obstacles])
        near = [b for b, lo in zip(obstacles, lower, strict=True) if lo <= upper.min()]
        return float(self.distances(q, near).min())

    def distances(self, q: np.ndarray, boxes: Sequence[BoxLike]) -> np.ndarray:
        """(n_bodies, n_boxes) exact distances (m, negative = penetration depth) from each link
        capsule and each box of corner edge points to each oriented box, by coal. Obstacles are
        `mobile_arm.geometry.box.Box` (n = 2 is extruded over |z| ≤ Z_EXTRUSION) or any BoxLike."""
        P = self.edge_points(q)
        bodies = [
            _capsule(P[i], P[j], float(r)) for (i, j), r in zip(self.links, self.link_radii,
                                                                strict=True)
        ]
        bodies += [_box_from_corners(P[idx]) for idx in self.boxes.values()]
        import coal

        out = np.empty((len(bodies), len(boxes)))
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        for j, b in enumerate(boxes):
            shape, tf = coal_box(b)
            for i, (geom, gtf) in enumerate(bodies):
                res.clear()
                out[i, j] = coal.distance(geom, gtf, shape, tf, req, res)
        return out


def _joint_kind(joint: pin.JointModel) -> str:
    """"revolute" or "prismatic" for the 1-DOF joints a mobile arm is made of."""
    name = joint.shortname()
    if joint.nv == 1 and name.startswith("JointModelR"):
        return "revolute"
    if joint.nv == 1 and name.startswith("JointModelP"):
        return "prismatic"
    raise ValueError(f"joint type {name} is not supported (revolute or prismatic, 1 DOF)")


def _radii(name: str, values: Sequence[float] | np.ndarray | None, n: int) -> np.ndarray:
    r = np.array(values if values is not None else [], dtype=float).reshape(-1)
    if r.shape != (n,) or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ValueError(f"{name} must be {n} finite radii ≥ 0 m, got {r.tolist()}")
    return r


def _links(links: Sequence[tuple[int, int]] | None, k: int) -> tuple[tuple[int, int], ...]:
    pairs = tuple((int(i), int(j)) for i, j in (links or ()))
    bad = [p for p in pairs if not (0 <= p[0] < k and 0 <= p[1] < k and p[0] != p[1])]
    if bad:
        raise ValueError(f"links {bad} must be pairs of distinct edge-point indices in [0, {k})")
    return pairs


def _corner_boxes(edge_names: Sequence[str]) -> dict[str, np.ndarray]:
    """Body name → (8,) indices of its corners 0..7, for every complete set of corners."""
    found: dict[str, dict[int, int]] = {}
    for k, name in enumerate(edge_names):
        if m := _CORNER.fullmatch(name):
            found.setdefault(m[1], {})[int(m[2])] = k
    complete = {b: c for b, c in found.items() if set(c) == set(range(8))}
    return {b: np.array([c[i] for i in range(8)]) for b, c in complete.items()}


def _placement_view(model: pin.Model, data: pin.Data) -> np.ndarray:
    """(njoints, 4, 3) view of ``data.oMi``, without copying: per joint the rotation's columns,
    then the translation (Pinocchio stores each SE3 as 12 contiguous doubles, column-major)."""
    n = model.njoints
    address = data.oMi[0].rotation.__array_interface__["data"][0]
    view = np.frombuffer((ctypes.c_double * (12 * n)).from_address(address), dtype=float)
    view = view.reshape(n, 4, 3)
    q = pin.integrate(model, pin.neutral(model), np.linspace(0.1, 0.9, model.nv))
    pin.forwardKinematics(model, data, q)
    for j in range(n):
        M = data.oMi[j]
        if not (np.array_equal(view[j, :3].T, M.rotation)
                and np.array_equal(view[j, 3], M.translation)):
            raise RuntimeError("Pinocchio's joint placements are not 12 contiguous doubles each")
    return view


def _capsule(a: np.ndarray, b: np.ndarray, radius: float) -> tuple[coal.Capsule, coal.Transform3s]:
    """coal capsule of `radius` around segment a-b (its z axis along the segment)."""
    import coal

    d = b - a
    length = float(np.linalg.norm(d))
    z = d / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).toRotationMatrix()
    return coal.Capsule(radius, length), coal.Transform3s(R, (a + b) / 2)


def _box_from_corners(C: np.ndarray) -> tuple[coal.Box, coal.Transform3s]:
    """coal box through corners C (8, 3) ordered as `mobile_arm.model.urdf.box_corners`."""
    import coal

    edges = np.column_stack([C[0] - C[2], C[0] - C[1], C[4] - C[0]])  # x, y, z edges
    size = np.linalg.norm(edges, axis=0)
    R = edges / size
    return coal.Box(*size), coal.Transform3s(R, C.mean(axis=0))


def coal_box(b: BoxLike) -> tuple[coal.Box, coal.Transform3s]:
    """coal shape and placement of an oriented box (a planar one: the prism over it)."""
    import coal

    center, half, R = (np.asarray(v, dtype=float) for v in (b.center, b.half_sizes, b.rotation))
    if center.shape == (2,):  # a planar Box: the prism over it
        R3 = np.eye(3)
        R3[:2, :2] = R
        center, half, R = np.r_[center, 0.0], np.r_[half, Z_EXTRUSION], R3
    return coal.Box(*(2.0 * half)), coal.Transform3s(R, center)


__all__ = ["ARM_LINKS", "BoxLike", "MobileArm", "coal_box", "default_edge_points"]
