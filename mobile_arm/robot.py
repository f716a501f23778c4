"""The mobile arm as a Pinocchio model: edge points, their Jacobians, frames and exact distances.

Configuration ``q = [x, y, yaw, θ1 … θ6]`` (nq = nv = 9, u = q̇). Edge points are the paper's
a_1..a_5 (centres of J1, J2, J3, J5, J6) followed by the eight corners of the base box; links
are the segments between consecutive arm edge points, capsules of radius ``link_radius``. As in
the paper, only these capsules and the base box are protected: the camera body on link 3 and a
gripper beyond J6 must fit inside them (choose ``link_radius`` accordingly).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import coal
import numpy as np
import pinocchio as pin

from mobile_arm.config import Config
from mobile_arm.dh import EDGE_JOINTS
from mobile_arm.urdf import BASE_JOINTS, mobile_arm_urdf

#: Arm links as pairs of edge-point indices: J1-J2, J2-J3, J3-J5, J5-J6.
LINKS = ((0, 1), (1, 2), (2, 3), (3, 4))


# −[p]× = [[0, p2, −p1], [−p2, 0, p0], [p1, −p0, 0]] as P[:, index] * sign.
_SKEW_INDEX = np.array([[0, 2, 1], [2, 0, 0], [1, 0, 0]])
_SKEW_SIGN = np.array([[0.0, 1.0, -1.0], [-1.0, 0.0, 1.0], [1.0, -1.0, 0.0]])


class BoxLike(Protocol):
    """An oriented box: centre (3,), half sizes (3,), rotation (3, 3) box → world."""

    center: np.ndarray
    half_sizes: np.ndarray
    rotation: np.ndarray


class MobileArm:
    """Kinematics of the mobile arm (or of a reduced model of it) from Pinocchio."""

    def __init__(
        self, model: pin.Model, config: Config | None = None, locked_yaw: float = 0.0
    ) -> None:
        self.model = model
        self.locked_yaw = locked_yaw  # base yaw (rad) when base_yaw is not a joint of the model
        self.data = model.createData()
        self.config = config or Config()
        names = [f.name for f in model.frames]
        corners = [n for n in names if re.fullmatch(r"base_corner_\d+", n)]
        self.edge_names: tuple[str, ...] = (*EDGE_JOINTS, *corners)
        self.edge_frame_ids = [model.getFrameId(n) for n in self.edge_names]
        r = self.config.robot.link_radius
        #: (k,) radius around each edge point that must stay free (0 at the exact box corners).
        self.edge_radii = np.array([r] * len(EDGE_JOINTS) + [0.0] * len(corners))
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self._parent_joints = [model.frames[i].parentJoint for i in self.edge_frame_ids]
        # Edge points as homogeneous points (k, 4) in their parent joint's frame, grouped so
        # that FK reads each parent placement once.
        self._joints = sorted(set(self._parent_joints))
        self._group = np.array([self._joints.index(j) for j in self._parent_joints])
        self._local = np.array(
            [[*model.frames[i].placement.translation, 1.0] for i in self.edge_frame_ids]
        )
        # (k, 1, nv) 1 where joint velocity v moves edge point k (v supports its parent joint).
        support = np.zeros((len(self.edge_names), 1, model.nv))
        for k, j in enumerate(self._parent_joints):
            for s in model.supports[j][1:]:
                iv, nv = model.joints[s].idx_v, model.joints[s].nv
                support[k, 0, iv : iv + nv] = 1.0
        self._support = support
        self._jac = np.empty((len(self.edge_names), 3, model.nv))
        self._base_idx = {n: self.index(n) for n in BASE_JOINTS if n in self.joint_names}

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
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def lower(self) -> np.ndarray:
        """(nq,) lower position limits."""
        return self.model.lowerPositionLimit.copy()

    @property
    def upper(self) -> np.ndarray:
        """(nq,) upper position limits."""
        return self.model.upperPositionLimit.copy()

    @property
    def velocity_limit(self) -> np.ndarray:
        """(nv,) |q̇| limits (m/s, rad/s)."""
        return self.model.velocityLimit.copy()

    def neutral(self) -> np.ndarray:
        """(nq,) base at the origin, every arm joint at zero."""
        return pin.neutral(self.model)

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
        return self.model.joints[self.model.getJointId(name)].idx_q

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
        pin.computeJointJacobians(self.model, self.data, q)
        P = self._points()
        J = self._jac
        # J_lin + J_ang × p = J_lin − [p]× J_ang, for every point at once.
        J6 = self.data.J
        np.matmul(P[:, _SKEW_INDEX] * _SKEW_SIGN, J6[3:], out=J)
        J += J6[:3]
        J *= self._support
        return P, J

    def positions(self, q: np.ndarray) -> np.ndarray:
        """(k, 3) edge points from FK alone (no Jacobians; q is not checked)."""
        pin.forwardKinematics(self.model, self.data, q)
        return self._points()

    def _points(self) -> np.ndarray:
        """(k, 3) edge points from the joint placements of the last FK."""
        oMi = self.data.oMi.tolist()
        H = np.array([oMi[j].homogeneous for j in self._joints])[self._group]
        return np.einsum("kij,kj->ki", H[:, :3], self._local)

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
        pin.framesForwardKinematics(self.model, self.data, self.check_configuration(q))
        return self.data.oMf[self.model.getFrameId(name)].homogeneous.copy()

    def reduced(self, joints: Sequence[str], q_ref: np.ndarray | None = None) -> MobileArm:
        """Model with only base x, y and `joints` (e.g. ["J1", "J2"]) free; the rest locked at
        `q_ref` (default neutral). The paper's cases: J1; J1,J2; J1,J2,J3; J1,J2,J3,J5."""
        keep = set(BASE_JOINTS[:2]) | {self.joint_names[self.index(j)] for j in joints}
        lock = [self.model.getJointId(n) for n in self.joint_names if n not in keep]
        q_ref = self.neutral() if q_ref is None else self.check_configuration(q_ref)
        reduced = pin.buildReducedModel(self.model, lock, q_ref)
        return MobileArm(reduced, self.config, locked_yaw=self.base_yaw(q_ref))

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
        return terms[0] * math.cos(yaw) + terms[1] * math.sin(yaw) + terms[2]

    # -- exact distances (coal) ------------------------------------------------------------
    def body_names(self) -> list[str]:
        """Names of the bodies `distances` reports: the four arm links, then the base."""
        names = [f"{self.edge_names[i]}-{self.edge_names[j]}" for i, j in LINKS]
        return [*names, "base"] if self.has_base else names

    @property
    def has_base(self) -> bool:
        return self.model.existFrame("base_link")

    def distances(self, q: np.ndarray, boxes: Sequence[BoxLike]) -> np.ndarray:
        """(n_bodies, n_boxes) exact distances (m, negative = penetration depth) from each link
        capsule and the base box to each oriented box, by coal."""
        q = self.check_configuration(q)
        P = self.edge_points(q)
        bodies = [_capsule(P[i], P[j], self.config.robot.link_radius) for i, j in LINKS]
        if self.has_base:
            base = pin.updateFramePlacement(
                self.model, self.data, self.model.getFrameId("base_link")
            )
            size = np.array(self.config.robot.base_size)
            center = base.act(np.array([0.0, 0.0, size[2] / 2]))
            bodies.append((coal.Box(*size), coal.Transform3s(base.rotation, center)))
        out = np.empty((len(bodies), len(boxes)))
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        for j, b in enumerate(boxes):
            shape = coal.Box(*(2.0 * np.asarray(b.half_sizes, dtype=float)))
            tf = coal.Transform3s(np.asarray(b.rotation, dtype=float), np.asarray(b.center, float))
            for i, (geom, gtf) in enumerate(bodies):
                res.clear()
                out[i, j] = coal.distance(geom, gtf, shape, tf, req, res)
        return out


def _capsule(a: np.ndarray, b: np.ndarray, radius: float) -> tuple[coal.Capsule, coal.Transform3s]:
    """coal capsule of `radius` around segment a-b (its z axis along the segment)."""
    d = b - a
    length = float(np.linalg.norm(d))
    z = d / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).toRotationMatrix()
    return coal.Capsule(radius, length), coal.Transform3s(R, (a + b) / 2)


__all__ = ["LINKS", "BoxLike", "MobileArm"]
