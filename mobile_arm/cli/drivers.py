"""`mobile-arm` subcommands of the drivers package: `sim-hw`, `arm …`, `base …`.

Ports and baud rates default to the `[drivers]` config section; `--port` / `--baud` override.
Operator-facing units: joint angles in degrees, joint speed in °/s, base velocity in m/s, rad/s.
Every arm command that can move the arm runs inside `_arm_session`: any interruption (Ctrl-C,
SIGTERM, an exception) sends feed hold and the stop sequence and says so; a base command that
commanded motion sends zero velocity on exit. Read-only commands (`arm status`, `base status`)
never write a command byte: the drivers identify the device by listening first. Standard
library only at module level (the drivers and numpy load per command).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from mobile_arm.cli.common import number

if TYPE_CHECKING:
    from drivers.config import DriversConfig
    from drivers.contracts import ArmStatus, BaseFeedback
    from drivers.mecanum import MecanumDriver
    from drivers.mirobot import MirobotDriver

TOOL_STATES = ("off", "suction", "blow", "gripper_open", "gripper_closed")  # drivers.Tool values
DRIVE_PERIOD = 0.05  # s between base commands while driving (20 Hz)
SETTLE_TIMEOUT = 2.0  # s to wait for the base to stand still after the stop
PRINT_PERIOD = 1.0  # s between progress lines
STILL = 1e-3  # m/s, rad/s: a measured (or commanded) speed below this is standing still
MOVE_CHECK_AFTER = 0.3  # s of driving after which no measured motion is a failure (20 Hz, ramp)
MOTORS_DISABLED = "DISABLED by the controller (enable switch off or fault)"
UNLOCK_HINT = "run `mobile-arm arm home` (or `mobile-arm arm unlock` to move without homing)"
D = TypeVar("D", bound="_Closable")  # a driver (`_session`)
# Command-line plausibility bounds (a larger value is a typo: exit 2); the drivers then check
# the configured joint ranges and cap speeds to the firmware's and the wheels' limits.
MAX_JOINT_DEG = 720.0  # |angle| of a joint move, absolute or relative (J6 spans ±360°)
MAX_JOINT_SPEED = 3600.0  # °/s along the joint vector
MAX_BASE_SPEED = 10.0  # |vx|, |vy| (m/s)
MAX_BASE_RATE = 20.0  # |wz| (rad/s)
MAX_SECONDS = 3600.0  # --duration, --homing-time (s)


class _Closable(Protocol):
    def close(self) -> None: ...


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's subcommands to the `mobile-arm` parser."""
    p = sub.add_parser(
        "sim-hw", help="run both firmware simulators on pseudo-terminals",
        description="Start the Mirobot and Mecanum firmware simulators, print their device "
        "paths (labelled 'mirobot:' and 'mecanum:'), serve until Ctrl-C. A --arm-link or "
        "--base-link path must not exist: the simulator never replaces a file, device or "
        "link it did not create, and removes only its own link on exit.")
    p.add_argument("--homing-time", type=number(0.0, MAX_SECONDS, "s"),
                   default=0.5, help="simulated homing time (s)")
    p.add_argument("--arm-link", help="also expose the arm under this new symlink path")
    p.add_argument("--base-link", help="also expose the base under this new symlink path")
    p.set_defaults(run=_sim_hw)

    arm = sub.add_parser("arm", help="talk to the Mirobot (real or simulated)",
                         description="Mirobot commands over a serial port. Any interruption "
                         "(Ctrl-C, SIGTERM, an error) stops the arm: feed hold, then soft "
                         "reset.")
    _port_args(arm, "arm")
    arm_sub = arm.add_subparsers(dest="arm_command", required=True, metavar="ACTION")
    for name, run, text in (
        ("status", _arm_status, "print one status report"),
        ("home", _arm_home, "run the homing cycle ($H), with progress"),
        ("unlock", _arm_unlock, "unlock the axes without homing (M50)"),
        ("stop", _arm_stop, "stop now: feed hold, then soft reset (queued moves discarded)"),
    ):
        arm_sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".",
                           ).set_defaults(run=run)
    mv = arm_sub.add_parser("move", help="joint move to J1..J6 (degrees)",
                            description="Joint move; angles in degrees, checked against the "
                            "client-side joint limits before anything is sent. Prints progress "
                            "about once a second while it waits.")
    mv.add_argument("joints", nargs="+", metavar="J", help="J1..J6 in degrees (6)",
                    action=_Joints)
    mv.add_argument("--relative", action="store_true", help="move by the angles (G91)")
    mv.add_argument("--speed", type=number(0.0, MAX_JOINT_SPEED, "°/s"), metavar="DEG_S",
                    help="speed along the joint vector (°/s); capped by the firmware's "
                    "per-joint max speeds (default: drivers.move_feed_deg_min)")
    mv.add_argument("--no-wait", action="store_true", help="return after the `ok`")
    mv.set_defaults(run=_arm_move)
    tool = arm_sub.add_parser("tool", help="set the pump / gripper output",
                              description="Set PWM output 1 (pump or gripper).")
    tool.add_argument("state", choices=TOOL_STATES, help="output state")
    tool.set_defaults(run=_arm_tool)

    base = sub.add_parser("base", help="talk to the Mecanum base (real or simulated)",
                          description="Mecanum base commands over a serial port. The base is "
                          "sent zero velocity on any exit, Ctrl-C and SIGTERM included.")
    _port_args(base, "base")
    base_sub = base.add_subparsers(dest="base_command", required=True, metavar="ACTION")
    drive = base_sub.add_parser("drive", help="drive at a body velocity, then stop",
                                description="Send (vx, vy, ω) at 20 Hz for --duration s, stop, "
                                "then print the feedback once the base stands still, and the "
                                "odometry. Velocities beyond the wheel-speed limit are scaled "
                                "down (with a notice).")
    speed = number(-MAX_BASE_SPEED, MAX_BASE_SPEED, "m/s", low_open=False)
    drive.add_argument("vx", type=speed, help="forward velocity (m/s)")
    drive.add_argument("vy", type=speed, help="leftward velocity (m/s)")
    drive.add_argument("wz", type=number(-MAX_BASE_RATE, MAX_BASE_RATE, "rad/s", low_open=False),
                       help="yaw rate, counter-clockwise (rad/s)")
    drive.add_argument("--duration", type=number(0.0, MAX_SECONDS, "s"), default=1.0,
                       help="seconds, > 0")
    drive.set_defaults(run=_base_drive)
    base_sub.add_parser("status", help="print one feedback frame",
                        description="Print one feedback frame.").set_defaults(run=_base_status)
    for device, actions in (("arm", arm_sub), ("base", base_sub)):
        for action in actions.choices.values():  # `arm status --port P` as `arm --port P status`
            _port_args(action, device, default=argparse.SUPPRESS)


def _port_args(p: argparse.ArgumentParser, device: str, default: Any = None) -> None:
    """--port and --baud on `p`; an action's (default SUPPRESS) keeps its command's value."""
    p.add_argument("--port", default=default,
                   help=f"serial device (default: drivers.{device}_port in config)")
    p.add_argument("--baud", type=_baud, default=default,
                   help=f"baud rate (default: drivers.{device}_baud)")


def _baud(text: str) -> int:
    """An argparse `type`: one of the standard baud rates the drivers accept
    (`drivers.config.BAUD_RATES`, as ``[drivers] arm_baud`` / ``base_baud``)."""
    from drivers.config import BAUD_RATES

    value = int(text) if text.strip().isdigit() else None
    if value not in BAUD_RATES:
        raise argparse.ArgumentTypeError(
            f"expected a standard baud rate ({', '.join(map(str, BAUD_RATES))}), got {text}")
    return value


class _Joints(argparse.Action):
    """`arm move`'s J1..J6: six angles (degrees) within ±MAX_JOINT_DEG, stored as floats; a
    usage error (exit 2) names the count, or the joint, the range and the text given."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        if len(values) != 6:
            raise argparse.ArgumentError(self, f"expected 6 joint angles J1..J6 in degrees, got "
                                         f"{len(values)}: {' '.join(values)}")
        angle = number(-MAX_JOINT_DEG, MAX_JOINT_DEG, "degrees", low_open=False)
        joints = []
        for i, text in enumerate(values):
            try:
                joints.append(angle(text))
            except argparse.ArgumentTypeError as e:
                raise argparse.ArgumentError(None, f"argument J{i + 1}: {e}") from None
        setattr(namespace, self.dest, joints)


def _drivers_config(args: argparse.Namespace) -> DriversConfig:
    return args.config_file.section("drivers")


def _say(args: argparse.Namespace, text: str) -> None:
    """One line on stderr, prefixed like the command line's errors (dropped if the terminal is
    gone: the robot is stopped whether or not the operator can read it)."""
    with contextlib.suppress(OSError):
        print(f"mobile-arm {args.command}: {text}", file=sys.stderr, flush=True)


@contextlib.contextmanager
def _session(args: argparse.Namespace, driver: D, stop: Callable[[], bool | None],
             said: Callable[[str, bool], str], passes: tuple[type[BaseException], ...] = ()
             ) -> Iterator[D]:
    """`driver`, closed on every exit; on an exception or signal inside (other than `passes`),
    `stop()` (whether the stop was written; None: nothing was commanded, nothing to stop or
    say) and the line `said(cause, sent)`, with the interrupting signals deferred meanwhile (a
    second Ctrl-C fires after the line, not instead of it)."""
    from mobile_arm.cli.common import signals_deferred

    try:
        yield driver
    except passes:
        raise
    except BaseException as e:
        cause = _cause(e)
        with signals_deferred():
            sent = stop()
            if sent is not None:
                _say(args, said(cause, sent))
        raise
    finally:
        driver.close()


# -- simulators -----------------------------------------------------------------------------------

def _sim_hw(args: argparse.Namespace) -> int:
    from drivers.sim.mecanum import MecanumSim
    from drivers.sim.mirobot import MirobotSim
    from drivers.sim.pty import serve_until_killed

    arm = MirobotSim(_drivers_config(args), homing_time=args.homing_time, link=args.arm_link)
    try:
        base = MecanumSim(link=args.base_link)
    except BaseException:
        arm.stop()
        raise
    return serve_until_killed(arm, base, labels=("mirobot", "mecanum"))


# -- arm ------------------------------------------------------------------------------------------

def _arm_session(args: argparse.Namespace, *, read_only: bool = False
                 ) -> contextlib.AbstractContextManager[MirobotDriver]:
    """The open arm driver; on any exception or signal inside, stop the arm and say so
    (`read_only`: only closed, since the command moves nothing: a closed output or Ctrl-C
    during `arm status` must not hold or reset an arm that someone else set moving)."""
    from drivers.errors import JointLimitError
    from drivers.mirobot import MirobotDriver

    arm = MirobotDriver(args.port, baud=args.baud, config=_drivers_config(args))
    if read_only:
        return contextlib.closing(arm)

    def said(cause: str, sent: bool) -> str:
        if sent:
            return (f"arm stopped after {cause} (feed hold, then soft reset); if the axes are "
                    f"locked, {UNLOCK_HINT}")
        return (f"the stop could NOT be sent after {cause} (port {arm.port} lost): the arm may "
                "still be moving; use its emergency stop or power switch")

    return _session(args, arm, lambda: _stop_arm(arm), said,
                    passes=(JointLimitError, Refused))  # refused before anything was sent


class Refused(RuntimeError):
    """An arm command refused by the command line before anything was sent."""


def _cause(e: BaseException) -> str:
    """What interrupted a command, as the operator knows it."""
    from mobile_arm.cli.common import Terminated

    if isinstance(e, Terminated):
        return e.name
    if isinstance(e, KeyboardInterrupt):
        return "Ctrl-C"
    return "the output closed (broken pipe)" if isinstance(e, BrokenPipeError) else "an error"


def _stop_arm(arm: MirobotDriver) -> bool:
    """Feed hold, then the driver's stop sequence, with the interrupting signals deferred
    meanwhile; whether the stop bytes were written."""
    from drivers.errors import DriverError
    from mobile_arm.cli.common import signals_deferred

    with signals_deferred():
        with contextlib.suppress(DriverError):
            arm.hold()
        stops = arm.stats["stops"]
        arm.stop()
        return arm.stats["stops"] > stops


def _print_status(st: ArmStatus) -> None:
    from drivers import gcode
    from drivers.contracts import ArmState

    joints = " ".join(f"{math.degrees(v):8.3f}" for v in st.joints)
    pose = st.pose
    hint = f"  (axes locked: {UNLOCK_HINT})" if st.state is ArmState.ALARM else ""
    mode = {True: "joint", False: "cartesian", None: "not reported"}[st.joint_mode]
    print(f"state   {st.state.value}{hint}")
    print(f"joints  {joints}  (deg, J1..J6)")
    print(f"tool    x={pose[0]:.4f} y={pose[1]:.4f} z={pose[2]:.4f} m  "
          f"rpy={' '.join(f'{math.degrees(a):.2f}' for a in pose[3:])} deg")
    print(f"output  pump {gcode.pump_output(st.pump_pwm)}, valve "
          f"{gcode.valve_output(st.valve_pwm)}, mode {mode}")


class _Progress:
    """A progress line on stderr (`_say`: stdout keeps the result) at most every PRINT_PERIOD
    s while a command runs; called with an arm status, or `line` with the command's own text."""

    def __init__(self, args: argparse.Namespace, what: str) -> None:
        self.args, self.what = args, what
        self.t0 = self.last = time.monotonic()

    def __call__(self, st: ArmStatus) -> None:
        joints = " ".join(f"{math.degrees(v):7.2f}" for v in st.joints)
        self.line(f"{st.state.value:<5}  J1..J6 {joints} deg")

    def line(self, text: str) -> None:
        """`what: T s  text`, if a line is due."""
        now = time.monotonic()
        if now - self.last < PRINT_PERIOD:
            return
        self.last = now
        _say(self.args, f"{self.what}: {now - self.t0:5.1f} s  {text}")


def _require_still(status: ArmStatus) -> None:
    """`Refused` unless the arm is Idle or Alarm: the firmware would run a command only after
    the motion (a `$`/M-code past the reply timeout: a fault), and a relative move from where
    the motion ends, not from where the limits were checked."""
    from drivers.contracts import ArmState

    if status.state not in (ArmState.IDLE, ArmState.ALARM):
        raise Refused(f"the arm is not idle (state {status.state.value}), nothing sent: wait "
                      "for its motion to end, or run `mobile-arm arm stop`")


def _arm_status(args: argparse.Namespace) -> int:
    with _arm_session(args, read_only=True) as arm:
        _print_status(arm.status())
    return 0


def _arm_home(args: argparse.Namespace) -> int:
    with _arm_session(args) as arm:
        _require_still(arm.status())
        t0 = time.monotonic()
        print(f"homing (up to {arm.cfg.homing_timeout:g} s) ...", flush=True)
        arm.home(progress=_Progress(args, "homing"))
        print(f"homed in {time.monotonic() - t0:.1f} s")
        _print_status(arm.status())
    return 0


def _arm_unlock(args: argparse.Namespace) -> int:
    with _arm_session(args) as arm:
        _require_still(arm.status())
        arm.unlock()
        print("axes unlocked (not homed: positions are as the firmware last knew them)")
        _print_status(arm.status())
    return 0


def _arm_stop(args: argparse.Namespace) -> int:
    from drivers.errors import DriverDisconnected, PortInUse

    try:
        with _arm_session(args) as arm:
            if not _stop_arm(arm):
                raise DriverDisconnected(f"the stop bytes could not be written to {arm.port}")
            print("arm stopped (feed hold, then soft reset; queued moves discarded)")
            _print_status(arm.status())
    except PortInUse as e:
        raise PortInUse(f"{e}; to stop the arm now, interrupt that program (its Ctrl-C stops "
                        "the arm) or use the arm's emergency stop") from None
    return 0


def _capped_speed(args: argparse.Namespace, arm: MirobotDriver, delta_deg: Any,
                  speed: float) -> float:
    """`speed` (°/s along the joint vector), capped to what the firmware's per-joint max
    speeds allow for this move (with a notice)."""
    import numpy as np

    length = float(np.linalg.norm(delta_deg))
    if length == 0:
        return speed
    share = np.abs(delta_deg) / length  # each joint's speed per unit speed along the vector
    limits = np.where(share > 0, arm.vmax_deg_s / np.maximum(share, 1e-12), np.inf)
    cap = float(limits.min())
    if speed > cap:
        j = int(np.argmin(limits))
        _say(args, f"notice: --speed {speed:g} °/s is above what the firmware allows for this "
             f"move (J{j + 1} max {arm.vmax_deg_s[j]:g} °/s): capped to {cap:.1f} °/s")
        return cap
    return speed


def _arm_move(args: argparse.Namespace) -> int:
    import numpy as np

    from drivers.contracts import ArmState

    joints, speed = args.joints, args.speed  # checked by the parser (`_Joints`, `number`)
    with _arm_session(args) as arm:
        target = np.array(joints)
        status = arm.status()
        start = np.degrees(status.joints)
        if args.relative:
            target = start + target
        arm.check_limits(np.radians(target))  # the operator's own mistake first
        if status.state is ArmState.ALARM:
            raise Refused(f"the axes are locked (Alarm), nothing sent: {UNLOCK_HINT}")
        _require_still(status)
        if speed is not None:
            speed = _capped_speed(args, arm, target - start, speed)
        arm.move_joints(np.radians(joints), relative=args.relative,
                        speed=None if speed is None else math.radians(speed),
                        wait=not args.no_wait, progress=_Progress(args, "moving"))
        if args.no_wait:
            print("move sent (not waiting for it to finish)")
        _print_status(arm.status())
    return 0


def _arm_tool(args: argparse.Namespace) -> int:
    from drivers import gcode
    from drivers.contracts import ArmState, Tool

    with _arm_session(args) as arm:
        tool = Tool(args.state)
        status = arm.status()
        if status.state is ArmState.ALARM:
            raise Refused(f"the axes are locked (Alarm), nothing sent: {UNLOCK_HINT}")
        _require_still(status)
        arm.set_tool(tool)
        st = arm.status()
        print(f"tool {tool.value.replace('_', ' ')} ({gcode.TOOL_COMMANDS[tool]} sent): pump "
              f"output now {gcode.pump_output(st.pump_pwm)}")
    return 0


# -- base -----------------------------------------------------------------------------------------

def _base_session(args: argparse.Namespace) -> contextlib.AbstractContextManager[MecanumDriver]:
    """The open base driver; zero velocity on every exit once it has commanded (close), said
    when interrupted. Before its first command it has written nothing (`base status`)."""
    from drivers.mecanum import MecanumDriver

    base = MecanumDriver(args.port, baud=args.baud, config=_drivers_config(args))

    def stop() -> bool | None:
        before, commanded = base.last_stop, base.commanded
        base.close()
        return base.last_stop != before if commanded else None

    def said(cause: str, sent: bool) -> str:
        if sent:
            return f"base stopped after {cause} (zero velocity sent)"
        return (f"zero velocity could NOT be sent after {cause} (port {base.port} lost): the "
                "controller's watchdog stops the base within ~1 s; use its emergency stop if "
                "it does not")

    return _session(args, base, stop, said)


def _print_feedback(fb: BaseFeedback) -> None:
    v = fb.velocity
    moving = "moving" if any(abs(x) > STILL for x in v) else "standing still"
    motors = MOTORS_DISABLED if fb.stopped else "enabled"
    print(f"base     {moving}, motors {motors}, battery {fb.battery:.2f} V")
    print(f"velocity vx={v[0]:+.3f} vy={v[1]:+.3f} m/s  wz={v[2]:+.3f} rad/s")
    print(f"imu      accel ({', '.join(f'{a:+.3f}' for a in fb.accel)}) m/s²  "
          f"gyro ({', '.join(f'{g:+.4f}' for g in fb.gyro)}) rad/s")


def _base_drive(args: argparse.Namespace) -> int:
    import numpy as np

    velocity, duration = np.array([args.vx, args.vy, args.wz]), args.duration
    with _base_session(args) as base:
        limited = base.kinematics.saturate(velocity)
        if limited is not velocity:
            _say(args, f"notice: ({', '.join(f'{x:g}' for x in velocity)}) exceeds the "
                 f"wheel-speed limit {base.kinematics.max_wheel_speed:g} m/s; driving at "
                 f"({', '.join(f'{x:.3f}' for x in limited)})")
        disabled = base.wait_feedback().stopped
        peak = 0.0 if disabled else _drive(args, base, limited, duration)
    if disabled:
        raise RuntimeError(f"the base's motors are {MOTORS_DISABLED}: nothing sent")
    if duration >= MOVE_CHECK_AFTER and np.max(np.abs(limited)) >= STILL and peak < STILL:
        raise RuntimeError("the base did not move: no motion measured while driving; motors "
                           "disabled, the controller's ~12 s power-on dead time, or blocked "
                           "wheels?")
    return 0


def _drive(args: argparse.Namespace, base: MecanumDriver, velocity: Any,
           duration: float) -> float:
    """Send `velocity` at 20 Hz for `duration` s, stop, print the feedback once the base stands
    still and the odometry; the largest measured speed component while driving."""
    import numpy as np

    peak = 0.0
    end = time.monotonic() + duration
    progress = _Progress(args, "driving")
    while time.monotonic() < end:
        base.send_velocity(velocity)
        v = base.feedback().velocity
        peak = max(peak, float(np.max(np.abs(v))))
        progress.line(f"of {duration:g} s; measured vx={v[0]:+.3f} vy={v[1]:+.3f} m/s  "
                      f"wz={v[2]:+.3f} rad/s")
        time.sleep(min(DRIVE_PERIOD, max(0.0, end - time.monotonic())))
    last = base.feedback().velocity
    base.stop()
    print(f"drove    {duration:g} s; last measured before the stop: vx={last[0]:+.3f} "
          f"vy={last[1]:+.3f} m/s  wz={last[2]:+.3f} rad/s")
    print("after the stop:")
    _print_feedback(_wait_still(args, base))
    pose = base.odometry()
    print(f"odometry x={pose.x:+.3f} m y={pose.y:+.3f} m yaw={pose.yaw:+.3f} rad")
    return peak


def _wait_still(args: argparse.Namespace, base: MecanumDriver) -> BaseFeedback:
    """The first feedback after the stop that shows the base standing still (or the last one
    within SETTLE_TIMEOUT, with a notice)."""
    deadline = time.monotonic() + SETTLE_TIMEOUT
    fb = base.wait_feedback()
    while any(abs(x) > STILL for x in fb.velocity) and time.monotonic() < deadline:
        base.stop()
        fb = base.wait_feedback()
    if any(abs(x) > STILL for x in fb.velocity):
        _say(args, f"notice: the base still reports motion {SETTLE_TIMEOUT:g} s after the stop")
    return fb


def _base_status(args: argparse.Namespace) -> int:
    with _base_session(args) as base:
        _print_feedback(base.wait_feedback())
    return 0
