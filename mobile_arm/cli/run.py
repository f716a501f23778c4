"""`mobile-arm run`: the onboard daemon, on the robot or on simulated hardware.

    mobile-arm run --config robot.toml                 # the robot: serial ports, RealSense
    mobile-arm run --sim [--scene FILE] [--seed S]     # both firmware simulators on ptys, a
                                                       # synthetic camera, the real daemon
    mobile-arm run --sim --record run.rrd              # one Rerun recording of the run
    mobile-arm run --sim --json --trajectory true.csv  # one summary object; the true state
    mobile-arm run --sim --clock virtual [--map truth] # in process on a virtual clock: as
                                                       # fast as the CPU allows, repeatable

JSON lines on stdout (one per event: every state transition, safe stops, the summary), a
one-screen summary on stderr; with --json the event lines go to stderr and stdout is one
summary object. With --sim the run is judged on the simulators' true state (coal against the
true obstacles): a true collision is the outcome `collision`, whatever the daemon believed.
Exit codes (`mobile_arm.exit_codes.ExitCode`): 0 done, 3 not achieved (the planner or the
grasp gave up; safe stop), 4 fault (safe stop) or a true collision, 128 + N after signal N
(SIGTERM: 143). A bad config file fails before anything connects.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from mobile_arm.cli.common import count, write_trajectory
from mobile_arm.recording.live import add_arguments

DESCRIPTION = (
    "The onboard daemon: camera, obstacle map, planner, safety filter and drivers at the "
    "filter's rate. On the robot it uses the configured serial ports and camera; with --sim "
    "both firmware simulators run on pseudo-terminals and a synthetic camera renders the "
    "scene, and the real daemon drives them through pyserial (--clock virtual: the same "
    "daemon in process on a virtual clock, as fast as the CPU allows). JSON lines on stdout, a "
    "summary on stderr (--json: one summary object on stdout, the event lines on stderr). "
    "With --sim the outcome is judged on the simulators' true state: a true collision is "
    "the outcome collision. Exit codes: 0 done, 3 not achieved (safe stop), 4 fault (safe "
    "stop) or a true collision, 128 + N after signal N (SIGTERM: 143). A bad config file "
    "fails before anything connects.")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the onboard daemon (robot, or --sim)",
                       description=DESCRIPTION)
    p.add_argument("--sim", action="store_true",
                   help="simulated hardware: firmware simulators on ptys, synthetic camera")
    p.add_argument("--scene", metavar="FILE",
                   help="scene file (default: [daemon] scene; with --sim a seeded grasp room)")
    p.add_argument("--seed", type=count(0), default=0,
                   help="seed of the built-in --sim scene (an integer ≥ 0)")
    p.add_argument("--no-grasp", action="store_true", help="end in the goal region")
    p.add_argument("--json", action="store_true",
                   help="print one summary object on stdout (the event lines go to stderr)")
    p.add_argument("--clock", choices=("real", "virtual"), default="real",
                   help="with --sim, whose time the daemon runs on (the daemon's code is the "
                   "same either way, hence a clock and not another mode): 'real' (default) "
                   "both firmware simulators on ptys in wall time, the drivers and the "
                   "perception process as on the robot; 'virtual' the daemon in process "
                   "against kinematic drivers at the firmware's limits on a virtual clock: no "
                   "waiting, the same seed gives the same run (background work has modelled "
                   "latencies)")
    p.add_argument("--map", choices=("perceived", "truth"), default="perceived",
                   help="with --sim: what the daemon plans on: 'perceived' (default) its "
                   "camera's map, space not seen free avoided; 'truth' the scene's true "
                   "boxes, all space free, no look-around (the paper's setting); the JSON's "
                   "map says which")
    p.add_argument("--trajectory", metavar="OUT.csv",
                   help="with --sim: write the simulators' true state as CSV (t, base_x, "
                   "base_y, base_yaw, joint1..joint6; one row per sample)")
    add_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mobile_arm.exit_codes import ExitCode
    from mobile_arm.runtime.config import settings_from

    sim_only = [f"--trajectory {args.trajectory}" if args.trajectory else "",
                "--clock virtual" if args.clock != "real" else "",
                "--map truth" if args.map != "perceived" else ""]
    if not args.sim and any(sim_only):  # a wrong command line: exit USAGE, one line
        print(f"mobile-arm run: {next(o for o in sim_only if o)}: the true state, the "
              "virtual clock and the true map exist only in simulation; add --sim",
              file=sys.stderr)
        return int(ExitCode.USAGE)
    settings = settings_from(args.config_file.core)  # cross-checked before anything connects
    record = _option(args, "record", settings.daemon.record)
    _check_config_paths(args, settings, record)
    from mobile_arm.model.robot import MobileArm
    from mobile_arm.runtime.launch import launch

    robot = MobileArm.load(config=settings.core)
    scene = _scene(args, settings)
    world = None
    if args.sim:
        from mobile_arm.sim.virtual import VirtualWorld
        from mobile_arm.sim.world import SimWorld

        kind = VirtualWorld if args.clock == "virtual" else SimWorld

        def world() -> SimWorld | VirtualWorld:
            return kind.for_run(robot, scene, settings, seed=args.seed, map=args.map)
    result = launch(robot, scene, settings, world=world, map=args.map,
                    grasp=settings.daemon.grasp and not args.no_grasp,
                    record=record,
                    live=_option(args, "live", settings.daemon.live),
                    stream=sys.stderr if args.json else None)
    print(result.screen(), file=sys.stderr)
    code = result.exit_code
    if args.json:
        from mobile_arm.jsonout import dumps

        try:
            print(dumps(result.to_json(scene, settings.core.filter.dt)), flush=True)
        except BrokenPipeError:  # the reader quit (`| true`): the summary is lost, say so
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            print("mobile-arm run: the JSON summary could not be written: standard output "
                  "was closed", file=sys.stderr)
            code = int(ExitCode.FAULT)
    if args.trajectory and result.trajectory is not None:  # after the result: nothing lost
        t, q = result.trajectory
        write_trajectory(args.trajectory, robot.joint_names, q, t, quiet=args.json)
    return code


def _check_config_paths(args: argparse.Namespace, settings: Any, record: str | None) -> None:
    """The files the config names ([daemon] scene, record, camera_file, the RealSense
    playback) under the same rule as the command line's: no output is an input or another
    output (`common.check_paths`)."""
    from mobile_arm.cli.common import check_paths

    d = settings.daemon
    playback = settings.perception.realsense.playback
    inputs = [("[daemon] scene", d.scene if not args.scene else ""),
              ("[daemon] camera_file", d.camera_file if d.camera == "file" else ""),
              ("[perception.realsense] playback", playback if d.camera == "realsense" else "")]
    outputs = [("[daemon] record", record if args.record is None else "")]
    check_paths(args, inputs, outputs)


def _option(args: argparse.Namespace, name: str, default: str) -> str | None:
    value = getattr(args, name, None)
    return value if value is not None else (default or None)


def _scene(args: argparse.Namespace, settings: Any) -> Any:
    from mobile_arm.planning.scene import grasp_room, load_scene

    path = args.scene or settings.daemon.scene
    if path:
        return load_scene(path, settings.core.limits)  # the start checked against [limits]
    if args.sim:
        return grasp_room(args.seed, settings.core)
    raise ValueError("no scene: give --scene FILE or [daemon] scene (the goal region or target)")
