"""`mobile-arm sim maze|arm` and `mobile-arm demo`: kinematic reach-avoid runs.

`sim maze` drives the paper's rod through its maze, `sim arm` the mobile arm (1, 2, 3, 4 free arm
joints or the full 9-DOF model) through a seeded random box room, `--scene FILE` runs a scene
file instead; `demo` is a full 9-DOF run in a built-in room (or, `--task grasp`, the grasp task).
Each prints a one-screen summary (or `--json`) and exits by the scheme of
`mobile_arm.exit_codes` (0 reached or grasped, 3 another outcome, 4 a collision).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from mobile_arm.cli.common import UsageError, check_paths, count, number, write_trajectory
from mobile_arm.exit_codes import for_outcome
from mobile_arm.jsonout import dumps
from mobile_arm.recording.live import add_arguments
from mobile_arm.text import plural

DEMO_SEED = 1  # the built-in demo room: random_room(DEMO_SEED)
DEMO_RECORDING = "demo.rrd"  # demo writes its run here unless --record says otherwise
WORLD_KINDS = {"maze": "rod", "arm": "mobile_arm"}  # the scene kind each `sim` world runs


def register(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="kinematic reach-avoid simulation (rod maze, mobile arm)",
                         description="Kinematic reach-avoid runs (q ← q + u dt) with the IRIS "
                         "corridor planner and the CBF safety filter; clearance to every obstacle "
                         "is checked by coal every tick. Exit 0 when the goal is reached, 3 for "
                         "another outcome, 4 for a collision (README: Exit codes).")
    which = sim.add_subparsers(dest="world", required=True, metavar="WORLD")
    maze = which.add_parser("maze", help="the paper's rigid rod in its maze")
    maze.add_argument("--length", type=_rod_length, default=None,
                      help="rod length in m (default 1.4)")
    arm = which.add_parser("arm", help="the mobile arm in a seeded random box room")
    arm.add_argument("--joints", choices=("1", "2", "3", "4", "full"), default=None,
                     help="free arm joints: J1 | J1,J2 | J1-J3 | J1,J2,J3,J5 | full (default)")
    arm.add_argument("--seed", type=count(0), default=0, help="random room seed (default 0)")
    for p in (maze, arm):
        p.add_argument("--scene", metavar="FILE", help="run this scene file (TOML) instead")
        _common(p)
        p.set_defaults(run=run_sim)
    demo = sub.add_parser("demo", help="the full reach-avoid-grasp task in a simulated room",
                          description="The full mobile arm (base x, y, yaw and six arm joints) "
                          "computes the goal region of a target cube in a built-in box room, "
                          "drives into it through a corridor of convex regions, safety-filtered "
                          "every tick, finds the target with the synthetic camera and grasps it "
                          "(--task reach stops in the goal region). The run is recorded to "
                          f"{DEMO_RECORDING} unless --record names another file or --no-record "
                          "is given.")
    demo.add_argument("--task", choices=("reach", "grasp"), default="grasp",
                      help="grasp: reach the target's goal region, then pick the target up "
                      "(default); reach: drive the base into a goal region and stop")
    demo.add_argument("--no-record", action="store_true",
                      help=f"do not write {DEMO_RECORDING}")
    _common(demo)
    demo.set_defaults(run=run_demo)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--trajectory", metavar="OUT.csv", help="write the joint trajectory as CSV")
    add_arguments(p)


def _rod_length(text: str) -> float:
    """`--length`: a rod length in (0, MAX_ROD_LENGTH] m, as a scene file allows."""
    from mobile_arm.planning.scene import MAX_ROD_LENGTH

    return float(number(0.0, MAX_ROD_LENGTH, "m")(text))


def run_sim(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from mobile_arm.planning.scene import JOINT_CASES, load_scene, maze_scene, random_room

    config = args.config_file.core
    if args.scene:
        scene = load_scene(args.scene, config.limits)
        wanted = WORLD_KINDS[args.world]
        if scene.kind != wanted:
            other = next(w for w, k in WORLD_KINDS.items() if k == scene.kind)
            raise ValueError(f"{args.scene} is a {scene.kind} scene ([robot] kind = "
                             f"{scene.kind!r}); sim {args.world} runs {wanted} scenes: run it "
                             f"with sim {other} --scene {args.scene}")
        if args.world == "maze" and args.length is not None:
            scene = replace(scene, length=args.length)
        if args.world == "arm" and args.joints is not None:
            scene = replace(scene, joints=JOINT_CASES[args.joints])
    elif args.world == "maze":
        scene = maze_scene(1.4 if args.length is None else args.length)
    else:
        scene = random_room(args.seed, args.joints or "full", config)
    title = f"sim {args.world} ({scene.name})"
    if scene.goal_region is None and scene.goal_target is not None:
        return _grasp(args, scene, title, progress=not args.json)
    return _reach(args, scene, title, progress=not args.json)  # --json: for scripts


def run_demo(args: argparse.Namespace) -> int:
    from mobile_arm.planning.scene import grasp_room, random_room

    config = args.config_file.core
    if args.no_record and args.record:
        raise UsageError(f"--no-record and --record {args.record}: give one of them")
    if args.record is None and not args.no_record:  # checked as an explicit one would be
        check_paths(args, outputs=[("the default --record", DEMO_RECORDING)])
        args.record = DEMO_RECORDING
    if args.task == "grasp":
        return _grasp(args, grasp_room(DEMO_SEED, config), "demo", progress=True)
    return _reach(args, random_room(DEMO_SEED, "full", config), "demo --task reach",
                  progress=True)


def _reach(args: argparse.Namespace, scene: Any, title: str, progress: bool) -> int:
    from mobile_arm.sim.kinematic import simulate

    with _running(args, scene, progress) as (rec, show):
        result = simulate(scene, config=args.config_file.core, recorder=rec, progress=show)
    if args.json:
        print(dumps(result.to_json()), flush=True)
    else:
        _summary(title, scene, result.to_json(), args)
    if args.trajectory:  # after the result: a trajectory that cannot be written loses nothing
        write_trajectory(args.trajectory, result.joint_names, result.trajectory,
                         args.config_file.core.filter.dt, quiet=args.json)
    return for_outcome(result.outcome, result.collisions)


def _grasp(args: argparse.Namespace, scene: Any, title: str, progress: bool) -> int:
    try:
        from mobile_arm.sim.grasp_task import run_grasp_task
    except ImportError as e:
        raise RuntimeError(f"{title}: the grasp task is not available ({e})") from None

    with _running(args, scene, progress) as (rec, show):
        out = run_grasp_task(scene, config=args.config_file.core, recorder=rec, progress=show)
    trajectory = out.get("trajectory")
    shown = {k: v for k, v in out.items() if k != "trajectory"}
    if args.json:
        print(dumps(shown), flush=True)
    else:
        _summary(title, scene, shown, args)
    if args.trajectory and trajectory is not None:
        write_trajectory(args.trajectory, scene.full_names(), trajectory,
                         args.config_file.core.filter.dt, quiet=args.json)
    return for_outcome(out.get("outcome"), out.get("collisions") or 0)


@contextmanager
def _running(args: argparse.Namespace, scene: Any, progress: bool
             ) -> Iterator[tuple[Any, _Progress]]:
    """The run's recorder and its progress callback (`_Progress`; silent unless `progress`);
    an interruption is the recorder's line and, with --json, the summary object of an
    interrupted run (`common.interruption`) on stdout."""
    from mobile_arm.cli.common import interruption, recording

    show, rec = _Progress(scene, shown=progress), None
    try:
        with recording(args, stream=sys.stderr if args.json else None,
                       ticks=lambda: show.tick) as rec:
            yield rec, show
            show.done()
    except KeyboardInterrupt as e:
        show.done()
        if args.json:  # the tick the recorder's line says
            tick = max(show.tick, -1 if rec is None else rec.tick, 0)
            print(dumps(interruption(e, tick)), flush=True)
        raise


class _Progress:
    """A status line on stderr while the run goes (unless not `shown`): rewritten in place on a
    terminal (every 0.5 s simulated), one line every 2 s simulated otherwise (logs). Called
    with the tick, the full q and the stage: the planner's step (its region) or the grasp's
    phase name; `tick` is the last one (-1 before the first)."""

    def __init__(self, scene: Any, shown: bool = True) -> None:
        self.scene, self.width, self.shown, self.tick = scene, 0, shown, -1
        self.tty = sys.stderr.isatty()

    def __call__(self, tick: int, q: Any, stage: Any) -> None:
        self.tick = tick
        if not self.shown or tick % (25 if self.tty else 100):
            return
        where = f"grasp: {stage}" if isinstance(stage, str) else f"region {stage.region_index}"
        line = f"tick {tick:5d}  base ({q[0]:+.2f}, {q[1]:+.2f}) m  {where}"
        if self.tty:
            self.width = max(self.width, len(line))
            line = "\r" + line.ljust(self.width)
        sys.stderr.write(line if self.tty else line + "\n")
        sys.stderr.flush()

    def done(self) -> None:
        if self.width:
            sys.stderr.write("\r" + " " * self.width + "\r")
            sys.stderr.flush()
            self.width = 0


def _summary(title: str, scene: Any, out: dict[str, Any], args: argparse.Namespace) -> None:
    """A one-screen readable result."""
    robot = (f"rod, l = {scene.length:g} m" if scene.kind == "rod"
             else f"mobile arm, free joints {','.join(scene.joints)}")
    print(f"{title}: {robot}, {plural(len(scene.obstacles), 'obstacle')}")
    print(f"outcome: {out.get('outcome')} — {out.get('reason')}")
    keys = (("ticks", "ticks"), ("time_s", "simulated time (s)"), ("regions", "regions"),
            ("replans", "replans"), ("min_clearance_m", "min clearance (m, coal, every tick)"),
            ("collisions", "collision ticks"), ("tool_error_m", "tool to the true target (m)"),
            ("target_source", "target from"))
    for key, label in keys:
        if key in out and out[key] is not None:
            v = out[key]
            print(f"  {label:<38} {v:.4f}" if isinstance(v, float) else f"  {label:<38} {v}")
    timing = out.get("timing_ms") or {}
    if timing:
        print(f"  {'timing (ms)':<26} {'median':>9} {'p99':>9}")
        for stage, s in timing.items():
            name = "iris (per region)" if stage == "iris" else f"{stage} (per tick)"
            print(f"  {name:<26} {s['median']:>9.3f} {s['p99']:>9.3f}")

