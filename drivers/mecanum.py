"""WHEELTEC-style Mecanum base driver over pyserial (PROTOCOLS.md part B). Implements `BaseDriver`.

`send_velocity` scales the body velocity down to the shared wheel-speed limit
(`mobile_arm.mecanum.MecanumKinematics.saturate`, the same rows the SafetyFilter uses), encodes
the 11-byte frame (int16 saturation warns) and writes it. A reader thread decodes 24-byte
feedback frames with resynchronisation (`drivers.frames.FrameScanner`, corrupt bytes counted,
never fatal) and integrates wheel odometry. A watchdog thread sends zero velocity whenever the
control loop has been quiet for `base_watchdog` s (the firmware's own watchdog is ~1 s), and
turns missing feedback (`feedback_timeout`) or a lost port into a sticky typed fault after
sending a stop. `recover()` clears it.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
import warnings

import numpy as np
import serial

from drivers import frames
from drivers.config import DriversConfig
from drivers.contracts import BaseFeedback, Pose2D
from drivers.errors import DriverDisconnected, DriverError, DriverTimeout
from mobile_arm.config import MecanumConfig
from mobile_arm.mecanum import MecanumKinematics

log = logging.getLogger(__name__)

_READ_TIMEOUT = 0.005  # reader poll period (s)
_WATCHDOG_TICK = 0.005  # watchdog check period (s)
_MAX_ODOM_STEP = 0.2  # longest gap (s) integrated as one odometry step


class MecanumDriver:
    """Mecanum base controller on a serial port; opens it on construction."""

    def __init__(
        self, port: str | None = None, *, baud: int | None = None,
        config: DriversConfig | None = None, kinematics: MecanumKinematics | None = None,
    ) -> None:
        self.cfg = config or DriversConfig()
        self.port = port or self.cfg.base_port
        self.baud = baud or self.cfg.base_baud
        self.kinematics = kinematics or MecanumKinematics.from_config(MecanumConfig())
        self.stats = {"frames": 0, "charge_frames": 0, "rejected": 0, "skipped_bytes": 0,
                      "commands": 0, "watchdog_stops": 0, "saturated": 0}
        self.last_stop: float | None = None  # monotonic time of the last zero command
        self.fault_time: float | None = None  # monotonic time the sticky fault was detected
        self._lock = threading.Lock()
        self._wlock = threading.Lock()
        self._frame_cv = threading.Condition(self._lock)
        self._latest: BaseFeedback | None = None
        self._pose = np.zeros(3)
        self._odom_stamp: float | None = None
        self._fault: DriverError | None = None
        self._last_command = 0.0
        self._last_zero = 0.0
        self._opened = 0.0
        self._serial: serial.Serial | None = None
        self._threads: list[threading.Thread] = []
        self._running = False
        self._open()

    # -- connection ----------------------------------------------------------------------------

    def _open(self) -> None:
        try:
            self._serial = serial.Serial(self.port, self.baud, timeout=_READ_TIMEOUT,
                                         write_timeout=1.0)
        except (serial.SerialException, OSError) as e:
            raise DriverDisconnected(f"cannot open base port {self.port}: {e}") from e
        self._serial.reset_input_buffer()
        self._scanner = frames.FrameScanner()
        self._opened = self._last_command = time.monotonic()
        self._running = True
        self._threads = [threading.Thread(target=f, name=f"mecanum-{n}", daemon=True)
                         for f, n in ((self._read_loop, "reader"), (self._watchdog, "watchdog"))]
        for t in self._threads:
            t.start()

    def _shutdown(self) -> None:
        self._running = False
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=1.0)
        self._threads = []
        if self._serial is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._serial.close()
            self._serial = None

    def close(self) -> None:
        """Send zero velocity (if possible) and release the port."""
        self._send_zero()
        self._shutdown()

    def __enter__(self) -> MecanumDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def recover(self) -> None:
        """Clear a fault: reopen the port if it died, else resume; raises if it cannot."""
        with self._lock:
            dead = isinstance(self._fault, DriverDisconnected) or self._serial is None
        if dead:
            self._shutdown()
            self._open()
        with self._lock:
            self._fault = None
            self._latest = None
            self._opened = time.monotonic()

    # -- BaseDriver ----------------------------------------------------------------------------

    @property
    def fault(self) -> DriverError | None:
        """The sticky fault, if any."""
        with self._lock:
            return self._fault

    def send_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """Command body velocity (3,) = vx, vy (m/s), ω (rad/s); returns what was sent after
        wheel-speed saturation and int16 quantisation."""
        self._check()
        v = np.asarray(velocity, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"base velocity must be 3 finite values, got {velocity!r}")
        sent = self.kinematics.saturate(v)
        if sent is not v:
            self.stats["saturated"] += 1
            warnings.warn(f"base velocity {v} exceeds the wheel-speed limit "
                          f"{self.kinematics.max_wheel_speed} m/s; scaled to {sent}",
                          frames.SaturationWarning, stacklevel=2)
        frame = frames.encode_command(sent)
        self._write(frame)
        self.stats["commands"] += 1
        self._last_command = time.monotonic()
        return frames.decode_command(frame)[1]  # type: ignore[index]

    def feedback(self) -> BaseFeedback:
        """The latest feedback frame; `DriverTimeout` if none arrived for `feedback_timeout`."""
        self._check()
        with self._lock:
            latest = self._latest
        if latest is None or time.monotonic() - latest.stamp > self.cfg.feedback_timeout:
            raise DriverTimeout(f"no feedback from the base on {self.port} for "
                                f"{self.cfg.feedback_timeout} s")
        return latest

    def wait_feedback(self, timeout: float = 1.0) -> BaseFeedback:
        """Block until the next feedback frame arrives (at most `timeout` s)."""
        deadline = time.monotonic() + timeout
        with self._frame_cv:
            n = self.stats["frames"]
            while self.stats["frames"] == n:
                if self._fault is not None:
                    raise self._fault
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DriverTimeout(f"no feedback from the base on {self.port} "
                                        f"within {timeout} s")
                self._frame_cv.wait(left)
            assert self._latest is not None
            return self._latest

    def odometry(self) -> Pose2D:
        """Pose integrated from the wheel-odometry velocity (odometry frame)."""
        with self._lock:
            x, y, yaw = self._pose
        return Pose2D(float(x), float(y), float(yaw))

    def reset_odometry(self, pose: Pose2D | None = None) -> None:
        """Restart odometry at `pose` (default origin)."""
        p = pose or Pose2D(0.0, 0.0, 0.0)
        with self._lock:
            self._pose = np.array([p.x, p.y, p.yaw])

    def stop(self) -> None:
        """Send zero velocity."""
        self._check()
        self._send_zero()
        self._last_command = time.monotonic()

    # -- internals -----------------------------------------------------------------------------

    def _check(self) -> None:
        with self._lock:
            if self._fault is not None:
                raise self._fault

    def _write(self, data: bytes) -> None:
        with self._wlock:
            ser = self._serial
            if ser is None:
                raise DriverDisconnected(f"base port {self.port} is closed")
            try:
                ser.write(data)
            except (serial.SerialException, OSError) as e:
                err = DriverDisconnected(f"base port {self.port} write failed: {e}")
                self._set_fault(err, stop=False)
                raise err from e

    def _send_zero(self) -> None:
        """Write the zero command if the line is alive. Never raises."""
        try:
            self._write(frames.encode_command(np.zeros(3)))
        except DriverError:
            return
        self.last_stop = self._last_zero = time.monotonic()

    def _set_fault(self, err: DriverError, *, stop: bool = True) -> None:
        with self._lock:
            if self._fault is not None:
                return
            self._fault = err
            self.fault_time = time.monotonic()
            self._frame_cv.notify_all()
        log.error("base fault: %s", err)
        if stop:
            self._send_zero()

    def _integrate(self, fb: BaseFeedback) -> None:
        """Advance the odometry pose by one frame (midpoint heading; caller holds the lock)."""
        if self._odom_stamp is not None:
            dt = min(fb.stamp - self._odom_stamp, _MAX_ODOM_STEP)
            vx, vy, wz = fb.velocity
            yaw = self._pose[2] + 0.5 * wz * dt
            c, s = math.cos(yaw), math.sin(yaw)
            self._pose += np.array([(c * vx - s * vy) * dt, (s * vx + c * vy) * dt, wz * dt])
        self._odom_stamp = fb.stamp

    def _read_loop(self) -> None:
        ser = self._serial
        while self._running and ser is not None:
            try:
                chunk = ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as e:
                if self._running:
                    self._set_fault(DriverDisconnected(
                        f"base port {self.port} disconnected: {e}"), stop=False)
                return
            if not chunk:
                continue
            now = time.monotonic()
            found = self._scanner.feed(chunk)
            with self._frame_cv:
                self.stats["rejected"] = self._scanner.rejected
                self.stats["skipped_bytes"] = self._scanner.skipped
                for kind, raw in found:
                    if kind is not frames.FEEDBACK:
                        self.stats["charge_frames"] += 1
                        continue
                    fb = frames.decode_feedback(raw, now)
                    if fb is None:
                        continue
                    self._latest = fb
                    self._integrate(fb)
                    self.stats["frames"] += 1
                if found:
                    self._frame_cv.notify_all()

    def _watchdog(self) -> None:
        while self._running:
            time.sleep(_WATCHDOG_TICK)
            now = time.monotonic()
            with self._lock:
                faulted = self._fault is not None
                latest = self._latest
            quiet = now - self._last_command > self.cfg.base_watchdog
            if quiet and now - self._last_zero > self.cfg.base_watchdog:
                self.stats["watchdog_stops"] += 1
                self._send_zero()
            if faulted:
                continue
            last_frame = latest.stamp if latest is not None else self._opened
            if now - last_frame > self.cfg.feedback_timeout:
                self._set_fault(DriverTimeout(
                    f"no valid feedback frame from the base on {self.port} for "
                    f"{self.cfg.feedback_timeout} s; zero velocity sent, call recover()"))
