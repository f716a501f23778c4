"""Rerun recording of the robot and the safety filter, with the entity paths of DESIGN.md.

One `RecordingStream` per run, saved to an ``.rrd`` file; timelines ``tick`` (sequence) and
``time`` (duration, s). Paths: ``world/robot/edge_points``, ``world/robot/links`` (radii = link
radius), ``world/robot/tool``, ``world/safe_set/current``, ``control/u_nominal``,
``control/u_safe``, ``control/margin/<edge point>``, ``timing/<stage>_ms``, ``log``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from mobile_arm.cbf import FilterResult
from mobile_arm.robot import LINKS, MobileArm
from mobile_arm.safe_sets import Polytope

EDGE_COLOR = (230, 60, 60)
LINK_COLOR = (60, 110, 230)
SET_COLOR = (60, 200, 120)


class Recorder:
    """Writes one run to an ``.rrd`` file."""

    def __init__(self, path: str | Path, application_id: str = "mobile_arm") -> None:
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(path))

    def set_time(self, tick: int, seconds: float) -> None:
        self.rec.set_time("tick", sequence=tick)
        self.rec.set_time("time", duration=seconds)

    def log_robot(self, robot: MobileArm, q: np.ndarray) -> None:
        """Edge points, link capsules as thick segments, and the tool point at q."""
        P = robot.edge_points(q)
        self.rec.log("world/robot/edge_points", rr.Points3D(P, colors=EDGE_COLOR, radii=0.008))
        strips = [P[[i, j]] for i, j in LINKS]
        radius = robot.config.robot.link_radius
        self.rec.log("world/robot/links", rr.LineStrips3D(strips, radii=radius, colors=LINK_COLOR))
        tool = robot.frame_pose("tool", q)[:3, 3]
        self.rec.log("world/robot/tool", rr.Points3D([tool], radii=0.01))

    def log_safe_set(self, safe_set: Polytope, path: str = "world/safe_set/current") -> None:
        """The polytope's edges (log once per set, not every tick)."""
        self.rec.log(path, rr.LineStrips3D(list(safe_set.edges()), colors=SET_COLOR))

    def log_filter(
        self, robot: MobileArm, u_nominal: np.ndarray, res: FilterResult, step_ms: float
    ) -> None:
        """Nominal and safe commands (nv series each, order robot.joint_names), the margin of
        each edge point, the step time."""
        self.rec.log("control/u_nominal", rr.Scalars(np.asarray(u_nominal, dtype=float)))
        self.rec.log("control/u_safe", rr.Scalars(res.u))
        for name, m in zip(robot.edge_names, res.margins, strict=True):
            self.rec.log(f"control/margin/{name}", rr.Scalars(float(m)))
        self.rec.log("timing/filter_ms", rr.Scalars(step_ms))
        if res.braking:
            self.rec.log("log", rr.TextLog(f"{res.status.value}: {res.conflict}", level="WARN"))

    def log_text(self, message: str) -> None:
        self.rec.log("log", rr.TextLog(message))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
