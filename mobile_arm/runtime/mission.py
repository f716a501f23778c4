"""A scene file as the daemon's mission: where the base starts, the reach-avoid planner toward
the goal region (given, or computed for the grasp target from the perceived map), then the
grasp of the target.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mobile_arm.box import Box
from mobile_arm.planner import Goal, ReachAvoidPlanner
from mobile_arm.robot import MobileArm
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.daemon import Controller, Mission
from mobile_arm.scene import Scene


def scene_mission(robot: MobileArm, scene: Scene, settings: Settings, *,
                  grasper: Any = None) -> Mission:
    """The mission of `scene` for the full model `robot`: start at the scene's base pose, plan
    into its goal region (or into the goal region of its target, from the perceived map);
    `grasper` (see `Mission`) when the target is to be grasped."""
    if scene.kind != "mobile_arm":
        raise ValueError(f"the daemon drives the mobile arm; scene {scene.name!r} is a "
                         f"{scene.kind!r} scene")
    if scene.goal_region is None and scene.goal_target is None:
        raise ValueError(f"scene {scene.name!r} has no [goal] region or target")
    start = np.asarray(scene.start_q, float)[:3].copy()
    needs_target = scene.goal_region is None or grasper is not None

    def navigator(obstacles: Sequence[Box], target: np.ndarray | None) -> Controller:
        goal = scene_goal(robot, scene, obstacles, target, settings)
        planner = ReachAvoidPlanner(robot, goal, scene.lower, scene.upper, settings.core)
        planner.update_obstacles(tuple(obstacles))
        return planner

    return Mission(start, navigator, grasper, needs_target)


def scene_goal(robot: MobileArm, scene: Scene, obstacles: Sequence[Box],
               target: np.ndarray | None, settings: Settings) -> Goal:
    """The base (x, y) goal: the scene's region, else a convex piece of the target's goal
    region X_goal over the perceived obstacles."""
    if scene.goal_region is not None:
        return Goal.from_box(*scene.goal_region)
    if target is None:
        raise ValueError("the grasp target has not been seen: no goal region to plan into")
    from mobile_arm.config import load_section
    from mobile_arm.goal_region import goal_region
    from mobile_arm.grasp import GraspConfig

    grasp = load_section("grasp", GraspConfig, settings.source)
    region = goal_region(robot, np.asarray(target, float), list(obstacles), scene.lower,
                         scene.upper, grasp)
    if not region.reachable:
        raise ValueError(f"no base pose reaches the target {np.round(target, 3).tolist()}: "
                         f"{region.reason}")
    A, b = region.convex_piece()
    return Goal(A, b)
