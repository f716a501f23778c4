"""`mobile-arm` subcommands of the drivers package: `sim-hw`, `arm …`, `base …`.

Ports and baud rates default to the `[drivers]` config section; `--port` / `--baud` override.
Operator-facing units: joint angles in degrees, joint speed in °/s, base velocity in m/s, rad/s.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from drivers import config as drivers_config
from drivers.contracts import ArmStatus, BaseFeedback, Tool
from drivers.units import rads_to_degs

if TYPE_CHECKING:  # the drivers import pyserial; load them only for the commands that need it
    from drivers.mecanum import MecanumDriver
    from drivers.mirobot import MirobotDriver


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's subcommands to the `mobile-arm` parser."""
    p = sub.add_parser(
        "sim-hw", help="run both firmware simulators on pseudo-terminals",
        description="Start the Mirobot and Mecanum firmware simulators, print their device "
        "paths (labelled 'mirobot:' and 'mecanum:'), serve until Ctrl-C.")
    p.add_argument("--homing-time", type=float, default=0.5, help="simulated homing time (s)")
    p.add_argument("--arm-link", help="also expose the arm under this symlink path")
    p.add_argument("--base-link", help="also expose the base under this symlink path")
    p.set_defaults(run=_sim_hw)

    arm = sub.add_parser("arm", help="talk to the Mirobot (real or simulated)",
                         description="Mirobot commands over a serial port.")
    _port_args(arm, "arm")
    arm_sub = arm.add_subparsers(dest="arm_command", required=True, metavar="ACTION")
    arm_sub.add_parser("status", help="print one status report").set_defaults(run=_arm_status)
    arm_sub.add_parser("home", help="run the homing cycle ($H)").set_defaults(run=_arm_home)
    arm_sub.add_parser("unlock", help="unlock axes without homing (M50)").set_defaults(
        run=_arm_unlock)
    mv = arm_sub.add_parser("move", help="joint move to J1..J6 (degrees)",
                            description="Joint move; angles in degrees, checked against the "
                            "client-side joint limits before anything is sent.")
    mv.add_argument("joints", nargs=6, type=float, metavar="J", help="J1..J6 in degrees")
    mv.add_argument("--relative", action="store_true", help="move by the angles (G91)")
    mv.add_argument("--speed", type=float, help="speed along the joint vector (°/s)")
    mv.add_argument("--no-wait", action="store_true", help="return after the `ok`")
    mv.set_defaults(run=_arm_move)
    tool = arm_sub.add_parser("tool", help="pump / gripper output")
    tool.add_argument("state", choices=[t.value for t in Tool])
    tool.set_defaults(run=_arm_tool)

    base = sub.add_parser("base", help="talk to the Mecanum base (real or simulated)",
                          description="Mecanum base commands over a serial port.")
    _port_args(base, "base")
    base_sub = base.add_subparsers(dest="base_command", required=True, metavar="ACTION")
    drive = base_sub.add_parser("drive", help="drive at a body velocity, then stop",
                                description="Send (vx, vy, ω) at 20 Hz for --duration s, print "
                                "feedback and odometry, then send zero velocity.")
    drive.add_argument("vx", type=float, help="forward velocity (m/s)")
    drive.add_argument("vy", type=float, help="leftward velocity (m/s)")
    drive.add_argument("wz", type=float, help="yaw rate, counter-clockwise (rad/s)")
    drive.add_argument("--duration", type=float, default=1.0, help="seconds (default 1)")
    drive.set_defaults(run=_base_drive)
    base_sub.add_parser("status", help="print one feedback frame").set_defaults(
        run=_base_status)


def _port_args(p: argparse.ArgumentParser, device: str) -> None:
    p.add_argument("--port", help=f"serial device (default: drivers.{device}_port in config)")
    p.add_argument("--baud", type=int, help=f"baud rate (default: drivers.{device}_baud)")


def _sim_hw(args: argparse.Namespace) -> int:
    from drivers.sim.mecanum import MecanumSim
    from drivers.sim.mirobot import MirobotSim
    from drivers.sim.pty import serve_until_killed

    cfg = drivers_config.load(args.config)
    arm = MirobotSim(cfg, homing_time=args.homing_time, link=args.arm_link)
    base = MecanumSim(link=args.base_link)
    return serve_until_killed(arm, base, labels=("mirobot", "mecanum"))


def _arm(args: argparse.Namespace) -> MirobotDriver:
    from drivers.mirobot import MirobotDriver

    cfg = drivers_config.load(args.config)
    return MirobotDriver(args.port, baud=args.baud, config=cfg)


def _print_status(st: ArmStatus) -> None:
    joints = " ".join(f"{v:8.3f}" for v in rads_to_degs(st.joints))
    pose = st.pose
    print(f"state   {st.state.value}")
    print(f"joints  {joints}  (deg, J1..J6)")
    print(f"tool    x={pose[0]:.4f} y={pose[1]:.4f} z={pose[2]:.4f} m  "
          f"rpy={' '.join(f'{math.degrees(a):.2f}' for a in pose[3:])} deg")
    print(f"pump    {st.pump_pwm}  valve {st.valve_pwm}  joint_mode {st.joint_mode}")


def _arm_status(args: argparse.Namespace) -> int:
    with _arm(args) as arm:
        _print_status(arm.status())
    return 0


def _arm_home(args: argparse.Namespace) -> int:
    with _arm(args) as arm:
        arm.home()
        _print_status(arm.status())
    return 0


def _arm_unlock(args: argparse.Namespace) -> int:
    with _arm(args) as arm:
        arm.unlock()
        _print_status(arm.status())
    return 0


def _arm_move(args: argparse.Namespace) -> int:
    with _arm(args) as arm:
        speed = None if args.speed is None else math.radians(args.speed)
        arm.move_joints(np.radians(args.joints), relative=args.relative, speed=speed,
                        wait=not args.no_wait)
        _print_status(arm.status())
    return 0


def _arm_tool(args: argparse.Namespace) -> int:
    with _arm(args) as arm:
        arm.set_tool(Tool(args.state))
    return 0


def _base(args: argparse.Namespace) -> MecanumDriver:
    from drivers.mecanum import MecanumDriver

    cfg = drivers_config.load(args.config)
    return MecanumDriver(args.port, baud=args.baud, config=cfg)


def _print_feedback(fb: BaseFeedback) -> None:
    v = fb.velocity
    print(f"velocity vx={v[0]:+.3f} vy={v[1]:+.3f} m/s  wz={v[2]:+.3f} rad/s  "
          f"stopped={fb.stopped}  battery={fb.battery:.2f} V")
    print(f"imu      accel={np.round(fb.accel, 3).tolist()} m/s²  "
          f"gyro={np.round(fb.gyro, 4).tolist()} rad/s")


def _base_drive(args: argparse.Namespace) -> int:
    with _base(args) as base:
        base.wait_feedback()
        end = time.monotonic() + args.duration
        sent = base.send_velocity(np.array([args.vx, args.vy, args.wz]))
        while time.monotonic() < end:
            time.sleep(0.05)
            base.send_velocity(sent)
        fb = base.wait_feedback()
        base.stop()
        _print_feedback(fb)
        pose = base.odometry()
        print(f"odometry x={pose.x:+.3f} m y={pose.y:+.3f} m yaw={pose.yaw:+.3f} rad")
    return 0


def _base_status(args: argparse.Namespace) -> int:
    with _base(args) as base:
        _print_feedback(base.wait_feedback())
    return 0
