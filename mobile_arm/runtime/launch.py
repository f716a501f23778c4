"""One run of the daemon, on the robot or on simulated hardware, and its one-screen summary.

`launch` wires what `mobile-arm run` needs: the drivers (on the configured serial ports, or a
`World`'s), the camera (RealSense, recorded frames, or the world's camera), the scene's
mission and the recording, and the time the daemon runs on (the wall's, or the world's
virtual clock: `runtime.timebase`). With `map` "truth" (a world only) the daemon plans on the
true boxes, all space observed free, and does not look around (reproducing the paper).
A simulated world (`mobile_arm.sim.world.SimWorld`, `sim.virtual.VirtualWorld`) also samples
the true state throughout and reports the exact (coal) clearance of the true trajectory,
independent of anything the daemon computed; the runtime never imports it. The run is judged on
that world: a true collision is the outcome `collision` (exit `ExitCode.FAULT`), whatever the
daemon believed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, Protocol, TextIO

import numpy as np

from drivers.mecanum import MecanumDriver
from drivers.mirobot import MirobotDriver
from mobile_arm.exit_codes import ExitCode
from mobile_arm.model.mecanum import MecanumKinematics
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import Scene
from mobile_arm.runtime.camera import CameraSpec
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.daemon import Daemon
from mobile_arm.runtime.locked import mission_robot
from mobile_arm.runtime.mission import scene_mission
from mobile_arm.runtime.states import EventLog
from mobile_arm.runtime.timebase import Timebase, WallTime


class World(Protocol):
    """Hardware behind the daemon other than the robot's own: the drivers to connect, a
    camera, the time it runs on, and a report on the true trajectory when the run ends."""

    def connect(self, robot: MobileArm, settings: Settings) -> tuple[Any, Any]:
        """(arm, base) drivers, connected (`drivers.contracts`)."""
        ...

    @property
    def timebase(self) -> Timebase: ...

    @property
    def camera_spec(self) -> CameraSpec: ...

    def camera_pose(self) -> np.ndarray | None:
        """(4, 4) the true world_T_camera of the next frame; None when it has none."""
        ...

    def safety_report(self) -> dict[str, Any]:
        """The true trajectory judged by coal: {samples, min_clearance_m, collisions (samples
        below 0), tool_error_m (the true tool point to the true target at the end, or None)}."""
        ...

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """The sampled true state: times (n,) s from the first sample, and q (n, nq)."""
        ...

    def close(self) -> None: ...


@dataclass
class RunResult:
    """A finished run: its exit code, the daemon's summary, and on simulated hardware the
    clearance of the true trajectory (`safety`: samples, min_clearance_m, collisions,
    tool_error_m) and that trajectory (`trajectory`: times (n,) s, q (n, nq)). `outcome` and
    `reason` are the daemon's, or `collision` when the true trajectory collided."""

    exit_code: int
    summary: dict[str, Any]
    safety: dict[str, Any] | None
    log: EventLog
    trajectory: tuple[np.ndarray, np.ndarray] | None = None
    map: str = "perceived"  # what the daemon planned on: its camera's map, or "truth"

    @property
    def outcome(self) -> str:
        return self._verdict()[0]

    @property
    def reason(self) -> str:
        return self._verdict()[1]

    def _verdict(self) -> tuple[str, str]:
        """(outcome, reason): a true collision overrides whatever the daemon concluded."""
        s, c = self.summary, self.safety
        if c is not None and c["collisions"] > 0:
            return "collision", (
                f"the true trajectory collides: {c['collisions']} of {c['samples']} samples, "
                f"min clearance {c['min_clearance_m']:.4f} m (coal on the simulators' state); "
                f"the daemon ended {s['outcome'] or s['state']}: {s['reason'] or '-'}")
        return s["outcome"] or s["state"], s["reason"]

    def to_json(self, scene: Scene, period: float) -> dict[str, Any]:
        """One summary object like `sim --json`'s: outcome, reason, exit code, ticks, time_s,
        the full scene, map, the true clearance and collisions, replans, braked_s, timing_ms
        ({stage: {median, p99}}, wall), true_tool_error_m; None where there is no value."""
        s, c = self.summary, self.safety or {}
        return {"outcome": self.outcome, "reason": self.reason, "exit_code": self.exit_code,
                "state": s["state"], "ticks": s["ticks"], "time_s": round(s["ticks"] * period, 4),
                "scene": scene.to_dict(), "map": self.map,
                "true_min_clearance_m": c.get("min_clearance_m"),
                "true_collisions": c.get("collisions"), "true_samples": c.get("samples"),
                "true_tool_error_m": c.get("tool_error_m"),
                "replans": s.get("replans"), "braked_s": s.get("braked_s"),
                "timing_ms": s["wall_ms"]}

    def screen(self) -> str:
        """The one-screen summary printed at the end of `mobile-arm run`."""
        s = self.summary
        lines = [f"mobile-arm run: {s['state']} ({self.outcome or '-'}), exit {self.exit_code}",
                 f"  reason: {self.reason or '-'}"]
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
            if c.get("tool_error_m") is not None:
                lines.append(f"  true tool to the true target: {1e3 * c['tool_error_m']:.1f} mm")
        return "\n".join(lines)


def _ms(t: dict[str, float | None]) -> str:
    if t["median"] is None:
        return "-"
    return f"median {t['median']:.2f} / p99 {t['p99']:.2f} ms"


def launch(robot: MobileArm, scene: Scene, settings: Settings, *,
           world: Callable[[], World] | None = None, grasp: bool = True,
           record: str | None = None, live: str | None = None,
           stream: TextIO | None = None, map: str = "perceived") -> RunResult:
    """Run `scene`'s mission to its end, on the robot or in the `world` the factory builds
    (whose camera gives the `map` named: "perceived" or "truth"); never raises once the run
    has started."""
    from mobile_arm.recording import Recorder, RecordingConfig

    if map != "perceived" and world is None:
        raise ValueError(f"map {map!r} needs a simulated world: the robot plans on its camera")
    robot = mission_robot(robot, scene)  # the scene's locked joints held by the filter
    mission = scene_mission(robot, scene, settings, grasp=grasp)  # checks the scene first
    if map == "truth":  # every space observed free: nothing to look at
        mission = replace(mission, workspace=None, looker=None)
    recorder = Recorder(record, live, config=settings.core.section("recording", RecordingConfig))
    built: World | None = None
    try:
        if world is not None:
            built = world()
            spec, truth, timebase = built.camera_spec, built.camera_pose, built.timebase
            if timebase.virtual:  # no deadline to keep: a CPU-bound loop must not starve others
                settings = replace(settings, daemon=replace(settings.daemon, realtime_priority=0))
            drivers: Callable[[], tuple[Any, Any]] = partial(built.connect, robot, settings)
        else:
            ports = (settings.drivers.arm_port, settings.drivers.base_port)
            spec, truth, timebase = camera_spec(settings), None, WallTime()
            drivers = partial(connect, robot, settings, *ports)
        daemon = Daemon(settings, robot, mission, drivers, spec, truth=truth,
                        recorder=recorder, log=EventLog(stream, clock=timebase.now),
                        timebase=timebase)
        code = daemon.run()
        if built is None:
            return RunResult(code, daemon.summary(), None, daemon.log)
        result = RunResult(code, daemon.summary(), built.safety_report(), daemon.log,
                           built.trajectory(), map)
        if result.outcome == "collision":
            result.exit_code = int(ExitCode.FAULT)
        daemon.log.emit("safety", "ERROR" if result.outcome == "collision" else "INFO",
                        outcome=result.outcome, exit_code=result.exit_code, **result.safety)
        return result
    finally:
        recorder.close()
        if (line := recorder.report()) is not None:  # written (its ticks) / incomplete / not
            print(line, file=sys.stderr, flush=True)
        if built is not None:
            built.close()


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
    if cfg.camera == "realsense" and settings.perception.realsense.playback:
        from perception.realsense import check_playback

        check_playback(settings.perception.realsense)  # before anything connects: exit 1
    return CameraSpec(cfg.camera, settings.perception, path=cfg.camera_file)
