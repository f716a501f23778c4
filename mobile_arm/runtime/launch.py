"""One run of the daemon, on the robot or on simulated hardware, and its one-screen summary.

`launch` wires what `mobile-arm run` needs: the drivers (on the configured serial ports, or on
the simulators' pseudo-terminals), the camera (RealSense, recorded frames, or the synthetic
camera of the simulated world), the scene's mission and the recording. On simulated hardware
it also samples the true state throughout and reports the exact (coal) clearance of the true
trajectory, independent of anything the daemon computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, TextIO

from drivers.mecanum import MecanumDriver
from drivers.mirobot import MirobotDriver
from mobile_arm.mecanum import MecanumKinematics
from mobile_arm.robot import MobileArm
from mobile_arm.runtime.camera import CameraSpec
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.daemon import Daemon
from mobile_arm.runtime.mission import scene_mission
from mobile_arm.runtime.states import EventLog
from mobile_arm.runtime.world import SimWorld
from mobile_arm.scene import Scene
from perception.frame import Intrinsics


@dataclass
class RunResult:
    """A finished run: its exit code, the daemon's summary, and on simulated hardware the
    clearance of the true trajectory (`safety`: samples, min_clearance_m, collisions)."""

    exit_code: int
    summary: dict[str, Any]
    safety: dict[str, Any] | None
    log: EventLog

    def screen(self) -> str:
        """The one-screen summary printed at the end of `mobile-arm run`."""
        s = self.summary
        lines = [f"mobile-arm run: {s['state']} ({s['outcome'] or '-'}), exit {self.exit_code}",
                 f"  reason: {s['reason'] or '-'}"]
        if s.get("stop_latency_ms") is not None:
            lines.append(f"  safe stop {s['stop_latency_ms']:.1f} ms after its trigger")
        lines.append(f"  ticks {s['ticks']} ({s['late_ticks']} late), commands {s['commands']}, "
                     f"tick {_ms(s['tick_ms'])}, start jitter {_ms(s['jitter_ms'])}")
        for stage, t in s["wall_ms"].items():
            lines.append(f"    {stage:<10} wall {_ms(t)}  cpu {_ms(s['cpu_ms'][stage])}")
        if self.safety is not None:
            c = self.safety
            lines.append(f"  true trajectory (coal, {c['samples']} samples): min clearance "
                         f"{c['min_clearance_m']:.3f} m, {c['collisions']} in collision")
        return "\n".join(lines)


def _ms(t: dict[str, float]) -> str:
    if math.isnan(t["median"]):
        return "-"
    return f"median {t['median']:.2f} / p99 {t['p99']:.2f} ms"


def launch(robot: MobileArm, scene: Scene, settings: Settings, *, sim: bool, seed: int = 0,
           grasp: bool = True, record: str | None = None, live: str | None = None,
           stream: TextIO | None = None) -> RunResult:
    """Run `scene`'s mission to its end; never raises once the run has started."""
    from mobile_arm.recording import Recorder, RecordingConfig

    cfg = settings.daemon
    mission = scene_mission(robot, scene, settings, grasp=grasp)  # checks the scene first
    recorder = Recorder(record, live, config=settings.core.section("recording", RecordingConfig))
    world = None
    try:
        if sim:
            world = SimWorld(robot, scene.start_q, scene.obstacles, scene.target_box,
                             drivers=settings.drivers, seed=seed)
            ports = (world.arm_port, world.base_port)
            camera = world.camera(settings.perception,
                                  Intrinsics.d435(cfg.sim_camera_width, cfg.sim_camera_height),
                                  seed=seed)
            spec, truth = camera.spec, camera.true_pose
            world.start_truth(settings.core.filter.dt)
        else:
            ports = (settings.drivers.arm_port, settings.drivers.base_port)
            spec, truth = camera_spec(settings), None
        daemon = Daemon(settings, robot, mission, lambda: connect(robot, settings, *ports),
                        spec, truth=truth, recorder=recorder, log=EventLog(stream))
        code = daemon.run()
        safety = world.safety_report() if world is not None else None
        if safety is not None:
            daemon.log.emit("safety", **safety)
        return RunResult(code, daemon.summary(), safety, daemon.log)
    finally:
        recorder.close()
        if world is not None:
            world.close()


def connect(robot: MobileArm, settings: Settings, arm_port: str, base_port: str
            ) -> tuple[MirobotDriver, MecanumDriver]:
    """Open both drivers (the arm first); a failure closes what was opened. The arm's status
    is polled every tick while streaming (`drivers.status_period` capped at half a period):
    the control loop reads the latest status line instead of waiting for a reply."""
    cfg = settings.drivers
    period = settings.core.filter.dt
    arm = MirobotDriver(arm_port, config=replace(cfg, status_period=min(cfg.status_period,
                                                                        period / 2)))
    try:
        kin = MecanumKinematics.from_config(settings.core.mecanum)
        return arm, MecanumDriver(base_port, config=cfg, kinematics=kin)
    except Exception:
        arm.close()
        raise


def camera_spec(settings: Settings) -> CameraSpec:
    """The robot's configured camera: the RealSense, or recorded frames."""
    cfg = settings.daemon
    if cfg.camera == "synthetic":
        raise ValueError("daemon.camera = 'synthetic' needs a simulated world: use run --sim")
    return CameraSpec(cfg.camera, settings.perception, path=cfg.camera_file)
