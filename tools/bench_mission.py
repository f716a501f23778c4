"""Mission benchmark: seeded rooms through the daemon's own code, on a virtual clock.

Each room runs `mobile-arm run --sim --clock virtual` (`runtime.launch.launch` with a
`sim.virtual.VirtualWorld`): the daemon's perception, planner, replanner, grasp, filter and
supervisor against in-process kinematic drivers at the firmware's limits. Region rooms are
`planning.scene.random_room(seed, joints)` with the joints cycling through 1, 2, 3, 4 free arm
joints and the full arm; grasp rooms `grasp_room(seed)` (what `run --sim --seed S` runs).

Every run's true trajectory (the world's true state, sampled every filter period) is checked
here again, sample by sample, with coal distances from every body of a whole-robot model
(links, base, camera, gripper) to the true obstacles, apart from the world's own report (the
two must agree). Prints per room and in total, per map: true collisions, the outcome (reached,
grasped, or another with its reason), replans per minute of mission, braked s as % of the
driven time (the ticks the controllers ran), mission time (virtual s), and wall s and process
CPU s per simulated s (a loaded machine stretches wall time); with `--map both` the perceived
map and the true map side by side. Progress on stderr. Targets (issue 16), per map, each OK or
MISSED (a missed one makes the exit code 1): 0 true collisions, ≥ 95 % reached or grasped,
every exit code the outcome's.

    python tools/bench_mission.py --scenes 20 --map both
    python tools/bench_mission.py --scenes 500 --grasp-scenes 200 --map both
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np

from mobile_arm.exit_codes import ExitCode, for_outcome
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import JOINT_CASES, Scene, grasp_room, random_room
from mobile_arm.runtime.config import Settings, load_settings
from mobile_arm.runtime.launch import launch
from mobile_arm.sim.virtual import VirtualWorld

CASES = tuple(JOINT_CASES)  # region rooms cycle through these
GOALS = ("reached", "grasped")
GOAL_PCT = 95.0  # target: reached or grasped, % of the rooms


def rooms(scenes: int, grasp_scenes: int, seed: int) -> list[tuple[str, int, str]]:
    """(kind "region" / "grasp", seed, joints case) of every room, in order."""
    out = [("region", seed + i, CASES[i % len(CASES)]) for i in range(scenes)]
    return out + [("grasp", seed + i, "full") for i in range(grasp_scenes)]


def scene_of(kind: str, seed: int, case: str, settings: Settings) -> Scene:
    if kind == "grasp":
        return grasp_room(seed, settings.core)
    return random_room(seed, case, settings.core)


def expected_exit(outcome: str) -> int:
    """The exit code a run ending with `outcome` must have: a fault's is FAULT (a safe stop),
    a mission outcome's `for_outcome`'s."""
    return int(ExitCode.FAULT) if outcome == "fault" else int(for_outcome(outcome))


def true_clearances(robot: MobileArm, scene: Scene, q: np.ndarray) -> np.ndarray:
    """(n,) the coal clearance (m) of every true sample q (n, nq): every body of the whole
    robot to every true obstacle but the grasp target (which the gripper closes on)."""
    whole = MobileArm(robot.model, replace(robot.config, robot=replace(robot.config.robot,
                                                                       protect="whole_robot")))
    boxes = [b for b in scene.obstacles if b is not scene.target_box]
    if not boxes:
        return np.full(len(q), np.inf)
    return np.array([whole.distances(qi, boxes).min() for qi in q])


def run_room(robot: MobileArm, settings: Settings, kind: str, seed: int, case: str,
             map: str) -> dict[str, Any]:
    """One room on one map: its outcome and the numbers of the tables."""
    scene = scene_of(kind, seed, case, settings)
    t0, c0 = time.perf_counter(), time.process_time()
    result = launch(robot, scene, settings, grasp=kind == "grasp", stream=io.StringIO(),
                    map=map, world=lambda: VirtualWorld.for_run(robot, scene, settings,
                                                                seed=seed, map=map))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    t, q = result.trajectory or (np.zeros(0), np.zeros((0, robot.nq)))
    clear = true_clearances(robot, scene, q)
    s, world = result.summary, result.safety or {}
    collisions = int(np.sum(clear < 0))
    mission_s = float(t[-1]) if len(t) else 0.0
    driven_s = s["ticks"] * settings.core.filter.dt
    outcome = "collision" if collisions else result.outcome
    return {"kind": kind, "seed": seed, "joints": case, "map": map, "outcome": outcome,
            "reason": result.reason, "exit_code": result.exit_code,
            "exit_ok": result.exit_code == expected_exit(outcome),
            "true_collisions": collisions, "world_collisions": world.get("collisions"),
            "true_min_clearance_m": float(clear.min()) if len(clear) else None,
            "true_tool_error_m": world.get("tool_error_m"), "samples": len(clear),
            "replans": s["replans"], "braked_s": s["braked_s"], "mission_s": mission_s,
            "replans_per_min": 60.0 * s["replans"] / mission_s if mission_s else 0.0,
            "braked_pct": 100.0 * s["braked_s"] / driven_s if driven_s else 0.0,
            "wall_s": wall, "wall_per_sim_s": wall / mission_s if mission_s else None,
            "cpu_per_sim_s": cpu / mission_s if mission_s else None}


def row(r: dict[str, Any]) -> str:
    """One room on one map, one line."""
    text = (f"{r['outcome']:<12} coll {r['true_collisions']:>3} clear "
            f"{_cm(r['true_min_clearance_m'])} repl/min {r['replans_per_min']:5.1f} braked "
            f"{r['braked_pct']:4.1f}% mission {r['mission_s']:6.1f} s wall/sim "
            f"{r['wall_per_sim_s'] or 0:5.2f} cpu/sim {r['cpu_per_sim_s'] or 0:5.2f}")
    return text if r["outcome"] in GOALS else f"{text}  ({r['reason'][:90]})"


def _cm(metres: float | None) -> str:
    return "   -  " if metres is None or not np.isfinite(metres) else f"{100 * metres:5.1f}cm"


def totals(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The totals of one map's runs."""
    if not runs:
        return {"rooms": 0}
    outcomes: dict[str, int] = {}
    for r in runs:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    ratio = [r["wall_per_sim_s"] for r in runs if r["wall_per_sim_s"] is not None]
    cpu = [r["cpu_per_sim_s"] for r in runs if r["cpu_per_sim_s"] is not None]
    return {"rooms": len(runs), "true_collisions": sum(r["true_collisions"] for r in runs),
            "rooms_colliding": sum(r["true_collisions"] > 0 for r in runs),
            "goal_pct": 100.0 * sum(r["outcome"] in GOALS for r in runs) / len(runs),
            "outcomes": outcomes, "exit_mismatches": sum(not r["exit_ok"] for r in runs),
            "world_disagrees": sum((r["world_collisions"] or 0) != r["true_collisions"]
                                   for r in runs),
            "replans_per_min_median": float(np.median([r["replans_per_min"] for r in runs])),
            "braked_pct_median": float(np.median([r["braked_pct"] for r in runs])),
            "mission_s_median": float(np.median([r["mission_s"] for r in runs])),
            "wall_per_sim_s_median": float(np.median(ratio)) if ratio else None,
            "cpu_per_sim_s_median": float(np.median(cpu)) if cpu else None}


def total_line(t: dict[str, Any]) -> str:
    if not t["rooms"]:
        return "no rooms"
    return (f"{t['rooms']} rooms: {t['true_collisions']} true collisions "
            f"({t['rooms_colliding']} rooms), {t['goal_pct']:.0f}% reached/grasped, "
            f"outcomes {t['outcomes']}, median {t['replans_per_min_median']:.1f} replans/min, "
            f"braked {t['braked_pct_median']:.1f}%, mission {t['mission_s_median']:.1f} s, "
            f"wall/sim {t['wall_per_sim_s_median'] or 0:.2f} (cpu "
            f"{t['cpu_per_sim_s_median'] or 0:.2f}); exit mismatches "
            f"{t['exit_mismatches']}, world report disagrees on {t['world_disagrees']}")


def targets(t: dict[str, Any]) -> list[tuple[bool, str]]:
    """(met, text) of each target for one map's totals."""
    return [(t["true_collisions"] == 0, f"{t['true_collisions']} true collisions (target 0)"),
            (t["goal_pct"] >= GOAL_PCT,
             f"{t['goal_pct']:.0f}% reached or grasped (target ≥ {GOAL_PCT:.0f}%)"),
            (t["exit_mismatches"] == 0,
             f"{t['exit_mismatches']} exit codes not the outcome's (target 0)")]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=20, help="region rooms (default 20)")
    p.add_argument("--grasp-scenes", type=int, default=None,
                   help="grasp rooms (default: 2/5 of --scenes)")
    p.add_argument("--map", choices=("perceived", "truth", "both"), default="perceived")
    p.add_argument("--seed", type=int, default=0, help="the first room's seed")
    p.add_argument("--config", help="a config file (default: the defaults)")
    p.add_argument("--json", metavar="OUT", help="also write every run and the totals as JSON")
    args = p.parse_args(argv)
    if args.scenes < 0 or (args.grasp_scenes or 0) < 0 or args.seed < 0:
        p.error("--scenes, --grasp-scenes and --seed are counts ≥ 0")
    grasps = round(0.4 * args.scenes) if args.grasp_scenes is None else args.grasp_scenes
    settings = load_settings(args.config)
    robot = MobileArm.load(config=settings.core)
    maps = ("perceived", "truth") if args.map == "both" else (args.map,)
    todo = rooms(args.scenes, grasps, args.seed)
    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in maps}
    for i, (kind, seed, case) in enumerate(todo):
        cells = []
        for m in maps:
            r = run_room(robot, settings, kind, seed, case, m)
            runs[m].append(r)
            cells.append(f"{m}: {row(r)}")
            print(f"[{i + 1}/{len(todo)}] {kind} {seed} ({case}) {m}: {r['outcome']} "
                  f"{r['wall_s']:.1f} s wall", file=sys.stderr, flush=True)
        print(f"{kind:<6} seed {seed:>4} joints {case:<4}  " + "  |  ".join(cells), flush=True)
    summary = {m: totals(runs[m]) for m in maps}
    missed = False
    for m in maps:
        print(f"TOTAL {m}: {total_line(summary[m])}")
        for kind in ("region", "grasp"):
            part = [r for r in runs[m] if r["kind"] == kind]
            if part:
                print(f"  {kind}: {total_line(totals(part))}")
        for ok, text in targets(summary[m]) if todo else []:
            print(f"  {'OK' if ok else 'MISSED'}  {m}: {text}")
            missed |= not ok
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"runs": runs, "totals": summary}, f, indent=1, default=float)
    return int(missed)


if __name__ == "__main__":
    sys.exit(main())
