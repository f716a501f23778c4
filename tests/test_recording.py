"""The Rerun recording of `mobile-arm check`, read back from the .rrd file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from mobile_arm import MobileArm, Polytope
from mobile_arm.cli import main


def read(path: Path) -> dict[str, list]:
    """entity path -> record batches."""
    out: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        out.setdefault(str(chunk.entity_path), []).append(chunk.to_record_batch())
    return out


def column(batches: list, name: str) -> list:
    return [v for b in batches for v in b.column(name).to_pylist()]


def test_check_recording_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "check.rrd"
    assert main(["check", "--steps", "30", "--record", str(path)]) == 0
    data = read(path)
    robot = MobileArm.load()
    for entity in (
        "/world/robot/edge_points",
        "/world/robot/links",
        "/world/robot/tool",
        "/world/safe_set/current",
        "/control/u_nominal",
        "/control/u_safe",
        "/control/margin/J5",
        "/control/margin/base_corner_7",
        "/timing/filter_ms",
    ):
        assert entity in data, (entity, sorted(data))
    points = column(data["/world/robot/edge_points"], "Points3D:positions")
    assert len(points) == 30
    np.testing.assert_allclose(points[0], robot.edge_points(robot.neutral()), atol=1e-6)
    radii = column(data["/world/robot/links"], "LineStrips3D:radii")
    np.testing.assert_allclose(radii[0], robot.config.robot.link_radius, rtol=1e-6)
    u_safe = column(data["/control/u_safe"], "Scalars:scalars")
    assert len(u_safe) == 30 and len(u_safe[0]) == robot.nv
    edges = column(data["/world/safe_set/current"], "LineStrips3D:strips")[0]
    assert len(edges) == 12  # the box has 12 edges


def test_polytope_edges_of_a_box() -> None:
    E = Polytope.from_box([0, 0, 0], [1, 2, 3]).edges()
    lengths = sorted(np.linalg.norm(E[:, 1] - E[:, 0], axis=1).round(12))
    assert lengths == [1.0] * 4 + [2.0] * 4 + [3.0] * 4
