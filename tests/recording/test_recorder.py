"""The run's Rerun recording, read back from the .rrd file with Rerun's own reader.

References: the values the run computed (FK, filter results, boxes), Rerun's own encoding of the
same data through ``rr.log`` (for the batched Arrow columns), scipy's convex hull (safe-set
meshes), ``rerun rrd verify``, and a second process that receives the live stream.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import rerun as rr
import rerun_cli

from mobile_arm import MobileArm, Polytope, SafetyFilter
from mobile_arm.cli import main
from mobile_arm.config import ConfigError
from mobile_arm.geometry.box import Box
from mobile_arm.recording import Recorder, RecordingConfig
from mobile_arm.recording.live import add_arguments, parse_live
from mobile_arm.recording.rerun_log import (
    STATUS_CODES,
    TickColumns,
    log_robot_model,
    margin_colors,
    polygon,
    polytope_mesh,
    robot_rows,
)
from mobile_arm.safety.cbf import FilterResult, Status
from mobile_arm.safety.safe_sets import Ellipsoid
from tests.reference.rerun import by_tick, column, read

RERUN = str(Path(rerun_cli.__file__).with_name("rerun"))  # the binary (not its wrapper script)








def verify(path: Path) -> None:
    done = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


@contextmanager
def viewer(args: list[str]) -> Iterator[subprocess.Popen]:
    """A Rerun process (server or viewer client) on loopback, always ended afterwards."""
    proc = subprocess.Popen([RERUN, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port = int(args[args.index("--port") + 1])
    try:
        deadline = time.monotonic() + 30
        while True:  # until it listens on its --port
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and proc.poll() is None, "rerun did not start"
                time.sleep(0.1)
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # a saving process writes its file and exits
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=20)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def closed_loop(robot: MobileArm, rec: Recorder, ticks: int, box: Polytope,
                obstacles: list[Box]) -> list[tuple[np.ndarray, np.ndarray, FilterResult]]:
    """The check loop (a nominal command pushing into the walls), recorded; (q, u_p, res)."""
    f = SafetyFilter(robot)
    phase = np.linspace(0.0, np.pi, robot.nv)
    q, out = robot.neutral(), []
    rec.set_time(0, 0.0)
    rec.log_safe_set(box)
    for k in range(ticks):
        u_p = 1.5 * robot.velocity_limit * np.sin(0.7 * k * f.dt + phase)
        res = f.filter(q, u_p, box)
        rec.set_time(k, k * f.dt)
        rec.log_obstacles(obstacles)
        rec.log_robot(robot, q, res.margins)
        rec.log_filter(robot, u_p, res, 0.05 + 0.001 * k)
        rec.log_timing({"planner": 0.2 + 0.01 * k})
        out.append((q.copy(), u_p, res))
        q = q + res.u * f.dt
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, robot: MobileArm):
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    box = Polytope.from_box([-0.5, -0.5, -0.02], [0.9, 0.5, 0.6])
    obstacles = [Box.from_yaw([1.2, 0.3, 0.2], [0.1, 0.2, 0.2], 0.4),
                 Box([0.5, -1.0, 0.3], [0.2, 0.1, 0.3], pin.rpy.rpyToMatrix(0.3, -0.2, 1.0))]
    with Recorder(path, config=RecordingConfig(batch_ticks=7)) as rec:
        steps = closed_loop(robot, rec, 60, box, obstacles)
        rec.log_outcome("ok", "the check ran", {"ticks": 60})
    return path, read(path), steps, obstacles


# -- what the run computed is what the file holds -----------------------------------------------
def test_run_reads_back_to_what_it_computed(run, robot: MobileArm) -> None:
    path, data, steps, _ = run
    points = by_tick(data["/world/robot/edge_points"], "Points3D:positions")
    margins = {n: by_tick(data[f"/control/margin/{n}"], "Scalars:scalars")
               for n in robot.edge_names}
    u_nom = by_tick(data["/control/u_nominal"], "Scalars:scalars")
    u_safe = by_tick(data["/control/u_safe"], "Scalars:scalars")
    status = by_tick(data["/control/status"], "Scalars:scalars")
    assert sorted(points) == list(range(len(steps)))
    for k, (q, u_p, res) in enumerate(steps):
        np.testing.assert_allclose(points[k], robot.edge_points(q), atol=1e-6)
        np.testing.assert_allclose([margins[n][k][0] for n in robot.edge_names], res.margins,
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(u_nom[k], u_p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(u_safe[k], res.u, rtol=0, atol=1e-12)
        assert status[k] == [STATUS_CODES[res.status.name]]
    colors = by_tick(data["/world/robot/edge_points"], "Points3D:colors")
    for k in (0, 17, 59):
        rgb = margin_colors(steps[k][2].margins).astype(np.uint32)
        assert colors[k] == ((rgb[:, 0] << 24) | (rgb[:, 1] << 16) | (rgb[:, 2] << 8) | 255
                             ).tolist()
    active = by_tick(data["/control/active"], "active")
    want = [",".join(f"{p}:{j}" for p, j in res.active) for _, _, res in steps]
    assert [active[k][0] for k in range(len(steps))] == want and any(want)
    names = by_tick(data["/control/u_safe"], "SeriesLines:names")
    assert names[0] == list(robot.joint_names)
    times = by_tick(data["/control/u_safe"], "time")
    assert times[10].total_seconds() == pytest.approx(10 * 0.02, abs=1e-9)
    verify(path)


def test_obstacles_read_back_as_oriented_boxes(run) -> None:
    _, data, _, obstacles = run
    batches = data["/world/obstacles"]
    assert len(column(batches, "Boxes3D:centers")) == 1  # unchanged boxes are logged once
    centers = column(batches, "Boxes3D:centers")[0]
    half = column(batches, "Boxes3D:half_sizes")[0]
    quats = column(batches, "Boxes3D:quaternions")[0]
    for b, c, h, xyzw in zip(obstacles, centers, half, quats, strict=True):
        np.testing.assert_allclose(c, b.center, atol=1e-6)
        np.testing.assert_allclose(h, b.half_sizes, atol=1e-6)
        R = pin.Quaternion(np.array(xyzw, dtype=float)).toRotationMatrix()  # x, y, z, w
        np.testing.assert_allclose(R, b.rotation, atol=1e-6)


def test_links_and_model_transforms_follow_the_robot(run, robot: MobileArm) -> None:
    _, data, steps, _ = run
    strips = by_tick(data["/world/robot/links"], "LineStrips3D:strips")
    radii = by_tick(data["/world/robot/links"], "LineStrips3D:radii")
    q = steps[30][0]
    P = robot.edge_points(q)
    np.testing.assert_allclose(strips[30], P[np.array(robot.links)], atol=1e-6)
    np.testing.assert_allclose(radii[30], robot.link_radii, rtol=1e-6)
    # the joint transform of J3 equals Pinocchio's placement of joint3 (mat3x3 column-major)
    tf = data["/world/robot/model/joint3"]
    t = by_tick(tf, "Transform3D:translation")[30]
    m = by_tick(tf, "Transform3D:mat3x3")[30]
    pin.forwardKinematics(robot.model, robot.data, q)
    M = robot.data.oMi[robot.model.getJointId("joint3")]
    np.testing.assert_allclose(t[0], M.translation, atol=1e-6)
    np.testing.assert_allclose(np.reshape(m[0], (3, 3)).T, M.rotation, atol=1e-6)
    # the URDF's collision geometry is below it, static
    shapes = [e for e in data if e.startswith("/world/robot/model/joint3/geometry_")]
    assert len(shapes) == 3  # a cylinder and two spheres


def test_safe_set_is_a_mesh_with_its_edges(run) -> None:
    _, data, _, _ = run
    batches = data["/world/safe_set/current"]
    assert len(column(batches, "LineStrips3D:strips")[0]) == 12  # the box's 12 edges
    V = np.array(column(batches, "Mesh3D:vertex_positions")[0])
    T = np.array(column(batches, "Mesh3D:triangle_indices")[0])
    assert len(T) == 12 and V.min(axis=0).tolist() == pytest.approx([-0.5, -0.5, -0.02])


def test_run_summary_and_outcome_are_recorded(run, robot: MobileArm) -> None:
    _, data, _, _ = run
    summary = json.loads(column(data["/run/summary"], "TextDocument:text")[0][0])
    recorded = summary.pop("recorded")
    assert summary == {"ticks": 60, "outcome": "ok", "reason": "the check ran"}
    M = np.array([res.margins for _, _, res in run[2]])  # (ticks, k) as the run computed them
    assert recorded["braking_events"] == []
    assert recorded["min_margin"] == {
        name: {"margin_m": float(M[:, j].min()), "tick": int(np.argmin(M[:, j]))}
        for j, name in enumerate(robot.edge_names)}
    texts = [t[0] for t in column(data["/log"], "TextLog:text")]
    assert "outcome: ok: the check ran" in texts


def test_check_recording_reads_back(tmp_path: Path, robot: MobileArm) -> None:
    path = tmp_path / "check.rrd"
    assert main(["check", "--steps", "30", "--record", str(path)]) == 0
    data = read(path)
    for entity in ("/world/robot/edge_points", "/world/robot/links", "/world/robot/tool",
                   "/world/safe_set/current", "/control/u_nominal", "/control/u_safe",
                   "/control/margin/J5", "/control/margin/base_corner_7", "/timing/filter_ms"):
        assert entity in data, (entity, sorted(data))
    points = column(data["/world/robot/edge_points"], "Points3D:positions")
    assert len(points) == 30
    np.testing.assert_allclose(points[0], robot.edge_points(robot.neutral()), atol=1e-6)
    u_safe = column(data["/control/u_safe"], "Scalars:scalars")
    assert len(u_safe) == 30 and len(u_safe[0]) == robot.nv
    verify(path)


# -- the batched Arrow columns against Rerun's own encoding -------------------------------------
def test_tick_columns_encode_like_rerun_itself(tmp_path: Path, robot: MobileArm) -> None:
    """Every per-tick component, logged once through TickColumns and once through rr.log per
    tick, reads back identically."""
    rng = np.random.default_rng(3)
    mine, theirs = tmp_path / "mine.rrd", tmp_path / "theirs.rrd"
    a, b = rr.RecordingStream("a"), rr.RecordingStream("b")
    a.save(str(mine))
    b.save(str(theirs))
    cols = TickColumns(a, batch_ticks=4)
    paths = ("s/x", "s/y", "s/z")
    for k in range(11):
        P = rng.normal(size=(5, 3))
        C = rng.integers(0, 256, size=(5, 3)).astype(np.uint8)
        R = pin.rpy.rpyToMatrix(*rng.normal(size=3))
        S = rng.normal(size=(3, 2, 3))
        s3 = rng.normal(size=3)
        cols.set_time(k, 0.02 * k)
        cols.row("p", {"Points3D:positions": P, "Points3D:colors": C}, 5)
        cols.row("l", {"LineStrips3D:strips": S, "LineStrips3D:radii": np.full(3, 0.03),
                       "LineStrips3D:colors": C[:3]}, 3)
        cols.row("t", {"Transform3D:translation": P[:1], "Transform3D:mat3x3": R[None]})
        cols.row("u", {"Scalars:scalars": s3, "SeriesLines:names": ["a", "b", "c"]}, 3)
        cols.scalars(paths, s3)
        b.set_time("tick", sequence=k)
        b.set_time("time", duration=0.02 * k)
        b.log("p", rr.Points3D(P, colors=C))
        b.log("l", rr.LineStrips3D(list(S), radii=np.full(3, 0.03), colors=C[:3]))
        b.log("t", rr.Transform3D(translation=P[0], mat3x3=R))
        b.log("u", rr.Scalars(s3), rr.SeriesLines(names=["a", "b", "c"]))
        for p, v in zip(paths, s3, strict=True):
            b.log(p, rr.Scalars(v))
    cols.send()
    for s in (a, b):
        s.flush()
        s.disconnect()
    got, want = read(mine), read(theirs)
    components = {"p": ["Points3D:positions", "Points3D:colors"],
                  "l": ["LineStrips3D:strips", "LineStrips3D:radii", "LineStrips3D:colors"],
                  "t": ["Transform3D:translation", "Transform3D:mat3x3"],
                  "u": ["Scalars:scalars", "SeriesLines:names"],
                  **{p: ["Scalars:scalars"] for p in paths}}
    for entity, names in components.items():
        for name in names:
            mine_v = by_tick(got[f"/{entity}"], name)
            theirs_v = by_tick(want[f"/{entity}"], name)
            assert sorted(mine_v) == list(range(11)), (entity, name)
            assert mine_v == theirs_v, (entity, name)
        assert by_tick(got[f"/{entity}"], "time") == by_tick(want[f"/{entity}"], "time")


def test_a_second_row_at_the_same_tick_replaces_the_first(tmp_path: Path) -> None:
    path = tmp_path / "twice.rrd"
    s = rr.RecordingStream("twice")
    s.save(str(path))
    cols = TickColumns(s, batch_ticks=3)
    for k in range(5):
        cols.set_time(k, 0.1 * k)
        cols.row("v", {"Scalars:scalars": np.array([1.0])})
        cols.row("v", {"Scalars:scalars": np.array([float(k)])})
    cols.send()
    s.flush()
    s.disconnect()
    values = column(read(path)["/v"], "Scalars:scalars")
    assert sorted(v[0] for v in values) == [0.0, 1.0, 2.0, 3.0, 4.0]


# -- sets, ellipsoids, goal region, camera ------------------------------------------------------
def test_polytope_mesh_is_the_convex_hull() -> None:
    """Area and volume (divergence theorem over the outward-wound triangles) equal scipy's
    convex hull of the vertices, on random polytopes."""
    ConvexHull = pytest.importorskip("scipy.spatial").ConvexHull

    rng = np.random.default_rng(11)
    for _ in range(20):
        A = rng.normal(size=(int(rng.integers(5, 14)), 3))
        A = np.vstack([A, np.eye(3), -np.eye(3)])
        b = rng.uniform(0.3, 1.0, size=len(A))
        poly = Polytope(A, b)
        V, T, N = polytope_mesh(poly.A, poly.b, poly.vertices())
        tri = V[T]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        assert np.all(np.einsum("ij,ij->i", cross, N[T[:, 0]]) > -1e-12)  # wound outward
        hull = ConvexHull(poly.vertices())
        assert 0.5 * np.linalg.norm(cross, axis=1).sum() == pytest.approx(hull.area, rel=1e-9)
        volume = np.einsum("ij,ij->i", tri[:, 0], cross).sum() / 6.0
        assert volume == pytest.approx(hull.volume, rel=1e-9)


def test_regions_and_ellipsoids_are_drawn_from_their_own_numbers(tmp_path: Path) -> None:
    """A region-like object (polytope(), C, d) and an Ellipsoid: the logged ellipsoid's axes and
    half sizes give back C Cᵀ (resp. shape²)."""

    class Region:
        def __init__(self, C: np.ndarray, d: np.ndarray) -> None:
            self.C, self.d = C, d

        def polytope(self) -> Polytope:
            return Polytope.from_box(self.d - 2.0, self.d + 2.0)

    rng = np.random.default_rng(5)
    L = rng.normal(size=(3, 3))
    C = L @ L.T + 0.5 * np.eye(3)
    E = Ellipsoid(np.array([0.1, 0.2, 0.3]), C)
    path = tmp_path / "sets.rrd"
    with Recorder(path) as rec:
        rec.set_time(0, 0.0)
        rec.log_safe_set(Region(C, np.array([1.0, 2.0, 3.0])))
        rec.log_safe_set(E, "world/safe_set/ellipsoid")
        rec.log_corridor([Region(C, np.zeros(3))] * 3)
        rec.set_time(1, 0.02)
        rec.log_corridor([Region(C, np.zeros(3))])  # shorter: regions 1 and 2 are cleared
    data = read(path)
    for entity, center in (("/world/safe_set/current/ellipsoid", [1, 2, 3]),
                           ("/world/safe_set/ellipsoid", [0.1, 0.2, 0.3])):
        half = np.array(column(data[entity], "Ellipsoids3D:half_sizes")[0][0])
        xyzw = np.array(column(data[entity], "Ellipsoids3D:quaternions")[0][0], dtype=float)
        R = pin.Quaternion(xyzw).toRotationMatrix()
        np.testing.assert_allclose(R @ np.diag(half**2) @ R.T, C @ C.T, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(column(data[entity], "Ellipsoids3D:centers")[0][0], center,
                                   atol=1e-6)
    assert "/world/safe_set/corridor/2" in data
    assert any("Clear:is_recursive" in b.schema.names for b in data["/world/safe_set/corridor/2"])


def test_goal_region_polygon() -> None:
    A = np.vstack([np.eye(2), -np.eye(2), [[1.0, 1.0]]]) / np.array([[1], [1], [1], [1],
                                                                    [np.sqrt(2)]])
    b = np.array([1.0, 1.0, 0.0, 0.0, 1.5 / np.sqrt(2)])
    V = polygon(A, b)
    assert len(V) == 5
    assert np.all(b[:, None] + 1e-9 >= A @ V.T)
    area = 0.5 * abs(np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]))
    assert area == pytest.approx(1.0 - 0.125)
    with pytest.raises(ValueError, match="empty or unbounded"):
        polygon(np.eye(2), np.ones(2))


def test_camera_at_its_reduced_rate_with_images_as_configured(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    color = rng.integers(0, 256, size=(48, 64, 3)).astype(np.uint8)
    depth = rng.uniform(0.3, 4.0, size=(48, 64))
    depth[0, 0] = np.nan
    mask = rng.integers(0, 3, size=(48, 64)).astype(np.uint8)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    for images in (True, False):
        path = tmp_path / f"cam{images}.rrd"
        config = RecordingConfig(images=images, image_rate_hz=5.0, depth_decimation=4)
        with Recorder(path, config=config) as rec:
            for k in range(100):  # 2 s at 50 Hz
                rec.set_time(k, 0.02 * k)
                rec.log_camera(T, (60.0, 61.0, 32.0, 24.0, 64, 48), color, depth, mask)
                rec.flush()  # let the camera thread write each frame (none is dropped)
        data = read(path)
        assert len(column(data["/world/camera"], "Transform3D:translation")) == 10
        assert column(data["/world/camera"], "Pinhole:resolution")[0] == [[64.0, 48.0]]
        assert ("/world/camera/rgb" in data) == images
        if images:
            d = column(data["/world/camera/depth"], "DepthImage:buffer")[0][0]
            fmt = column(data["/world/camera/depth"], "DepthImage:format")[0][0]
            got = np.frombuffer(bytes(d), np.uint16).reshape(fmt["height"], fmt["width"])
            want = np.nan_to_num(depth[::4, ::4]) * 1000.0
            np.testing.assert_allclose(got, want, atol=0.5 + 1e-9)
            mask_format = column(data["/world/camera/mask"], "SegmentationImage:format")[0][0]
            assert (mask_format["width"], mask_format["height"]) == (16, 12)
            classes = column(data["/world"], "AnnotationContext:context")[0][0]
            assert [c["class_description"]["info"]["label"] for c in classes] == [
                "background", "obstacle", "target"]
            assert all(b.schema.names.count("SegmentationImage:buffer")
                       for b in data["/world/camera/mask"])  # no static chunk there


def test_margin_colours_run_from_red_to_green() -> None:
    c = margin_colors(np.array([-1.0, 0.0, 0.025, 0.05, 1.0, np.nan]))
    assert c[0].tolist() == c[1].tolist() == c[5].tolist() == [230, 0, 40]  # NaN counts as 0
    assert c[3].tolist() == c[4].tolist() == [0, 200, 40]
    assert c[2, 0] > 100 and c[2, 1] > 100  # yellow halfway


def test_reduced_models_place_locked_links_where_the_full_model_has_them(
        tmp_path: Path, robot: MobileArm) -> None:
    """Geometry placed with the reduced model's joint transforms equals the full model's."""
    q_ref = robot.neutral()
    q_ref[robot.index("J3")], q_ref[robot.index("J5")] = -0.7, 0.4
    small = robot.reduced(["J1", "J2"], q_ref)
    q_small = np.array([0.3, -0.2, 0.5, -0.4])
    q_full = q_ref.copy()
    for name, v in zip(small.joint_names, q_small, strict=True):
        q_full[robot.index(name)] = v
    path = tmp_path / "small.rrd"
    with Recorder(path) as rec:
        rec.set_time(0, 0.0)
        rec.log_robot(small, q_small)
    data = read(path)

    def world_poses(arm: MobileArm, q: np.ndarray) -> list[np.ndarray]:
        pin.forwardKinematics(arm.model, arm.data, q)
        from mobile_arm.recording.rerun_log import _collision_shapes

        return [(arm.data.oMi[j] * M).homogeneous for (j, M), _ in _collision_shapes(arm)]

    np.testing.assert_allclose(world_poses(small, q_small), world_poses(robot, q_full),
                               atol=1e-9)
    assert "/world/robot/model/joint2" in data and "/world/robot/model/joint3" not in data


# -- modes, arguments, config -------------------------------------------------------------------
def test_off_recorder_costs_nothing(robot: MobileArm) -> None:
    rec = Recorder()
    assert not rec.enabled and rec.stream is None and not rec.camera_due()
    q = robot.neutral()
    res = SafetyFilter(robot).filter(q, np.zeros(robot.nv), Polytope.from_box(-np.ones(3),
                                                                             np.ones(3)))
    t0 = time.perf_counter()
    for k in range(2000):
        rec.set_time(k, 0.02 * k)
        rec.log_robot(robot, q, res.margins)
        rec.log_filter(robot, q, res, 0.1)
        rec.log_timing({"a": 1.0})
        rec.log_text("x")
        rec.log_camera(np.eye(4), (1, 1, 1, 1, 2, 2))
    assert (time.perf_counter() - t0) / 2000 < 50e-6  # 6 calls: well under a microsecond each
    rec.close()
    rec.close()


def test_arguments_and_live_values() -> None:
    import argparse

    p = argparse.ArgumentParser()
    add_arguments(p)
    assert p.parse_args([]).live is None
    assert p.parse_args(["--live"]).live == "spawn"
    a = p.parse_args(["--record", "x.rrd", "--live", "serve:0"])
    assert (a.record, a.live) == ("x.rrd", "serve:0")
    assert parse_live("spawn") == ("spawn", 9876)
    assert parse_live("serve") == ("serve", 9876)
    assert parse_live("serve:1234") == ("serve", 1234)
    url = "rerun+http://127.0.0.1:9/proxy"
    assert parse_live(url) == ("connect", url)
    for bad in ("serve:x", "serve:70000", "http://x", "", "serve:-1"):
        with pytest.raises(ValueError, match="--live"):
            parse_live(bad)
    with pytest.raises(ValueError, match="--live"):
        Recorder(live="nonsense")


def test_recording_config(tmp_path: Path) -> None:
    for key, value in (("batch_ticks", 0), ("image_rate_hz", 0.0), ("depth_decimation", 0),
                       ("jpeg_quality", 101), ("flush_timeout_s", -1.0),
                       ("serve_memory_mb", 0)):
        with pytest.raises(ConfigError, match=f"recording.{key}"):
            RecordingConfig(**{key: value})
    toml = tmp_path / "c.toml"
    toml.write_text("[recording]\nimage_rate_hz = 2.5\nimages = false\n")
    import argparse

    rec = Recorder.from_args(argparse.Namespace(config=str(toml), record=None, live=None))
    assert rec.config.image_rate_hz == 2.5 and not rec.config.images and not rec.enabled
    toml.write_text("[recording]\njpeg_quality = 0\n")
    assert main(["--config", str(toml), "check", "--steps", "2",
                 "--record", str(tmp_path / "x.rrd")]) == 1


def test_log_levels(tmp_path: Path) -> None:
    path = tmp_path / "levels.rrd"
    with Recorder(path) as rec:
        rec.set_time(0, 0.0)
        rec.log_text("a", "warning")
        rec.log_text("b", "ERROR")
        rec.log_text("c", "LOUD")  # one warning, the entry dropped: never a raise in the run
    assert rec._warned == {"log_text"}
    assert [v[0] for v in column(read(path)["/log"], "TextLog:level")] == ["WARN", "ERROR"]


@dataclass
class Step:
    """What the recorder reads of a filter result (`FilterResult`'s documented fields)."""

    u: np.ndarray
    status: Status
    conflict: str | None
    k: int
    active: tuple = ()

    @property
    def braking(self) -> bool:
        return self.status.braking

    @property
    def margins(self) -> np.ndarray:
        return np.full(self.k, 0.01)


def test_braking_events_start_change_and_release(tmp_path: Path, robot: MobileArm) -> None:
    k = len(robot.edge_names)
    statuses = [Status.FILTERED, Status.BRAKE_OUTSIDE, Status.BRAKE_OUTSIDE,
                Status.BRAKE_INFEASIBLE, Status.NOMINAL, Status.BRAKE_SOLVER]
    conflicts = [None, "J5 outside face 2", "J5 outside face 2", "J6 and J5 conflict", None,
                 "daqp failed"]
    path = tmp_path / "brakes.rrd"
    with Recorder(path) as rec:
        for tick, (s, c) in enumerate(zip(statuses, conflicts, strict=True)):
            rec.set_time(tick, 0.02 * tick)
            rec.log_filter(robot, np.zeros(robot.nv), Step(np.zeros(robot.nv), s, c, k), 0.1)
    log = read(path)["/log"]
    rows = sorted((t, ev[0], st[0] if st else None, c[0] if c else None)
                  for b in log for t, ev, st, c in zip(
                      b.column("tick").to_pylist(), b.column("event").to_pylist(),
                      b.column("status").to_pylist() if "status" in b.schema.names
                      else [None] * b.num_rows,
                      b.column("conflict").to_pylist() if "conflict" in b.schema.names
                      else [None] * b.num_rows, strict=True))
    assert rows == [(1, "brake", "BRAKE_OUTSIDE", "J5 outside face 2"),
                    (3, "brake", "BRAKE_INFEASIBLE", "J6 and J5 conflict"),
                    (3, "release", None, None),
                    (4, "release", None, None),
                    (5, "brake", "BRAKE_SOLVER", "daqp failed")]


# -- live ---------------------------------------------------------------------------------------
def _tick(rec: Recorder, robot: MobileArm, res: FilterResult, k: int) -> float:
    t0 = time.perf_counter()
    rec.set_time(k, 0.02 * k)
    rec.log_robot(robot, robot.neutral(), res.margins)
    rec.log_filter(robot, np.zeros(robot.nv), res, 0.1)
    return time.perf_counter() - t0


@pytest.fixture
def res(robot: MobileArm) -> FilterResult:
    return SafetyFilter(robot).filter(robot.neutral(), np.zeros(robot.nv),
                                      Polytope.from_box(-np.ones(3), np.ones(3)))


def test_live_to_a_viewer_in_another_process(tmp_path: Path, robot: MobileArm, res) -> None:
    """A second process (rerun's gRPC server on loopback) receives the stream; file + live."""
    port, out = free_port(), tmp_path / "received.rrd"
    file = tmp_path / "file.rrd"
    with viewer(["--serve-grpc", "--bind", "127.0.0.1", "--port", str(port), "--save",
                 str(out)]):
        with Recorder(file, live=f"rerun+http://127.0.0.1:{port}/proxy") as rec:
            for k in range(40):
                _tick(rec, robot, res, k)
            rec.log_outcome("ok", "live", {})
        wait_for(out, "/run/summary")
    received, written = read(out), read(file)
    assert len(column(received["/control/u_safe"], "Scalars:scalars")) == 40
    assert (by_tick(received["/world/robot/edge_points"], "Points3D:positions")
            == by_tick(written["/world/robot/edge_points"], "Points3D:positions"))


def wait_for(path: Path, entity: str, seconds: float = 20.0) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and entity not in _safe_read(path):
        time.sleep(0.3)


def _safe_read(path: Path) -> dict:
    try:
        return read(path)
    except (RuntimeError, ValueError):
        return {}


def test_serve_for_a_viewer_that_connects(tmp_path: Path, robot: MobileArm, res) -> None:
    """`--live serve:PORT` hosts on 127.0.0.1; a second process connects and receives it."""
    out = tmp_path / "client.rrd"
    rec = Recorder(live="serve:0")  # any free port, named in live_uri
    address, path = rec.live_uri.rsplit("/", 1)  # Rerun ≥ 0.47 names it /relay, before /proxy
    port = int(address.rsplit(":", 1)[1])
    assert port > 0 and address == f"rerun+http://127.0.0.1:{port}" and path in ("relay", "proxy")
    socket.create_connection(("127.0.0.1", port), timeout=5).close()  # listening on loopback
    with viewer([rec.live_uri, "--bind", "127.0.0.1", "--port", str(free_port()), "--save",
                 str(out)]):
        for k in range(30):
            _tick(rec, robot, res, k)
        rec.log_outcome("ok", "served", {})
        rec.flush()
        wait_for(out, "/control/u_safe")
        rec.close()
    assert len(column(read(out)["/control/u_safe"], "Scalars:scalars")) == 30


# -- sinks that fail ----------------------------------------------------------------------------
def test_a_bad_path_warns_once_and_the_run_goes_on(tmp_path: Path, caplog, robot, res) -> None:
    for bad in (tmp_path / "missing" / "x.rrd", Path("/dev/full"), tmp_path):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="mobile_arm.recording"):
            rec = Recorder(bad)
            for k in range(20):
                _tick(rec, robot, res, k)
            rec.close()
        assert not rec.enabled
        warnings_ = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings_) == 1 and str(bad) in warnings_[0].getMessage(), bad


def test_a_file_that_refuses_writes_does_not_change_the_check(capsys) -> None:
    """/dev/full passes the CLI's up-front path check (it exists and is writable) and refuses
    the first write: one warning, the same check."""
    assert main(["check", "--steps", "20"]) == 0
    plain = capsys.readouterr().out
    assert main(["check", "--steps", "20", "--record", "/dev/full"]) == 0
    recorded = capsys.readouterr()
    assert "cannot write the recording" in recorded.err
    keep = [ln for ln in plain.splitlines() if ln.startswith(("filter:", "smallest", "ok"))]
    assert keep and all(ln in recorded.out for ln in keep)


FULL_DISK = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))
from mobile_arm.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_full_disk_mid_run_warns_and_the_outcome_is_unchanged(tmp_path: Path) -> None:
    """A file system that refuses writes after 60 kB (RLIMIT_FSIZE): the check still runs to
    the end with the same result, and the recorder says the file is incomplete."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    args = ["check", "--steps", "400"]
    plain = subprocess.run([sys.executable, "-c", FULL_DISK, *args], capture_output=True,
                           text=True, timeout=300, env=env)
    full = subprocess.run([sys.executable, "-c", FULL_DISK, *args, "--record",
                           str(tmp_path / "full.rrd")], capture_output=True, text=True,
                          timeout=300, env=env)
    assert plain.returncode == full.returncode == 0, full.stderr[-2000:]
    assert (tmp_path / "full.rrd").stat().st_size <= 60_000
    assert full.stderr.count("recording:") == 1 and "incomplete" in full.stderr
    keep = [ln for ln in plain.stdout.splitlines() if ln.startswith(("filter:", "smallest"))]
    assert keep and all(ln in full.stdout for ln in keep)


def test_a_viewer_that_disappears_does_not_slow_the_loop(tmp_path: Path, caplog, robot,
                                                        res) -> None:
    """Live + file; the viewer process is killed mid-run: ticks stay fast, the file keeps
    everything, close() returns within its flush timeout plus Rerun's own shutdown wait."""
    port = free_port()
    with viewer(["--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)]) as server:
        rec = Recorder(tmp_path / "both.rrd", live=f"rerun+http://127.0.0.1:{port}/proxy",
                       config=RecordingConfig(flush_timeout_s=1.0))
        before = [_tick(rec, robot, res, k) for k in range(100)]
        server.kill()
        server.wait(timeout=20)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()  # it is gone
    after = [_tick(rec, robot, res, k) for k in range(100, 400)]
    t0 = time.perf_counter()
    with caplog.at_level(logging.WARNING, logger="mobile_arm.recording"):
        rec.close()
    assert time.perf_counter() - t0 < 10.0
    assert np.median(after) < max(3 * np.median(before), 2e-3)
    assert max(after) < 0.1
    data = read(tmp_path / "both.rrd")  # the file sink kept everything
    assert len(column(data["/control/u_safe"], "Scalars:scalars")) == 400
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) <= 1


def test_robot_rows_without_margins_and_without_a_tool(tmp_path: Path, robot) -> None:
    path = tmp_path / "plain.rrd"
    s = rr.RecordingStream("plain")
    s.save(str(path))
    log_robot_model(s, robot)
    cols = TickColumns(s)
    cols.set_time(0, 0.0)
    robot_rows(cols, robot, robot.neutral())
    cols.send()
    s.flush()
    s.disconnect()
    data = read(path)
    assert column(data["/world/robot"], "edge_names")[0] == list(robot.edge_names)
    with pytest.raises(ValueError, match="shape"):
        robot_rows(cols, robot, np.zeros(3))


def test_no_viewer_at_the_url_or_a_busy_port_warns_and_records_the_file(
        tmp_path: Path, caplog, robot, res) -> None:
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        for live in (f"rerun+http://127.0.0.1:{free_port()}/proxy",
                     f"serve:{busy.getsockname()[1]}"):
            caplog.clear()
            path = tmp_path / "file.rrd"
            t0 = time.perf_counter()
            with (caplog.at_level(logging.WARNING, logger="mobile_arm.recording"),
                  Recorder(path, live=live) as rec):
                for k in range(10):
                    _tick(rec, robot, res, k)
            assert time.perf_counter() - t0 < 5.0
            assert rec.path == path and rec.live_uri is None
            messages = [r.getMessage() for r in caplog.records]
            assert len(messages) == 1 and "live" in messages[0], messages
            assert len(column(read(path)["/control/u_safe"], "Scalars:scalars")) == 10
    finally:
        busy.close()


def test_the_default_blueprint_goes_with_the_recording(run) -> None:
    path = run[0]
    reader = rr.chunk.RrdReader(str(path))
    (blueprint,) = reader.blueprints()
    views = {}
    for chunk in reader.stream(store=blueprint).to_chunks():
        b = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in b.schema.names:
            kind = b.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
            views[b.column("ViewBlueprint:display_name").to_pylist()[0][0]] = kind
    assert views == {"world": "3D", "camera": "2D", "depth and mask (decimated)": "2D",
                     "margins (m)": "TimeSeries", "timing (ms)": "TimeSeries", "log": "TextLog"}


def test_entries_from_another_thread_land_on_the_current_tick(tmp_path: Path, robot, res) -> None:
    import threading

    path = tmp_path / "threads.rrd"
    with Recorder(path) as rec:
        for k in range(5):
            _tick(rec, robot, res, k)
        worker = threading.Thread(target=lambda: rec.log_text("from the watchdog", "ERROR"))
        worker.start()
        worker.join()
    log = read(path)["/log"]
    assert by_tick(log, "TextLog:text") == {4: ["from the watchdog"]}
    assert by_tick(log, "time")[4].total_seconds() == pytest.approx(0.08)


def test_planning_objects_of_the_other_layers(tmp_path: Path, robot) -> None:
    """IRIS regions (n = 3 and the rod's n = 2), 2-D boxes, a goal region with its samples and an
    empty one, as the planner and goal-region modules make them."""
    from mobile_arm.planning.goal_region import GoalRegion
    from mobile_arm.planning.regions import iris

    box3 = Box.from_yaw([1.0, 0.0, 0.3], [0.2, 0.2, 0.3], 0.3)
    box2 = Box.from_yaw([1.0, 0.0], [0.2, 0.2], 0.3)
    r3 = iris([box3], np.array([[0.0, 0.0, 0.3]]), np.array([-1.0, -1, 0]), np.array([2.0, 2, 1]))
    r2 = iris([box2], np.array([[0.0, 0.0]]), np.array([-1.0, -1]), np.array([2.0, 2]))
    A = np.vstack([np.eye(2), -np.eye(2)])
    goal = GoalRegion(np.zeros(3), 0.0, True, "ok", samples=np.array([[0.5, 0.5], [0.6, 0.4]]),
                      A=A, b=np.array([1.0, 1.0, 0.0, 0.0]))
    empty = GoalRegion(np.zeros(3), 0.0, False, "the target is out of reach")
    path = tmp_path / "planning.rrd"
    with Recorder(path) as rec:
        rec.set_time(0, 0.0)
        rec.log_corridor([r3, r2])
        rec.log_obstacles([box2])
        rec.log_goal_region(goal)
        rec.log_goal_region(empty)
    data = read(path)
    for i, r in enumerate((r3, r2)):
        V = np.array(column(data[f"/world/safe_set/corridor/{i}"], "Mesh3D:vertex_positions")[0])
        n = r.A.shape[1]
        assert np.all(V[:, :n] @ r.A.T <= r.b + 1e-6)  # every mesh vertex is in the region
        assert f"/world/safe_set/corridor/{i}/ellipsoid" in data
    centers = column(data["/world/obstacles"], "Boxes3D:centers")[0]
    np.testing.assert_allclose(centers[0][:2], box2.center, atol=1e-6)
    assert column(data["/world/goal_region/poses"], "Points3D:positions")[0] == [
        [0.5, 0.5, 0.0], [pytest.approx(0.6), pytest.approx(0.4), 0.0]]
    texts = [t[0] for t in column(data["/log"], "TextLog:text")]
    assert texts == ["goal region is empty: the target is out of reach"]


def test_empty_settings_are_off_and_bad_times_are_refused(tmp_path: Path) -> None:
    assert not Recorder("", "").enabled  # an unset config entry
    with Recorder(tmp_path / "t.rrd") as rec:
        rec.set_time(2, 0.04)
        for bad in (float("nan"), float("inf")):
            rec.set_time(1, bad)  # one warning; the time stays where it was
            assert (rec._tick, rec._time) == (2, 0.04)
    assert rec._warned == {"set_time"}


def test_the_summary_is_strict_json(tmp_path: Path) -> None:
    path = tmp_path / "summary.rrd"
    with Recorder(path) as rec:
        rec.log_outcome("timeout", "slow", {"min_clearance_m": float("inf"), "x": np.nan,
                                            "q": np.arange(3.0), "n": np.int64(4),
                                            "where": tmp_path, "nested": {"t": (1.5, None)}})
    text = column(read(path)["/run/summary"], "TextDocument:text")[0][0]
    assert json.loads(text, parse_constant=lambda c: pytest.fail(c)) == {
        "min_clearance_m": None, "x": None, "q": [0.0, 1.0, 2.0], "n": 4,
        "where": str(tmp_path), "nested": {"t": [1.5, None]}, "outcome": "timeout",
        "reason": "slow", "recorded": {"min_margin": {}, "braking_events": []}}


def test_an_entity_whose_components_change_keeps_every_row(tmp_path: Path) -> None:
    path = tmp_path / "change.rrd"
    s = rr.RecordingStream("change")
    s.save(str(path))
    cols = TickColumns(s, batch_ticks=10)
    for k in range(6):
        cols.set_time(k, 0.1 * k)
        values = {"Points3D:positions": np.full((1, 3), float(k))}
        if k >= 3:
            values["Points3D:colors"] = np.array([[1, 2, 3]], np.uint8)
        cols.row("p", values)
    cols.send()
    s.flush()
    s.disconnect()
    got = by_tick(read(path)["/p"], "Points3D:positions")
    assert {k: v[0][0] for k, v in got.items()} == {k: float(k) for k in range(6)}


def test_a_send_that_fails_is_dropped_with_one_warning(tmp_path: Path, caplog, monkeypatch,
                                                       robot, res) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("the encoder is gone")

    monkeypatch.setattr(rr, "send_record_batch", broken)
    with (caplog.at_level(logging.WARNING, logger="mobile_arm.recording"),
          Recorder(tmp_path / "x.rrd", config=RecordingConfig(batch_ticks=5)) as rec):
        for k in range(40):
            _tick(rec, robot, res, k)
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 1 and "the encoder is gone" in messages[0]


def test_no_static_chunk_at_the_per_tick_and_design_paths(run, tmp_path: Path) -> None:
    """A reader that takes the first chunk of a DESIGN path finds its data there (static names,
    geometry and class colours live at other paths)."""
    path = tmp_path / "cam.rrd"
    with Recorder(path) as rec:
        rec.set_time(0, 0.0)
        rec.log_camera(np.eye(4), (60.0, 60.0, 32.0, 24.0, 64, 48),
                       np.zeros((48, 64, 3), np.uint8), np.ones((48, 64)),
                       np.zeros((48, 64), np.uint8))
    design = ("/world/robot/edge_points", "/world/robot/links", "/world/robot/tool",
              "/world/obstacles", "/world/safe_set/current", "/world/camera",
              "/world/camera/rgb", "/world/camera/depth", "/world/camera/mask",
              "/control/u_nominal", "/control/u_safe", "/control/margin/J1", "/log")
    seen = set()
    for p in (run[0], path):
        for chunk in rr.chunk.RrdReader(str(p)).stream().to_chunks():
            if str(chunk.entity_path) in design:
                seen.add(str(chunk.entity_path))
                assert not chunk.is_static, chunk.entity_path
    assert seen == set(design)


def test_camera_frames_are_written_off_the_loop(tmp_path: Path, caplog, monkeypatch) -> None:
    """log_camera copies the frame and returns; a slow writer drops the oldest waiting frames
    (one warning at close), never the loop's time."""
    from mobile_arm.recording import rerun_log

    real = rerun_log.log_camera_images

    def slow(*args, **kwargs):
        time.sleep(0.05)
        real(*args, **kwargs)

    monkeypatch.setattr(rerun_log, "log_camera_images", slow)
    color = np.zeros((480, 640, 3), np.uint8)
    depth = np.ones((480, 640))
    path = tmp_path / "slow.rrd"
    calls = []
    with caplog.at_level(logging.WARNING, logger="mobile_arm.recording"):
        rec = Recorder(path, config=RecordingConfig(image_rate_hz=50.0))
        for k in range(10):
            rec.set_time(k, 0.02 * k)
            t0 = time.perf_counter()
            rec.log_camera(np.eye(4), (600.0, 600.0, 320.0, 240.0, 640, 480), color, depth)
            calls.append(time.perf_counter() - t0)
            color[:] = k  # the caller reuses its buffer: the recorder copied it
        rec.close()
    # waiting for the writes would take ≥ 9 × 50 ms; the first call also starts the thread
    assert np.median(calls[1:]) < 0.01 and sum(calls[1:]) < 0.2
    dropped = rec._camera.dropped
    assert 1 <= dropped <= 8
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 1 and f"{dropped} camera frames" in messages[0]
    data = read(path)
    assert len(column(data["/world/camera"], "Transform3D:translation")) == 10 - dropped
    assert len(column(data["/world/camera/rgb"], "EncodedImage:blob")) == 10 - dropped
