"""`mobile-arm perceive`: run the perception loop on a source, print detections and timing."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mobile_arm import MobileArm
from mobile_arm.config import Config
from perception.config import PerceptionConfig, load_config
from perception.frame import Frame
from perception.loop import PerceptionLoop, PoseFn, recorded_pose
from perception.recording import PerceptionRecorder
from perception.sources import FileSource, Source
from perception.synthetic import demo_source


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's subcommands to the `mobile-arm` parser."""
    p = sub.add_parser("perceive", help="detect obstacles and the target from an RGB-D source")
    p.add_argument("--source", default="synthetic",
                   help="synthetic, realsense, a recorded .npz of frames or a RealSense .bag")
    p.add_argument("--record", metavar="OUT.rrd", help="save a Rerun recording")
    p.add_argument("--frames", type=int, default=30, help="frames to process (default 30)")
    p.add_argument("--seed", type=int, default=0, help="synthetic scene seed")
    p.add_argument("--q", type=parse_configuration, metavar="X,Y,YAW,J1,...,J6",
                   help="robot configuration the camera pose of a realsense or .bag source is "
                        "computed at: 9 comma-separated numbers, base x, y (m), yaw and J1-J6 "
                        "(rad); write --q=-0.1,... when it starts with a minus sign "
                        "(default: all zero, the neutral configuration)")
    p.set_defaults(run=run)


def parse_configuration(text: str) -> np.ndarray:
    """(9,) q from "x,y,yaw,j1,...,j6"; argparse.ArgumentTypeError on anything else."""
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


def open_source(spec: str, config: PerceptionConfig, seed: int = 0,
                q: np.ndarray | None = None,
                robot_config: Config | None = None) -> tuple[Source, PoseFn]:
    """The source named by `spec` and where its camera poses come from.

    Synthetic and recorded frames carry their own camera pose. A RealSense camera or .bag has
    none: its pose is the robot model's camera frame at configuration `q` (default neutral).
    """
    live = spec == "realsense" or spec.endswith(".bag")
    if q is not None and not live:
        raise ValueError("--q applies to a realsense or .bag source only; synthetic and "
                         "recorded frames carry their own camera pose")
    if live:
        from perception.realsense import RealSenseSource

        pose = robot_pose(q, robot_config)  # before opening the camera: a bad q fails first
        playback = None if spec == "realsense" else Path(spec)
        return RealSenseSource(config.realsense, playback), pose
    if spec == "synthetic":
        return demo_source(seed), recorded_pose
    return FileSource(spec), recorded_pose


def robot_pose(q: np.ndarray | None = None, robot_config: Config | None = None) -> PoseFn:
    """world_T_camera from the robot model at configuration `q` (default: neutral).

    ValueError if `q` has the wrong shape or lies outside the joint limits.
    """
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
    config_path = getattr(args, "config", None)
    config = load_config(config_path)
    source, pose = open_source(args.source, config, args.seed, getattr(args, "q", None),
                               Config.load(config_path))
    loop = PerceptionLoop(source, pose, config)
    recorder = PerceptionRecorder(args.record) if args.record else None
    totals = []
    try:
        for _ in range(args.frames):
            step = loop.step()
            det = step.detection
            timing = det.timing if det is not None else {}
            n = step.frame.number if step.frame is not None else -1
            boxes = det.obstacles if det is not None else []
            target = "none" if step.target is None else _fmt(step.target)
            line = (f"frame {n:4d} {step.status.value:9s} obstacles {len(boxes)} "
                    f"(map {len(step.obstacles)}{', STALE' if step.stale else ''}) "
                    f"target {target} total {timing.get('total', 0.0):6.2f} ms")
            print(line)
            for b in boxes:
                print(f"    box centre {_fmt(b.center)} size {_fmt(2 * b.half_sizes)} "
                      f"yaw {np.degrees(b.yaw):6.1f} deg ± {b.uncertainty * 100:.1f} cm")
            if step.message:
                print(f"    {step.message}")
            if "total" in timing:
                totals.append(timing)
            if recorder is not None and step.frame is not None and step.world_T_camera is not None:
                recorder.log_frame(step.frame, step.world_T_camera)
                recorder.log_result(step.obstacles, step.target, timing, line)
            if step.frame is None and args.source != "realsense":
                break  # a recorded source has ended
    finally:
        loop.close()
        if recorder is not None:
            recorder.close()
    if totals:
        stages = {k: float(np.median([t.get(k, 0.0) for t in totals])) for k in totals[0]}
        print("median ms per stage: " + ", ".join(f"{k} {v:.2f}" for k, v in stages.items()))
    return 0


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"
