"""`mobile-arm perceive`: run the perception loop on a source, print detections and timing."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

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
    p.set_defaults(run=run)


def open_source(spec: str, config: PerceptionConfig, seed: int = 0) -> tuple[Source, PoseFn]:
    """The source named by `spec` and where its camera poses come from."""
    if spec == "synthetic":
        return demo_source(seed), recorded_pose
    if spec == "realsense" or spec.endswith(".bag"):
        from perception.realsense import RealSenseSource

        playback = None if spec == "realsense" else Path(spec)
        return RealSenseSource(config.realsense, playback), _robot_pose()
    return FileSource(spec), recorded_pose


def _robot_pose() -> PoseFn:
    """world_T_camera from the robot model at its neutral configuration."""
    from mobile_arm import MobileArm  # type: ignore[attr-defined]

    robot = MobileArm.load()
    T = robot.frame_pose("camera", robot.neutral())

    def pose(frame: Frame) -> np.ndarray:
        return T

    return pose


def run(args: argparse.Namespace) -> int:
    config = load_config(getattr(args, "config", None))
    source, pose = open_source(args.source, config, args.seed)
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
