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

from mobile_arm.config import Config
from mobile_arm.geometry.box import Box, same_box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.goal_region import GoalRegion
from mobile_arm.planning.grasp import TIMING_PREFIX, GraspConfig, GraspResult, run_grasp
from mobile_arm.planning.grasp_plan import plan_grasp
from mobile_arm.planning.scene import Scene
from mobile_arm.planning.workspace import Workspace
from mobile_arm.safety.cbf import SafetyFilter
from mobile_arm.sim.kinematic import simulate
from mobile_arm.stats import median_p99

PERCEPTION_SEED = 0  # noise seed of the synthetic camera


def run_grasp_task(
    scene: Scene, *, config: Config | None = None, recorder: Any = None, perceive: bool = True,
    progress: Any = None,
) -> dict[str, Any]:
    """Reach and grasp `scene.goal_target`; the run's JSON plus `trajectory` (see module).
    `progress(tick, q, stage)` is called every tick: during the navigation as by
    `sim.simulate` (the stage: its `PlanStep`), then by `run_grasp` (the grasp phase's name)."""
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
                      dock=dock, progress=progress)
    out.update(_grasp_json(grasp, nav.time_s, safety.dt))
    for stage, ms in grasp.timing_ms.items():
        if ms:
            out["timing_ms"][f"{TIMING_PREFIX}{stage}"] = median_p99(ms)
    out["collisions"] = nav.collisions + grasp.collisions
    out["min_clearance_m"] = min(nav.min_clearance_m, grasp.min_clearance_m)
    if not perceive or tbox is None:
        out["target_note"] = "perception off" if not perceive else "the scene has no target box"
    trajectory = np.vstack([nav.trajectory, grasp.trajectory[1:]])
    return _finish(out, trajectory, robot, target, grasp.target_source, recording)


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
