"""`mobile-arm perceive`: run the perception loop on a source, print detections and timing.

Standard library only at module level: numpy, OpenCV, Pinocchio and Rerun load when the command
runs.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mobile_arm.cli.common import count
from mobile_arm.text import plural

if TYPE_CHECKING:
    import numpy as np

    from mobile_arm.config import Config
    from perception.config import PerceptionConfig
    from perception.loop import PerceptionLoop, PoseFn, Step
    from perception.sources import Source

SOURCES = ("synthetic, realsense (the camera, or the recording [perception.realsense] playback "
           "names), a recorded .npz of frames, or a RealSense recording: .db3 (what "
           "record-camera writes) or .bag (from older librealsense versions)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's subcommands to the `mobile-arm` parser."""
    from mobile_arm.recording.live import add_arguments

    p = sub.add_parser(
        "perceive", help="detect obstacles and the target from an RGB-D source",
        description="Run the perception loop (segmentation, depth, oriented boxes, obstacle "
        "map) on --source for --frames frames; print each frame's detections, then a summary "
        "line. A RealSense recording plays with real-time off: every recorded frame is "
        "processed, with the same detector and map as on the robot.")
    p.add_argument("--source", default="synthetic", help=SOURCES)
    p.add_argument("--frames", type=count(1), default=None,
                   help="frames to process, ≥ 1 (default: every frame of a recording, else 30)")
    p.add_argument("--seed", type=count(0), default=0, help="synthetic scene seed, ≥ 0")
    p.add_argument("--quiet", action="store_true", help="print only the summary line")
    p.add_argument("--q", type=parse_configuration, metavar="X,Y,YAW,J1,...,J6",
                   help="robot configuration the camera pose of a realsense or recording source is "
                        "computed at: 9 comma-separated numbers, base x, y (m), yaw and J1-J6 "
                        "(rad); write --q=-0.1,... when it starts with a minus sign "
                        "(default: all zero, the neutral configuration)")
    p.add_argument("--json", action="store_true",
                   help="print only one JSON object at the end (the summary goes to stderr): "
                        '{"frames": N, "obstacles": [{"center": [x, y, z], "half_sizes": [..], '
                        '"rotation": [3 rows]}, ...], "target": [x, y, z] or null}, world frame '
                        "(m), the map's fused boxes before inflation")
    add_arguments(p)
    p.set_defaults(run=run)


def parse_configuration(text: str) -> np.ndarray:
    """(9,) q from "x,y,yaw,j1,...,j6"; argparse.ArgumentTypeError on anything else."""
    import numpy as np

    parts = [p.strip() for p in text.split(",")]
    try:
        q = np.array([float(p) for p in parts])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 9 comma-separated numbers x,y,yaw,j1,...,j6, got {text!r}") from None
    if q.shape != (9,):
        raise argparse.ArgumentTypeError(
            f"expected 9 comma-separated numbers x,y,yaw,j1,...,j6, got {len(q)} in {text!r}")
    if not np.all(np.isfinite(q)):
        raise argparse.ArgumentTypeError(f"configuration must be finite, got {text!r}")
    return q


def source_kind(spec: str) -> str:
    """"synthetic" | "realsense" | "npz" | "recording" (.db3, .bag) for a --source value;
    ValueError listing the valid ones otherwise."""
    from perception.config import PLAYBACK_SUFFIXES

    if spec in ("synthetic", "realsense"):
        return spec
    suffix = Path(spec).suffix.lower()
    if suffix == ".npz":
        return "npz"
    if suffix in PLAYBACK_SUFFIXES:
        return "recording"
    raise ValueError(f"unknown --source {spec!r}: expected {SOURCES}")


def open_source(spec: str, config: PerceptionConfig, seed: int = 0,
                q: np.ndarray | None = None,
                robot_config: Config | None = None) -> tuple[Source, PoseFn]:
    """The source named by `spec` and where its camera poses come from.

    Synthetic and recorded .npz frames carry their own camera pose. A RealSense camera or
    recording has none: its pose is the robot model's camera frame (the colour camera, which
    depth is aligned to) at configuration `q` (default neutral).
    """
    from perception.loop import recorded_pose

    kind = source_kind(spec)
    live = kind in ("realsense", "recording")
    if q is not None and not live:
        raise ValueError("--q applies to a realsense or RealSense recording source only; "
                         "synthetic and .npz frames carry their own camera pose")
    if kind in ("npz", "recording") and not Path(spec).exists():
        raise FileNotFoundError(f"--source {spec}: file not found")
    if live:
        from perception.realsense import RealSenseSource, check_recording_path

        if kind == "recording":
            check_recording_path(spec)  # a folder, an empty file, the wrong kind: at once
        pose = robot_pose(q, robot_config)  # before opening the camera: a bad q fails first
        playback = None if kind == "realsense" else Path(spec)
        return RealSenseSource(config.realsense, playback), pose
    if kind == "synthetic":
        from perception.synthetic import demo_source

        return demo_source(seed), recorded_pose
    from perception.sources import FileSource

    return FileSource(spec), recorded_pose


def robot_pose(q: np.ndarray | None = None, robot_config: Config | None = None) -> PoseFn:
    """world_T_camera from the robot model at configuration `q` (default: neutral).

    ValueError if `q` has the wrong shape or lies outside the joint limits.
    """
    from mobile_arm.model.robot import MobileArm
    from perception.frame import Frame

    robot = MobileArm.load(config=robot_config)
    q = robot.neutral() if q is None else robot.check_configuration(q)
    out = [(name, q[i], lo, hi) for i, (name, lo, hi)
           in enumerate(zip(robot.joint_names, robot.lower, robot.upper, strict=True))
           if not lo <= q[i] <= hi]
    if out:
        raise ValueError("configuration outside the joint limits: " + ", ".join(
            f"{n} = {v:.4g} not in [{lo:.4g}, {hi:.4g}]" for n, v, lo, hi in out))
    T = robot.frame_pose("camera", q)

    def pose(frame: Frame) -> np.ndarray:
        return T

    return pose


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from mobile_arm.cli.common import recording
    from mobile_arm.jsonout import dumps
    from perception import recording as perception_log
    from perception.loop import PerceptionLoop

    config = args.config_file.section("perception")
    source, pose = open_source(args.source, config, args.seed, args.q, args.config_file.core)
    loop = PerceptionLoop(source, pose, config)
    frames = args.frames or (None if source_kind(args.source) == "recording" else 30)
    text = sys.stderr if args.json else sys.stdout
    steps: list[Step] = []
    with recording(args, "mobile_arm_perceive", stream=text) as rec:
        try:
            for i in itertools.count() if frames is None else range(frames):
                step = loop.step()
                if step.frame is None and getattr(source, "ended", True):
                    break  # a recording has ended (a camera or synthetic source never does)
                steps.append(step)
                line = _frame_report(step)
                if not (args.quiet or args.json):
                    print(line)
                if rec.enabled and step.frame is not None and step.world_T_camera is not None:
                    rec.set_time(i, float(step.frame.timestamp))
                    perception_log.log_step(rec, step, config, line.split("\n")[0])
            if (failure := getattr(source, "failure", None)) is not None:
                raise failure  # the recording could not be played to its end: bad input
            rec.log_outcome("ok", _summary(steps, _totals(steps)), {"frames": len(steps)})
        except KeyboardInterrupt:  # Ctrl-C / SIGTERM: what was seen so far, then the exit code
            print(_summary(steps, _totals(steps)) + " (interrupted)", file=text, flush=True)
            raise
        finally:
            loop.close()
        totals = _totals(steps)
        if totals and not (args.quiet or args.json):
            stages = {k: float(np.median([t.get(k, 0.0) for t in totals])) for k in totals[0]}
            print("median ms per stage: " + ", ".join(f"{k} {v:.2f}" for k, v in stages.items()))
        print(_summary(steps, totals), file=text)
    if args.json:
        print(dumps(result(steps, loop)))
    return 0


def result(steps: list[Step], loop: PerceptionLoop) -> dict[str, Any]:
    """The --json object: frames with a frame delivered, the map's confirmed fused boxes (world
    frame, m, before inflation) and the target point or None."""
    tracks = [t.box for t in loop.map.tracks if t.hits >= loop.config.map.confirm_hits]
    target = steps[-1].target if steps else None
    return {"frames": sum(s.frame is not None for s in steps),
            "obstacles": [{"center": b.center, "half_sizes": b.half_sizes,
                           "rotation": b.rotation} for b in tracks],
            "target": target}


def _frame_report(step: Step) -> str:
    """The frame's line, and one indented line per box and for a message."""
    import numpy as np

    det = step.detection
    timing = det.timing if det is not None else {}
    n = step.frame.number if step.frame is not None else -1
    boxes = det.obstacles if det is not None else []
    target = "none" if step.target is None else _fmt(step.target)
    lines = [f"frame {n:4d} {step.status.value:9s} obstacles {len(boxes)} "
             f"(map {len(step.obstacles)}{', STALE' if step.stale else ''}) "
             f"target {target} total {timing.get('total', 0.0):6.2f} ms"]
    lines += [f"    box centre {_fmt(b.center)} size {_fmt(2 * b.half_sizes)} "
              f"yaw {np.degrees(b.yaw):6.1f} deg ± {b.uncertainty * 100:.1f} cm" for b in boxes]
    if step.message:
        lines.append(f"    {step.message}")
    return "\n".join(lines)


def _totals(steps: list[Step]) -> list[dict[str, float]]:
    """The stage timings (ms) of every frame that was detected."""
    return [s.detection.timing for s in steps
            if s.detection is not None and "total" in s.detection.timing]


def _summary(steps: list[Step], totals: list[dict[str, float]]) -> str:
    """One line: frames by status, the final map, the target, the median total time."""
    import numpy as np

    counts: dict[str, int] = {}
    for s in steps:
        counts[s.status.value] = counts.get(s.status.value, 0) + 1
    last = steps[-1] if steps else None
    target = "none" if last is None or last.target is None else _fmt(last.target)
    median = f"{np.median([t['total'] for t in totals]):.2f} ms" if totals else "n/a"
    return (f"perceive: {plural(len(steps), 'frame')} ("
            + ", ".join(f"{c} {name}" for name, c in counts.items())
            + f"); final map {plural(len(last.obstacles) if last else 0, 'obstacle')}"
            + f"{' (STALE)' if last is not None and last.stale else ''}, target {target}; "
            f"median total {median}")


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"
