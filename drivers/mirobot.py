"""WLKATA Mirobot driver over pyserial (G-code, drivers/README.md). Implements `ArmDriver`.

One reader thread owns the input side: it classifies every line (`drivers.gcode.classify`),
matches `ok` / `Info` / error replies to the lines in flight (first in, first out), keeps the
latest status, and on a fault (alarm, unreadable reply while lines are in flight, a line not
acknowledged within `ack_timeout`, disconnect) records a sticky typed error and, while the line
is alive, sends the stop bytes at once. Every public call raises that error until `recover()`.

Velocity streaming (`stream_velocity`) turns each control tick's joint velocity into one short
incremental block (`M21 G91 G01 … F…`) whose feed makes it last one tick, so the arm runs one
tick behind the command and the planner never fills: a tick's velocity is scaled down
uniformly (same direction) so no joint exceeds its firmware max speed
(`DriversConfig.firmware_joint_speed_deg_min`), at most `max_unacked` lines are ever
unacknowledged (a tick that finds the window full is merged into the next one), blocks are
shortened when the firmware is behind, and rounding is carried over so nothing drifts.

A line is registered and written under the write lock after re-checking the fault, so no
command line ever follows the stop bytes of a recorded fault (lock order: `drivers.link`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drivers import frames, gcode
from drivers.config import DriversConfig
from drivers.contracts import ArmState, ArmStatus, Tool
from drivers.errors import (
    ArmAlarm,
    ArmError,
    DriverDisconnected,
    DriverError,
    DriverTimeout,
    JointLimitError,
    ProtocolError,
    WrongDevice,
)
from drivers.gcode import ReplyKind
from drivers.link import Clock, SerialLink
from drivers.units import degs_to_rads, per_s_to_per_min, rads_to_degs

log = logging.getLogger(__name__)

Progress = Callable[[ArmStatus], None]  # called with a fresh status while a command runs

_MAX_LINE = 512  # bytes without a newline before the buffer counts as garbage
_RESET_GRACE = 2.0  # s after our own soft reset during which a banner is expected
PROGRESS_PERIOD = 0.5  # s between progress statuses while a command line is pending
_FLUSH_SETTLE = 0.05  # s for the reply to the line-ending flush on open
_SETTLE_DEG = 0.1  # a point-to-point move is done when Idle twice within this of the target


@dataclass
class _InFlight:
    """A command line waiting for its terminal reply."""

    line: str
    sent: float
    expects_info: bool = False
    streamed: bool = False
    done: threading.Event = field(default_factory=threading.Event)
    reply: gcode.Reply | None = None
    error: DriverError | None = None


@dataclass
class _Stream:
    """Velocity-streaming state; angles in degrees, J1..J6, as plain floats (the tick's
    arithmetic is float64 either way; lists skip numpy's per-call overhead)."""

    origin: list[float]  # joint angles when streaming started
    commanded: list[float] = field(default_factory=lambda: [0.0] * 6)  # ∫ q̇ dt
    sent: list[float] = field(default_factory=lambda: [0.0] * 6)  # Σ of sent increments
    queue_end: float = 0.0  # predicted `clock` time the firmware finishes the sent blocks


class MirobotDriver(SerialLink):
    """Mirobot over a serial port. `MirobotDriver(port)` opens it and reads the boot banner."""

    def __init__(
        self, port: str | None = None, *, baud: int | None = None,
        config: DriversConfig | None = None, clock: Clock = time.monotonic,
    ) -> None:
        self.cfg = config or DriversConfig()
        super().__init__("Mirobot", "mirobot", port or self.cfg.arm_port,
                         baud or self.cfg.arm_baud, clock)
        self.lo_deg = np.array(self.cfg.joint_min_deg)
        self.hi_deg = np.array(self.cfg.joint_max_deg)
        self.vmax_deg_s = np.array(self.cfg.firmware_joint_speed_deg_min) / 60.0
        self._lo, self._hi = self.lo_deg.tolist(), self.hi_deg.tolist()  # for the tick
        self._vmax = self.vmax_deg_s.tolist()
        self.stats = {"lines": 0, "garbage": 0, "unsolicited": 0, "merged_ticks": 0,
                      "scaled_ticks": 0, "stops": 0, "banners": 0}
        self.last_stop: float | None = None  # `clock` time the last stop bytes were written
        self._status_cv = threading.Condition(self._lock)
        self._inflight: deque[_InFlight] = deque()
        self._latest: ArmStatus | None = None
        self._status_seq = 0
        self._banner = threading.Event()  # set when every expected reset has announced itself
        self._reset_lock = threading.Lock()
        self._expect_reset_until = 0.0
        self._resets_due = 0  # banners (boot or soft reset) expected before that time
        self._stream: _Stream | None = None
        self._last_poll = 0.0
        self._speed_warned = False
        self._open()

    # -- connection ----------------------------------------------------------------------------

    def _open(self) -> None:
        self._open_port(write_timeout=self.cfg.reply_timeout)
        self._expect_reset(self.cfg.banner_timeout)
        self._scanner: frames.FrameScanner | None = frames.FrameScanner()  # until identified
        self._start_threads(reader=self._read_loop)
        try:
            self._identify()
            # End any partial line another program left in the firmware's receive buffer as a
            # refused line (`gcode.LINE_DISCARD`); its error arrives with nothing in flight.
            self._write((gcode.LINE_DISCARD + gcode.EOL_OUT).encode("ascii"))
            time.sleep(_FLUSH_SETTLE)
            self.status()
        except DriverError:
            self._shutdown()
            raise

    def _identify(self) -> None:
        """Prove a Mirobot is on the port before any command byte goes to it: its boot banner
        (the board resets on open), else the answer to `?` (a real-time byte every Grbl
        answers and the base's frame scanner skips). `WrongDevice` if the base's feedback
        frames arrive instead (nothing written)."""
        if not self._banner.wait(self.cfg.banner_timeout):
            log.info("no boot banner from %s within %.1f s", self.port, self.cfg.banner_timeout)
        self._check()
        if self._scanner is not None:  # no banner: ask
            self.status()

    def close(self) -> None:
        """Stop streaming and release the port (the arm finishes what it already has); a call
        waiting for its reply in another thread (homing: up to `homing_timeout`) ends at once
        with `DriverDisconnected`."""
        self._stream = None
        self._shutdown()
        with self._lock:
            self._fail_inflight(DriverDisconnected("port closed"))

    def reconnect(self) -> ArmStatus:
        """Close and reopen the port; raises `DriverDisconnected` if the device is not there."""
        self._shutdown()
        with self._lock:
            self._fail_inflight(DriverDisconnected("port reopened"))
            self._fault = None
            self._latest = None
        self._stream = None
        self._open()
        return self.status()

    def recover(self) -> ArmStatus:
        """Clear a fault: reconnect if the line is dead, else stop (hold + soft reset), resync
        and query. Returns the status (the arm may need `home()` / `unlock()` afterwards)."""
        if self._needs_reopen():
            return self.reconnect()
        self._send_stop(wait=True)
        with self._lock:
            self._fail_inflight(DriverError("discarded by recovery"))
            self._fault = None
        self._stream = None
        return self.status()

    # -- ArmDriver -----------------------------------------------------------------------------

    @property
    def latest_status(self) -> ArmStatus | None:
        """The most recent status line received (no query)."""
        with self._lock:
            return self._latest

    @property
    def in_flight(self) -> int:
        """Command lines sent and not yet acknowledged."""
        with self._lock:
            return len(self._inflight)

    def status(self) -> ArmStatus:
        """Send `?` and return the next status report."""
        self._check()
        with self._lock:
            seq = self._status_seq
        self._write(gcode.STATUS_QUERY)
        deadline = self.clock() + self.cfg.reply_timeout
        with self._status_cv:
            if not self._wait_locked(self._status_cv, lambda: self._status_seq != seq, deadline):
                raise DriverTimeout(self._no_status_message())
            assert self._latest is not None
            return self._latest

    def _no_status_message(self) -> str:
        """Why no status came, for `status()` (caller holds the lock)."""
        garbage = self.stats["garbage"]
        answered = self._latest is not None
        if not garbage:
            hint = "check power, cable and baud"
        elif answered:
            hint = f"{garbage} unreadable line(s) so far: line noise or a failing cable?"
        else:
            hint = (f"it sent {garbage} unreadable line(s) instead: is this the Mirobot's port "
                    "(not the base's), at the right baud?")
        return f"Mirobot on {self.port} sent no status within {self.cfg.reply_timeout} s; {hint}"

    def home(self, progress: Progress | None = None) -> None:
        """`$H`: home all axes (blocks until `Info, in homing moving...ok`); `progress` gets
        a status every `PROGRESS_PERIOD` s meanwhile."""
        self._stream = None
        self._command("$H", self.cfg.homing_timeout, progress=progress)

    def unlock(self) -> None:
        """`M50`: unlock the axes without homing."""
        self._command("M50", self.cfg.reply_timeout, expects_info=True)

    def move_joints(
        self, q: np.ndarray, *, relative: bool = False, speed: float | None = None,
        wait: bool = True, progress: Progress | None = None,
    ) -> None:
        """Move to q (6,) rad (by q if `relative`) at `speed` rad/s along the joint vector
        (default `move_feed_deg_min`); with `wait`, block until the arm is Idle at the target,
        passing every polled status to `progress`."""
        self._stream = None
        q_deg = rads_to_degs(q)
        if q_deg.shape != (6,) or not np.all(np.isfinite(q_deg)):
            raise ValueError(f"joint target must be 6 finite angles J1..J6, got {q_deg.size}: "
                             f"({', '.join(f'{v:.4g}' for v in q_deg.ravel())}) deg")
        if speed is not None and not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"move speed must be a positive number of rad/s, got {speed:.4g}")
        start = rads_to_degs(self.status().joints)
        target = start + q_deg if relative else q_deg
        self.check_limits(degs_to_rads(target))
        feed = self.cfg.move_feed_deg_min if speed is None else per_s_to_per_min(
            math.degrees(speed))
        self._command(gcode.joint_move(q_deg, relative=relative, feed_deg_min=feed),
                      self.cfg.reply_timeout)
        if wait:
            expected = self._block_time(target - start, feed)
            self._wait_idle(target, expected + self.cfg.reply_timeout + 1.0, progress)

    def stream_velocity(self, qdot: np.ndarray, dt: float) -> None:
        """Follow joint velocity qdot (6,) rad/s for the next `dt` s (call once per tick).
        A qdot beyond a joint's firmware max speed is scaled down uniformly (counted in
        `stats["scaled_ticks"]`, warned once): the arm follows the scaled command. At most
        one write a tick: the status query (every `status_period`) and the block together."""
        self._check()
        now = self.clock()
        values = np.asarray(qdot, dtype=float)
        qdot_deg = [math.degrees(v) for v in values.ravel().tolist()]
        if values.shape != (6,) or not all(math.isfinite(v * dt) for v in qdot_deg):
            raise ValueError("joint velocity must be 6 finite values J1..J6, got "
                             f"({', '.join(f'{v:.4g}' for v in qdot_deg)}) deg/s")
        qdot_deg = self._capped(qdot_deg)
        if self._stream is None:
            origin = [math.degrees(v) for v in self.status().joints.tolist()]
            self._stream = _Stream(origin=origin, queue_end=now)
        st = self._stream
        step = [v * dt for v in qdot_deg]
        target = [o + c + s for o, c, s in zip(st.origin, st.commanded, step, strict=True)]
        if any((t < lo and s < 0) or (t > hi and s > 0)
               for t, s, lo, hi in zip(target, step, self._lo, self._hi, strict=True)):
            raise JointLimitError(self._limit_message(np.array(target)))
        st.commanded = [c + s for c, s in zip(st.commanded, step, strict=True)]
        query = b""
        if now - self._last_poll >= self.cfg.status_period:
            self._last_poll = now
            query = gcode.STATUS_QUERY
        delta = [_round_mdeg(c - s) for c, s in zip(st.commanded, st.sent, strict=True)]
        block = self._stream_block(st, delta, dt, now)
        if block is None:
            if query:
                self._write(query)
            return
        line, feed = block
        self._submit(line, streamed=True, prefix=query)
        st.sent = [s + d for s, d in zip(st.sent, delta, strict=True)]
        st.queue_end = max(now, st.queue_end) + self._block_time(delta, math.ceil(feed))

    def _capped(self, qdot_deg: list[float]) -> list[float]:
        """`qdot_deg` scaled down uniformly so no joint exceeds its firmware max speed."""
        peak = max(abs(v) / m for v, m in zip(qdot_deg, self._vmax, strict=True))
        if peak <= 1.0:
            return qdot_deg
        self.stats["scaled_ticks"] += 1
        if not self._speed_warned:
            self._speed_warned = True
            log.warning("streamed joint velocity is %.2f× a firmware max joint speed; "
                        "scaled down uniformly (further ticks counted in "
                        "stats['scaled_ticks'], not logged)", peak)
        return [v / peak for v in qdot_deg]

    def _stream_block(self, st: _Stream, delta: list[float], dt: float, now: float
                      ) -> tuple[str, float] | None:
        """The G-code block that sends `delta` (deg) this tick and its feed (°/min), or None:
        nothing to send (below the 0.001° resolution) or the window is full (merged into the
        next tick)."""
        if not any(abs(d) >= 0.001 for d in delta):
            return None
        with self._lock:
            window_full = len(self._inflight) >= self.cfg.max_unacked
        if window_full:
            self.stats["merged_ticks"] += 1
            return None
        lead = max(0.0, st.queue_end - now)
        duration = dt if lead <= 0.5 * dt else max(0.5 * dt, 1.5 * dt - lead)
        length = math.sqrt(sum(d * d for d in delta))
        feed = min(per_s_to_per_min(length / duration), self.cfg.stream_max_feed_deg_min)
        return gcode.joint_move(delta, relative=True, feed_deg_min=feed), feed

    def set_tool(self, tool: Tool) -> None:
        """Pump / gripper output (`M3S<pwm>`)."""
        self._command(gcode.TOOL_COMMANDS[tool], self.cfg.reply_timeout)

    def hold(self) -> None:
        """Feed hold (`!`): stop motion, keep the queue; `resume()` continues."""
        self._write(gcode.FEED_HOLD)

    def resume(self) -> None:
        """Cycle start (`~`) after a feed hold."""
        self._write(gcode.CYCLE_START)

    def stop(self) -> None:
        """Stop now: feed hold, then soft reset (queue discarded)."""
        self._stream = None
        self._send_stop(wait=True)
        with self._lock:
            self._fail_inflight(DriverError("discarded by stop"))

    def check_limits(self, q: np.ndarray) -> None:
        """Raise `JointLimitError` unless q (6,) rad is within the client-side joint limits."""
        q_deg = rads_to_degs(q)
        if np.any(q_deg < self.lo_deg - 1e-9) or np.any(q_deg > self.hi_deg + 1e-9):
            raise JointLimitError(self._limit_message(q_deg))

    # -- internals: sending --------------------------------------------------------------------

    def _limit_message(self, q_deg: np.ndarray) -> str:
        bad = [f"J{i + 1}={v:.6g}° not in [{lo:.6g}, {hi:.6g}]°"  # no rounding into range
               for i, (v, lo, hi) in enumerate(zip(q_deg, self.lo_deg, self.hi_deg, strict=True))
               if not lo - 1e-9 <= v <= hi + 1e-9]
        return "joint target outside limits, nothing sent: " + "; ".join(bad)

    def _block_time(self, delta_deg: np.ndarray | list[float], feed_deg_min: float) -> float:
        """Firmware time (s) of a G01 joint block of `delta_deg` (6,): the feed along the joint
        vector, each joint capped at its firmware max speed."""
        d = delta_deg.tolist() if isinstance(delta_deg, np.ndarray) else delta_deg
        return max(math.sqrt(sum(v * v for v in d)) / (feed_deg_min / 60.0),
                   max(abs(v) / m for v, m in zip(d, self._vmax, strict=True)))

    def _submit(self, line: str, *, expects_info: bool = False, streamed: bool = False,
                prefix: bytes = b"") -> _InFlight:
        """Register and write one line (after the real-time bytes `prefix`, in the same
        write), or raise the recorded fault: both under `_wlock`, so a line is written before
        a fault's stop bytes or not at all."""
        with self._wlock:
            with self._lock:
                self._raise_fault()
                item = _InFlight(line, self.clock(), expects_info, streamed)
                self._inflight.append(item)
            self._write_locked(prefix + (line + gcode.EOL_OUT).encode("ascii"))
        return item

    def _command(self, line: str, timeout: float, *, expects_info: bool = False,
                 progress: Progress | None = None) -> gcode.Reply:
        """Send one line and wait for its terminal reply (querying a status for `progress`
        every `PROGRESS_PERIOD` s meanwhile); errors become typed exceptions."""
        self._check()
        item = self._submit(line, expects_info=expects_info)
        deadline = item.sent + timeout
        period = PROGRESS_PERIOD if progress is not None else timeout
        while not item.done.wait(max(0.0, min(period, deadline - self.clock()))):
            if self.clock() >= deadline:
                err = DriverTimeout(f"Mirobot did not answer {line!r} within {timeout} s")
                self._set_fault(err)
                raise err
            if progress is not None:
                progress(self.status())
        if item.error is not None:
            raise item.error
        reply = item.reply
        assert reply is not None
        if reply.kind is ReplyKind.ERROR:
            raise ArmError(f"Mirobot rejected {line!r}: {reply.line}", reply.line)
        if reply.kind is ReplyKind.ALARM:
            raise ArmAlarm(f"Mirobot refused {line!r}: {reply.line} (home or unlock first)",
                           reply.line)
        return reply

    def _wait_idle(self, target_deg: np.ndarray, timeout: float,
                   progress: Progress | None = None) -> None:
        deadline = self.clock() + timeout
        settled = 0
        while self.clock() < deadline:
            st = self.status()
            if progress is not None:
                progress(st)
            if st.state is ArmState.ALARM:
                raise ArmAlarm(f"Mirobot alarmed during the move (state {st.state.value})")
            close = np.max(np.abs(rads_to_degs(st.joints) - target_deg)) <= _SETTLE_DEG
            settled = settled + 1 if st.state is ArmState.IDLE and close else 0
            if settled >= 2:
                return
            time.sleep(0.05)
        err = DriverTimeout(f"Mirobot did not reach the target within {timeout:.1f} s; arm "
                            "stopped, call recover()")
        self._set_fault(err)
        raise err

    def _send_stop(self, *, wait: bool = False) -> None:
        """Feed hold + soft reset, if the line is alive; with `wait`, also wait (up to
        `_RESET_GRACE`) for the reset banner, so replies from before the reset are consumed.
        Never raises."""
        self._expect_reset(_RESET_GRACE)
        try:
            self._write(gcode.FEED_HOLD + gcode.SOFT_RESET)
        except DriverError:
            return
        self.last_stop = self.clock()
        self.stats["stops"] += 1
        if wait:
            self._banner.wait(_RESET_GRACE)

    def _expect_reset(self, seconds: float) -> None:
        """One more banner is due within `seconds` (our soft reset, or the boot banner on open):
        two stops in quick succession (a fault's, then recover's) give two banners, and the
        first must not end the wait for the second."""
        now = self.clock()
        with self._reset_lock:
            if now >= self._expect_reset_until:
                self._resets_due = 0  # the earlier ones never came: their window is over
            self._resets_due += 1
            self._expect_reset_until = now + seconds
            self._banner.clear()

    def _reset_announced(self, kind: ReplyKind, now: float) -> bool:
        """Whether a banner line received at `now` is one we expect; the last line (RESET) of
        the last expected one sets `_banner`."""
        with self._reset_lock:
            if now >= self._expect_reset_until:
                return False
            if kind is ReplyKind.RESET:
                self._resets_due -= 1
                if self._resets_due <= 0:
                    self._expect_reset_until = 0.0
                    self._banner.set()
            return True

    # -- internals: faults ---------------------------------------------------------------------

    def _check(self) -> None:
        with self._lock:
            self._raise_fault()
            oldest = self._inflight[0] if self._inflight else None
        if oldest is not None and oldest.streamed and (
            self.clock() - oldest.sent > self.cfg.ack_timeout
        ):
            self._stall(oldest)
            self._check()

    def _stall(self, item: _InFlight) -> None:
        self._set_fault(DriverTimeout(
            f"Mirobot did not acknowledge {item.line!r} within {self.cfg.ack_timeout} s; "
            "arm stopped, call recover()"))

    def _on_fault(self, err: DriverError) -> None:
        """Fail the lines in flight, wake `status()` and the banner wait, end streaming
        (caller holds the lock)."""
        self._fail_inflight(err)
        self._status_cv.notify_all()
        self._banner.set()
        self._stream = None

    def _fail_inflight(self, err: DriverError) -> None:
        """Fail every line in flight (caller holds the lock)."""
        while self._inflight:
            item = self._inflight.popleft()
            item.error = err
            item.done.set()

    # -- internals: reader thread --------------------------------------------------------------

    def _ack_wait(self) -> float:
        """For the reader: s until the oldest streamed line's acknowledgement is overdue
        (`ack_timeout` when none is in flight, so a line sent meanwhile is still checked)."""
        with self._lock:
            oldest = self._inflight[0] if self._inflight else None
        if oldest is None or not oldest.streamed:
            return self.cfg.ack_timeout
        return oldest.sent + self.cfg.ack_timeout - self.clock()

    def _read_loop(self) -> None:
        buf = bytearray()
        for chunk in self._chunks(self._ack_wait):
            if chunk and self._scanner is not None:
                self._look_for_base_frames(chunk)
            if chunk:
                buf += chunk
                while (nl := buf.find(b"\n")) >= 0:
                    self._handle(buf[:nl].decode("ascii", "replace").strip("\r\x00 "))
                    del buf[: nl + 1]
                if len(buf) > _MAX_LINE:
                    buf.clear()
                    self._handle("\ufffd")
            with self._lock:
                oldest = self._inflight[0] if self._inflight else None
            if oldest is not None and oldest.streamed and (
                self.clock() - oldest.sent > self.cfg.ack_timeout
            ):
                self._stall(oldest)

    def _look_for_base_frames(self, chunk: bytes) -> None:
        """Until the device is identified: the Mecanum base's feedback frames mean the wrong
        port (a sticky `WrongDevice`, no stop bytes: it is not a Mirobot)."""
        assert self._scanner is not None
        if any(kind is frames.FEEDBACK for kind, _ in self._scanner.feed(chunk)):
            self._scanner = None
            self._set_fault(WrongDevice(
                f"{self.port} is not a Mirobot: it sends the Mecanum base's feedback frames "
                "(the base's port?); nothing was written to it"), stop=False)

    def _handle(self, text: str) -> None:
        reply = gcode.classify(text)
        kind = reply.kind
        if kind is ReplyKind.EMPTY:
            return
        if kind in (ReplyKind.STATUS, ReplyKind.BANNER, ReplyKind.RESET):
            self._scanner = None  # a Mirobot: identified
        self.stats["lines"] += 1
        now = self.clock()
        if kind is ReplyKind.STATUS:
            status = gcode.parse_status(text, now)
            with self._status_cv:
                self._latest = status
                self._status_seq += 1
                self._status_cv.notify_all()
            if (status is not None and status.state is ArmState.ALARM
                    and self._stream is not None):
                self._set_fault(ArmAlarm("Mirobot is in Alarm while streaming; call recover()"))
            return
        if kind in (ReplyKind.BANNER, ReplyKind.RESET):
            self.stats["banners"] += 1
            if self._reset_announced(kind, now):
                return
            self._set_fault(ArmError(f"Mirobot restarted unexpectedly ({text!r}); axes are "
                                     "locked: call recover(), then home() or unlock()", text))
            return
        if kind is ReplyKind.ALARM and not text.lower().startswith("error"):
            self._set_fault(ArmAlarm(f"Mirobot alarm: {text} (axes locked; call recover(), "
                                     "then home() or unlock())", text))
            return
        if kind is ReplyKind.UNKNOWN:
            self.stats["garbage"] += 1
            with self._lock:
                busy = bool(self._inflight)
            if busy:
                self._set_fault(ProtocolError(
                    f"unreadable reply {text!r} while commands were in flight; acknowledgements "
                    "cannot be trusted, arm stopped: call recover()"))
            return
        with self._lock:
            head = self._inflight[0] if self._inflight else None
            terminal = kind in (ReplyKind.OK, ReplyKind.ERROR, ReplyKind.ALARM) or (
                kind is ReplyKind.INFO and head is not None and head.expects_info
                and not gcode.INFO_FOLLOWED_BY_OK)
            if not terminal:
                return
            if head is None:
                self.stats["unsolicited"] += 1
                return
            self._inflight.popleft()
        head.reply = reply
        head.done.set()
        if head.streamed and kind in (ReplyKind.ERROR, ReplyKind.ALARM):
            cls = ArmAlarm if kind is ReplyKind.ALARM else ArmError
            self._set_fault(cls(f"Mirobot rejected streamed {head.line!r}: {text}; arm stopped",
                                text))


def _round_mdeg(value: float) -> float:
    """`value` (deg) rounded to 0.001° exactly as `np.round(value, 3)` does (scale, round half
    to even, unscale; a zero keeps the sign of `value`), so the G-code text is unchanged."""
    scaled = round(value * 1000.0)
    return scaled / 1000.0 if scaled else math.copysign(0.0, value)
