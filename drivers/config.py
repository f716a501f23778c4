"""`[drivers]` section of the config file: ports, timeouts, streaming and speeds.

Read with :func:`load` (or `Config.section("drivers", DriversConfig)`). The arm's joint ranges
have one home, `[limits] joint_range_deg` (the firmware's soft limits, `mobile_arm.config`):
`DriversConfig.limits` is that section of the same file, the firmware simulator takes those
soft limits, and the driver refuses targets outside the model's ranges (the DH table's ∩ the
soft limits, `mobile_arm.model.dh.joint_ranges`), in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from mobile_arm.config import FIRMWARE_SPEED_DEG_S, LimitsConfig, load_section, require
from mobile_arm.model.dh import joint_ranges

# Firmware max joint speeds $11x from reset.xml (mobile_arm.config), J1..J6, deg/min.
FIRMWARE_SPEED_DEG_MIN = tuple(60.0 * v for v in FIRMWARE_SPEED_DEG_S)


#: Serial speeds the drivers accept (the boards run 115200).
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)


@dataclass(frozen=True)
class DriversConfig:
    """Serial ports, timeouts, streaming and watchdog parameters of the arm and base drivers
    (their joint ranges are [limits] joint_range_deg).

    `limits` is the file's `[limits]` section, not a key of `[drivers]`."""

    arm_port: str = "/dev/ttyUSB0"  # serial device of the Mirobot
    arm_baud: int = 115200  # its baud rate (bit/s)
    base_port: str = "/dev/wheeltec_controller"  # serial device of the Mecanum base
    base_baud: int = 115200  # its baud rate (bit/s)
    reply_timeout: float = 2.0  # wait for `ok` / error of one command line (s)
    homing_timeout: float = 40.0  # wait for the homing `ok` (s)
    banner_timeout: float = 3.0  # wait for the boot banner after opening the arm port (s)
    move_feed_deg_min: float = 2000.0  # default feed of point-to-point joint moves (deg/min)
    max_unacked: int = 3  # lines in flight without an `ok` while streaming
    ack_timeout: float = 0.25  # a streamed line unacknowledged this long is a stall (s)
    status_period: float = 0.1  # status polling period while streaming (s)
    stream_max_feed_deg_min: float = 6000.0  # feed cap of streamed segments (deg/min)
    # Firmware max joint speeds $11x: the simulator's, and the driver's per-joint cap (streamed
    # velocities are scaled to it; point-to-point wait times use it). Set to the board's $11x.
    firmware_joint_speed_deg_min: tuple[float, ...] = FIRMWARE_SPEED_DEG_MIN
    base_watchdog: float = 0.2  # host sends zero velocity after this long without a command (s)
    feedback_timeout: float = 0.3  # no valid base feedback frame this long is a stall (s)
    limits: LimitsConfig = field(default_factory=LimitsConfig)  # the file's [limits]

    def __post_init__(self) -> None:
        speeds = self.firmware_joint_speed_deg_min
        require("drivers", "firmware_joint_speed_deg_min", list(speeds), len(speeds) == 6,
                "6 entries (J1..J6)")
        for name, high in (("reply_timeout", 60.0), ("homing_timeout", 600.0),
                           ("banner_timeout", 60.0), ("ack_timeout", 10.0),
                           ("status_period", 10.0), ("base_watchdog", 10.0),
                           ("feedback_timeout", 10.0)):
            value = getattr(self, name)
            require("drivers", name, value, 0 < value <= high, f"a time in (0, {high:g}] s")
        for name in ("move_feed_deg_min", "stream_max_feed_deg_min"):
            value = getattr(self, name)
            require("drivers", name, value, 0 < value <= 1e5, "a feed in (0, 1e5] deg/min")
        require("drivers", "firmware_joint_speed_deg_min", list(speeds), min(speeds) > 0,
                "positive speeds (deg/min)")
        require("drivers", "max_unacked", self.max_unacked, self.max_unacked >= 1,
                "an integer ≥ 1")
        for name in ("arm_baud", "base_baud"):
            value = getattr(self, name)
            require("drivers", name, value, value in BAUD_RATES,
                    f"a standard baud rate ({', '.join(map(str, BAUD_RATES))})")
        for name in ("arm_port", "base_port"):
            value = getattr(self, name)
            require("drivers", name, value, bool(value.strip()), "a serial device path")
        joint_ranges(self.limits)  # the soft limits overlap the DH table's ranges

    @property
    def joint_min_deg(self) -> tuple[float, ...]:
        """The driver's lower joint limits J1..J6 (deg): the model's (DH ∩ soft limits)."""
        return tuple(math.degrees(lo) for lo, _ in joint_ranges(self.limits))

    @property
    def joint_max_deg(self) -> tuple[float, ...]:
        """The driver's upper joint limits J1..J6 (deg): the model's (DH ∩ soft limits)."""
        return tuple(math.degrees(hi) for _, hi in joint_ranges(self.limits))

    @property
    def firmware_joint_min_deg(self) -> tuple[float, ...]:
        """The firmware's soft limits J1..J6, minimum (deg): the simulator's −$14x."""
        return tuple(lo for lo, _ in self.limits.joint_range_deg)

    @property
    def firmware_joint_max_deg(self) -> tuple[float, ...]:
        """The firmware's soft limits J1..J6, maximum (deg): the simulator's $13x."""
        return tuple(hi for _, hi in self.limits.joint_range_deg)


def load(path: str | Path | None = None) -> DriversConfig:
    """The `[drivers]` section of `path` (None: defaults), with the file's `[limits]`."""
    return load_section("drivers", DriversConfig, path)
