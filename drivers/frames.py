"""WHEELTEC base controller binary frames (drivers/README.md) and a resynchronising scanner.

Command, host → base, 11 bytes: 7B flag 00 vx vy ωz BCC 7D (int16 big-endian, mm/s and mrad/s).
Feedback, base → host, 24 bytes: 7B stop vx vy ωz ax ay az gx gy gz mV BCC 7D. BCC is the XOR
of every byte before it. Scale factors and layout are constants here, so a firmware variant is
one edit. Header, tail and BCC are the only integrity check: random bytes pass as a frame with
probability about 1/65536 per candidate position.
"""

from __future__ import annotations

import struct
import warnings
from dataclasses import dataclass, field
from functools import reduce

import numpy as np

from drivers.contracts import BaseFeedback

HEADER, TAIL = 0x7B, 0x7D
CHARGE_HEADER, CHARGE_TAIL = 0x7C, 0x7F  # optional auto-recharge frame (B.3)
COMMAND_LEN, FEEDBACK_LEN, CHARGE_LEN = 11, 24, 8
FLAG_NORMAL = 0  # command byte 1: 0 = normal velocity command
VELOCITY_SCALE = 1000.0  # m/s → mm/s, rad/s → mrad/s
ACCEL_LSB_PER_MS2 = 1671.84  # raw accelerometer counts per m/s² (±2 g)
GYRO_RAD_S_PER_LSB = 0.00026644  # rad/s per raw gyro count (±500 °/s)
BATTERY_SCALE = 1000.0  # V → mV
_INT16 = 32767
_COMMAND = struct.Struct(">BBBhhh")  # header, flag, reserved, vx, vy, ωz
_FEEDBACK = struct.Struct(">BB10h")  # header, stop, vx vy ωz ax ay az gx gy gz mV


class SaturationWarning(UserWarning):
    """A value did not fit its int16 field and was clamped."""


def bcc(data: bytes | bytearray | memoryview) -> int:
    """XOR of all bytes (the firmware's Check_BCC)."""
    return reduce(lambda a, b: a ^ b, data, 0)


def to_int16(value: float, scale: float, name: str) -> int:
    """round(value·scale) clamped to int16, warning when clamped."""
    raw = round(value * scale)
    if abs(raw) > _INT16:
        warnings.warn(f"{name}={value!r} does not fit int16 at ×{scale}; clamped",
                      SaturationWarning, stacklevel=3)
        raw = max(-_INT16, min(_INT16, raw))
    return raw


def encode_command(velocity: np.ndarray, flag: int = FLAG_NORMAL) -> bytes:
    """11-byte command for body velocity (3,) = vx, vy (m/s), ω (rad/s)."""
    vx, vy, wz = (float(v) for v in velocity)
    body = _COMMAND.pack(HEADER, flag, 0, to_int16(vx, VELOCITY_SCALE, "vx"),
                         to_int16(vy, VELOCITY_SCALE, "vy"), to_int16(wz, VELOCITY_SCALE, "wz"))
    return body + bytes((bcc(body), TAIL))


def decode_command(frame: bytes) -> tuple[int, np.ndarray] | None:
    """(flag, velocity (3,) SI) of a valid 11-byte command, else None."""
    if len(frame) != COMMAND_LEN or frame[0] != HEADER or frame[-1] != TAIL:
        return None
    if bcc(frame[:9]) != frame[9]:
        return None
    _, flag, _, vx, vy, wz = _COMMAND.unpack_from(frame)
    return flag, np.array([vx, vy, wz]) / VELOCITY_SCALE


def encode_feedback(stopped: bool, velocity: np.ndarray, accel: np.ndarray, gyro: np.ndarray,
                    battery: float) -> bytes:
    """24-byte feedback frame from SI values (what the firmware sends; the simulator uses it)."""
    fields = [to_int16(v, VELOCITY_SCALE, "velocity") for v in velocity]
    fields += [to_int16(a, ACCEL_LSB_PER_MS2, "accel") for a in accel]
    fields += [to_int16(g, 1.0 / GYRO_RAD_S_PER_LSB, "gyro") for g in gyro]
    fields.append(to_int16(battery, BATTERY_SCALE, "battery"))
    body = _FEEDBACK.pack(HEADER, 1 if stopped else 0, *fields)
    return body + bytes((bcc(body), TAIL))


def decode_feedback(frame: bytes, stamp: float = 0.0) -> BaseFeedback | None:
    """SI feedback of a valid 24-byte frame, else None."""
    if len(frame) != FEEDBACK_LEN or frame[0] != HEADER or frame[-1] != TAIL:
        return None
    if bcc(frame[:22]) != frame[22]:
        return None
    _, stop, *raw = _FEEDBACK.unpack_from(frame)
    v = np.array(raw, dtype=float)
    return BaseFeedback(
        stopped=stop != 0,
        velocity=v[0:3] / VELOCITY_SCALE,
        accel=v[3:6] / ACCEL_LSB_PER_MS2,
        gyro=v[6:9] * GYRO_RAD_S_PER_LSB,
        battery=float(v[9] / BATTERY_SCALE),
        stamp=stamp,
    )


@dataclass(frozen=True)
class FrameKind:
    """A fixed-length frame: header byte, tail byte, length; BCC in the byte before the tail."""

    header: int
    tail: int
    length: int


FEEDBACK = FrameKind(HEADER, TAIL, FEEDBACK_LEN)
CHARGE = FrameKind(CHARGE_HEADER, CHARGE_TAIL, CHARGE_LEN)
COMMAND = FrameKind(HEADER, TAIL, COMMAND_LEN)


@dataclass
class FrameScanner:
    """Rolling-buffer scanner: at each header byte wait for a whole frame, accept it if tail and
    BCC match, otherwise drop only that one byte and search again (drivers/README.md). Bytes that
    start no valid frame are counted in `skipped`; header bytes whose frame failed in `rejected`.
    Never raises on any input."""

    kinds: tuple[FrameKind, ...] = (FEEDBACK, CHARGE)
    frames: int = 0
    rejected: int = 0
    skipped: int = 0
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[tuple[FrameKind, bytes]]:
        """Add bytes; return the complete valid frames found, in order."""
        self._buf += data
        buf, out, i = self._buf, [], 0
        headers = {k.header: k for k in self.kinds}
        while i < len(buf):
            kind = headers.get(buf[i])
            if kind is None:
                i += 1
                self.skipped += 1
                continue
            end = i + kind.length
            if end > len(buf):
                break  # wait for the rest of this candidate
            if buf[end - 1] == kind.tail and bcc(buf[i:end - 2]) == buf[end - 2]:
                out.append((kind, bytes(buf[i:end])))
                self.frames += 1
                i = end
            else:
                self.rejected += 1
                self.skipped += 1
                i += 1
        del buf[:i]
        return out
