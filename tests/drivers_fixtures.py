"""Shared fixtures and helpers of the drivers tests (imported by tests/test_drivers_*.py)."""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial

from drivers.config import DriversConfig
from drivers.mecanum import MecanumDriver
from drivers.mirobot import MirobotDriver
from drivers.sim.mecanum import MecanumSim
from drivers.sim.mirobot import MirobotSim

PERIOD = 0.02  # control period of the tests (50 Hz)
# The status-line regex of the mirobot-py / wlkata-mirobot-python clients, used as they use it.
STATUS_RE = re.compile(
    r"<([^,]*),Angle\(ABCDXYZ\):([-\.\d,]*),Cartesian coordinate\(XYZ RxRyRz\):([-.\d,]*),"
    r"Pump PWM:(\d+),Valve PWM:(\d+),Motion_MODE:(\d)>"
)
FAST = DriversConfig(reply_timeout=1.0, banner_timeout=1.0, homing_timeout=5.0)


@pytest.fixture
def arm_sim(tmp_path: Path) -> Iterator[MirobotSim]:
    with MirobotSim(homing_time=0.2, link=tmp_path / "mirobot") as sim:
        yield sim


@pytest.fixture
def base_sim(tmp_path: Path) -> Iterator[MecanumSim]:
    with MecanumSim(link=tmp_path / "mecanum") as sim:
        yield sim


@pytest.fixture
def arm(arm_sim: MirobotSim) -> Iterator[MirobotDriver]:
    with MirobotDriver(arm_sim.path, config=FAST) as drv:
        yield drv


@pytest.fixture
def homed_arm(arm: MirobotDriver) -> MirobotDriver:
    arm.home()
    return arm


@pytest.fixture
def base(base_sim: MecanumSim) -> Iterator[MecanumDriver]:
    with MecanumDriver(base_sim.path, config=FAST) as drv:
        yield drv


@pytest.fixture
def raw_arm(arm_sim: MirobotSim) -> Iterator[serial.Serial]:
    """A plain pyserial port on the arm simulator, banner already read."""
    port = serial.Serial(arm_sim.path, 115200, timeout=1.0)
    assert b"Using reset pos!" in read_until(port, b"Using reset pos!\r\n")
    yield port
    port.close()


def read_until(port: serial.Serial, marker: bytes, timeout: float = 2.0) -> bytes:
    """Read until `marker` has arrived (or timeout); return everything read."""
    data = b""
    deadline = time.monotonic() + timeout
    while marker not in data and time.monotonic() < deadline:
        data += port.read(port.in_waiting or 1)
    return data


def ask(port: serial.Serial, command: str, marker: bytes = b"\r\n") -> str:
    """Send one command line, return the reply text up to `marker`."""
    port.write(command.encode())
    return read_until(port, marker).decode()


def wait_for(cond: Callable[[], bool], timeout: float = 3.0, step: float = 0.005) -> bool:
    """Poll `cond` until true or timeout; return its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return cond()


class Ticker:
    """Absolute-deadline 50 Hz loop clock (no drift from sleep overshoot)."""

    def __init__(self, period: float = PERIOD) -> None:
        self.period = period
        self.t0 = time.monotonic()
        self.k = 0

    def wait(self) -> float:
        self.k += 1
        time.sleep(max(0.0, self.t0 + self.k * self.period - time.monotonic()))
        return time.monotonic()
