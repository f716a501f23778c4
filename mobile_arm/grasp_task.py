"""The grasp task end to end in simulation: goal region, navigation, camera, grasp.

1. X_goal of the scene's target (`[goal] target`, known a priori as in the paper's Problem 1),
   its convex piece the planner's goal;
2. `sim.simulate` drives the base through the corridor to a staging square behind it, and the
   base covers the last stretch into X_goal straight (arm held, turning to X_goal's yaw when
   the start yaw has none), safety-filtered;
3. the arm turns the camera onto the target; a synthetic RGB-D image of the scene (obstacles
   red, the target green) goes through `perception.Detector`, and the detected point, moved to
   the world by FK, is what the arm grasps (ground truth, labelled so, when nothing is seen);
4. `grasp.run_grasp`: pre-grasp, final approach without the target's box, gripper closed.

The result is the navigation's JSON (DESIGN keys) with the whole run's ticks, time, clearance
and collisions, plus `tool_error_m` (final tool to the true target), `target_source`
("perception" | "ground_truth"), the goal region and the grasp's phases, and `trajectory`
(T, nq) of the whole run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from mobile_arm.box import Box, same_box
from mobile_arm.cbf import SafetyFilter
from mobile_arm.config import Config
from mobile_arm.dh import ARM_JOINTS
from mobile_arm.goal_region import GoalRegion, goal_region
from mobile_arm.grasp import GraspConfig, GraspResult, run_grasp
from mobile_arm.planner import Goal, PlannerConfig, travel_path
from mobile_arm.robot import MobileArm
from mobile_arm.scene import Scene
from mobile_arm.sim import simulate
from mobile_arm.workspace import Workspace

PERCEPTION_SEED = 0  # noise seed of the synthetic camera
STAGING_BACK = (0.35, 0.5)  # m: the navigation's goal lies this far behind the dock pose ...
STAGING_HALF = 0.15  # m: ... as a square of this half side


def run_grasp_task(
    scene: Scene, *, config: Config | None = None, recorder: Any = None, perceive: bool = True,
    progress: Any = None,
) -> dict[str, Any]:
    """Reach and grasp `scene.goal_target`; the run's JSON plus `trajectory` (see module).
    `progress(tick, q, plan)` is called during the navigation, as by `sim.simulate`."""
    config = config or Config()
    if scene.kind != "mobile_arm" or tuple(scene.joints) != ARM_JOINTS:
        raise ValueError(f"the grasp task needs the full mobile arm; scene {scene.name} has "
                         f"kind {scene.kind!r} and joints {list(scene.joints)}")
    if scene.goal_target is None:
        raise ValueError(f"scene {scene.name} has no [goal] target to grasp")
    cfg = config.section("grasp", GraspConfig)
    robot = scene.robot(config)
    target = np.asarray(scene.goal_target, dtype=float)
    tbox = scene.target_box
    others = [b for b in scene.obstacles if tbox is None or not same_box(b, tbox)]
    recording = recorder if recorder is not None and recorder.enabled else None
    if recording is not None:
        recording.set_time(0, 0.0)
        recording.log_target(target)
    region, dock, staging = plan_grasp(robot, scene, target, others, tbox, config, cfg)
    if not region.reachable:
        return _unreachable(scene, robot, region, recording)
    if recording is not None:
        recording.log_goal_region(region, poses=region.samples)
    nav = simulate(scene, config=config, recorder=recorder, goal=staging, progress=progress)
    out = nav.to_json()
    out.update(task="grasp", goal_region=_region_json(region),
               navigation={"outcome": nav.outcome, "reason": nav.reason, "ticks": nav.ticks},
               target=target.tolist())
    if nav.outcome != "reached":
        return _finish(out, nav.trajectory, robot, target, "ground_truth", recording)
    q = nav.q_final
    if recording is not None:  # W(x) at the pose the arm grasps from
        recording.log_workspace(Workspace.load(robot, cfg).points_world(dock))
    look = _camera(robot, scene, tbox, others, config) if perceive and tbox is not None else None
    safety = SafetyFilter(robot, config=config)
    grasp = run_grasp(robot, safety, q, target, others, tbox, recorder=recorder, config=cfg,
                      lower=scene.lower, upper=scene.upper, start_tick=nav.ticks, look=look,
                      dock=dock)
    out.update(_grasp_json(grasp, nav.time_s, safety.dt))
    for stage, ms in grasp.timing_ms.items():
        if ms:
            out["timing_ms"][f"grasp_{stage}"] = {"median": float(np.median(ms)),
                                                  "p99": float(np.percentile(ms, 99))}
    out["collisions"] = nav.collisions + grasp.collisions
    out["min_clearance_m"] = min(nav.min_clearance_m, grasp.min_clearance_m)
    if not perceive or tbox is None:
        out["target_note"] = "perception off" if not perceive else "the scene has no target box"
    trajectory = np.vstack([nav.trajectory, grasp.trajectory[1:]])
    return _finish(out, trajectory, robot, target, grasp.target_source, recording)


def plan_grasp(robot: MobileArm, scene: Scene, target: np.ndarray, others: list[Box],
               tbox: Box | None, config: Config, cfg: GraspConfig,
               ) -> tuple[GoalRegion, np.ndarray, Goal | None]:
    """X_goal, the dock pose in it and the navigation's staging goal. The base yaw at the start
    first, then the three other quarter turns (the dock turns the base), until the planner
    finds a travel path to the staging square; the first reachable region when none does."""
    yaw0 = float(scene.start_q[robot.index("base_yaw")])
    planner = config.section("planner", PlannerConfig)
    first: tuple[GoalRegion, np.ndarray, Goal | None] | None = None
    at_start = None
    for turn in (0.0, math.pi / 2, -math.pi / 2, math.pi):
        region = goal_region(robot, target, others, scene.lower, scene.upper, cfg,
                             yaw=yaw0 + turn, target_box=tbox)
        at_start = at_start or region
        if not region.reachable:
            continue
        dock = _dock_pose(region)
        staging, ok = _staging(robot, region, dock, scene, planner)
        if ok:
            return region, dock, staging
        first = first or (region, dock, staging)
    if first is not None:
        return first
    assert at_start is not None
    return at_start, np.zeros(3), None  # why it is unreachable at the start yaw


def _dock_pose(region: GoalRegion) -> np.ndarray:
    """(3,) the base pose the grasp starts from: the centre of X_goal's convex piece (an
    axis-aligned rectangle), or the sample nearest to it if the centre itself is not in X_goal."""
    b = region.convex_piece()[1]
    centre = np.array([*(b[:2] - b[2:]) / 2.0, region.yaw])
    if region.contains(centre):
        return centre
    nearest = region.nearest(centre)
    assert nearest is not None  # a reachable region has samples
    return nearest


def _staging(robot: MobileArm, region: GoalRegion, dock: np.ndarray, scene: Scene,
             planner: PlannerConfig) -> tuple[Goal, bool]:
    """The navigation's goal: a square of half side STAGING_HALF backed off from the dock pose.

    X_goal hugs the obstacle the target stands on, closer than the corridor planner's
    clearances; the base covers the last stretch into it straight, filtered. The first square
    (straight back from the target, then turned by ±30°, ±60°, farther back) that the planner
    finds a travel path into is taken (True); the first one when none is (False).
    """
    away = dock[:2] - region.target[:2]
    n = float(np.linalg.norm(away))
    heading = math.atan2(away[1], away[0]) if n > 1e-9 else dock[2] + math.pi
    goals = []
    for back in STAGING_BACK:
        for turn in (0.0, 0.5, -0.5, 1.0, -1.0):
            u = np.array([math.cos(heading + turn), math.sin(heading + turn)])
            centre = dock[:2] + back * u
            lo = np.maximum(centre - STAGING_HALF, scene.lower[:2])
            hi = np.minimum(centre + STAGING_HALF, scene.upper[:2])
            if np.all(hi - lo > STAGING_HALF):
                goals.append(Goal.from_box(lo, hi))
    for goal in goals:
        path = travel_path(robot, scene.start_q, goal, scene.obstacles, scene.lower,
                           scene.upper, planner)
        if path.ok:
            return goal, True
    return goals[0], False


def _camera(robot: MobileArm, scene: Scene, target_box: Box, others: list[Box],
            config: Config) -> Callable[[np.ndarray], np.ndarray | None]:
    """The eye-in-hand camera on a synthetic scene: q ↦ the detected target (world) or None."""
    from perception import Detector, Intrinsics, NoiseModel, PerceptionConfig, SceneObject, render
    from perception import Scene as View

    red = [SceneObject(b.to_3d(scene.lower[2], scene.upper[2]), "red") for b in others]
    view = View((*red, SceneObject(target_box, "green")))
    detector = Detector(config.section("perception", PerceptionConfig))
    rng = np.random.default_rng(PERCEPTION_SEED)

    def look(q: np.ndarray) -> np.ndarray | None:
        T = robot.frame_pose("camera", q)
        frame = render(view, T, Intrinsics.d435(), NoiseModel(), rng)
        det = detector.detect(frame, T)
        return None if det.target is None else np.asarray(det.target, dtype=float)

    return look


def _region_json(region: GoalRegion) -> dict[str, Any]:
    A, b = region.convex_piece() if region.reachable else (np.zeros((0, 2)), np.zeros(0))
    return {"reachable": region.reachable, "reason": region.reason, "yaw": region.yaw,
            "samples": len(region.samples), "A": A.tolist(), "b": b.tolist(),
            "counts": region.counts}


def _grasp_json(grasp: GraspResult, t0: float, dt: float) -> dict[str, Any]:
    return {
        "outcome": grasp.outcome, "reason": grasp.reason,
        "ticks_grasp": grasp.ticks, "time_s": t0 + grasp.ticks * dt,
        "grasp": {"outcome": grasp.outcome, "reason": grasp.reason, "ticks": grasp.ticks,
                  "phases": dict(grasp.phases), "gripper_closed": grasp.gripper_closed,
                  "min_clearance_m": grasp.min_clearance_m, "look": grasp.look_reason or "ok",
                  "target_used": None if grasp.target_used is None
                  else np.asarray(grasp.target_used).tolist()},
    }


def _unreachable(scene: Scene, robot: MobileArm, region: GoalRegion, recording: Any):
    out = {"outcome": "unreachable", "reason": region.reason, "ticks": 0, "time_s": 0.0,
           "regions": 0, "min_clearance_m": math.inf, "collisions": 0, "timing_ms": {},
           "scene": scene.to_dict(), "task": "grasp", "goal_region": _region_json(region),
           "target": np.asarray(scene.goal_target).tolist()}
    return _finish(out, scene.start_q[None].copy(), robot, np.asarray(scene.goal_target),
                   "ground_truth", recording)


def _finish(out: dict[str, Any], trajectory: np.ndarray, robot: MobileArm, target: np.ndarray,
            source: str, recording: Any) -> dict[str, Any]:
    q = trajectory[-1]
    out["ticks"] = len(trajectory) - 1
    out["q_final"] = q.tolist()
    out["tool_error_m"] = float(np.linalg.norm(robot.frame_pose("tool", q)[:3, 3] - target))
    out["target_source"] = source
    out["trajectory"] = trajectory
    if recording is not None:
        summary = {k: v for k, v in out.items() if k not in ("trajectory", "scene")}
        recording.log_outcome(out["outcome"], out["reason"], summary)
    return out


__all__ = ["run_grasp_task"]
