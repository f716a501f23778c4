"""The run's Rerun recording: one `Recorder` owns the one `rerun.RecordingStream` of a run.

Modes: off (no path, no live: every method returns at once), file (``.rrd``), live (spawn a
viewer, connect to one at a URL, or serve on 127.0.0.1 for a viewer to connect) and file + live.
Timelines ``tick`` (sequence) and ``time`` (duration, s) are shared by everything logged; the
entity paths are listed in `rerun_log`. Per-tick series are buffered and sent in
columns every ``[recording] batch_ticks`` ticks, so a tick costs little; a default blueprint
(3-D view, camera, margins, timing, log) goes with the recording.

The per-tick methods (`set_time`, `log_robot`, `log_filter`, `log_timing`, `log_samples`)
belong to the control loop's thread; the others may be called from any thread and land on the
loop's current tick.

A sink that fails (a bad path, a full disk, a viewer that goes away) never stops the run: the
recorder warns once (logger ``mobile_arm.recording``) and goes on without it.
"""

from __future__ import annotations

import argparse
import atexit
import collections
import functools
import logging
import math
import os
import re
import socket
import sys
import threading
import time
import urllib.parse
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from mobile_arm.config import load_section, require
from mobile_arm.recording.live import SERVE, SPAWN, add_arguments, parse_live
from mobile_arm.text import plural

_log = logging.getLogger(__name__)

CONNECT_WAIT_S = 1.0  # a viewer must answer within this (rr's spawn already waited for it)
LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")


#: The files whose fate a `report()` has told in this process (so a command interrupted before
#: its recorder existed can say that its file was not written, and only then).
REPORTED: set[str] = set()


def _guarded(method: Callable[..., None]) -> Callable[..., None]:
    """A logging call that raises (any exception: bad input, a Rerun error, a bug) is one
    warning per call name and that entity dropped: a recording never stops the robot."""

    @functools.wraps(method)
    def call(self: Recorder, *args: Any, **kwargs: Any) -> None:
        try:
            method(self, *args, **kwargs)
        except Exception as e:
            self._warn(method.__name__, f"{method.__name__} failed, its entity is dropped "
                                        f"from the recording: {type(e).__name__}: {e}")

    return call


@dataclass(frozen=True)
class RecordingConfig:
    """Recordings (--record, --live, or [daemon] record): how much is recorded and how often."""

    batch_ticks: int = 50  # per-tick series are sent every this many ticks (1 s at 50 Hz)
    images: bool = True  # record colour, depth and mask images
    image_rate_hz: float = 5.0  # camera pose and images at most this often (Hz)
    depth_decimation: int = 4  # depth is recorded at 1/n resolution
    jpeg_quality: int = 80  # colour JPEG quality, 1..100
    flush_timeout_s: float = 2.0  # at the end, wait at most this long for the file or viewer (s)
    serve_memory_mb: int = 256  # --live serve keeps at most this much for late viewers (MiB)

    def __post_init__(self) -> None:
        require("recording", "batch_ticks", self.batch_ticks, self.batch_ticks >= 1, "≥ 1")
        rate = self.image_rate_hz
        require("recording", "image_rate_hz", rate, rate > 0 and math.isfinite(rate), "> 0 Hz")
        d = self.depth_decimation
        require("recording", "depth_decimation", d, d >= 1, "an integer ≥ 1")
        j = self.jpeg_quality
        require("recording", "jpeg_quality", j, 1 <= j <= 100, "an integer in 1..100")
        t = self.flush_timeout_s
        require("recording", "flush_timeout_s", t, t > 0, "> 0 s")
        m = self.serve_memory_mb
        require("recording", "serve_memory_mb", m, m >= 1, "an integer ≥ 1 (MiB)")


class Recorder:
    """One run's recording; off when `path` and `live` are both None (every call returns at once).

    `path`: ``.rrd`` file to write; `live`: a ``--live`` value (see `add_arguments`); an empty
    string is the same as None.
    ``stream`` is the `rerun.RecordingStream` (None when off).
    """

    def __init__(self, path: str | Path | None = None, live: str | None = None,
                 application_id: str = "mobile_arm", config: RecordingConfig | None = None
                 ) -> None:
        path, live = path or None, live or None  # "" (an unset config entry) is off
        self.path = None if path is None else Path(path)
        self.requested = self.path  # the file asked for (`path` is None once it failed)
        self._file_error: str | None = None
        self._write_failed = False  # a sink failed on the way: the file holds what it holds
        self._ticks = -1  # the last tick set
        self._ended = False  # the run logged its outcome (its last tick is whole)
        self.config = config or RecordingConfig()
        self.live_uri: str | None = None
        self.stream: Any = None
        self._warned: set[str] = set()
        self._models: dict[int, Any] = {}  # robots whose model is logged (kept: ids stay unique)
        self._model_parts: set[tuple[Any, ...]] = set()  # what they logged (`log_robot_model`)
        self._boxes: dict[str, Any] = {}  # path -> the boxes last logged there
        self._corridor_size = 0
        self._brake: tuple[str, str, int] | None = None  # (status, conflict, first tick)
        self._tick, self._time = 0, 0.0
        self._last_camera = -math.inf
        self._camera: _CameraWriter | None = None
        self._tally = _Tally()
        if self.path is None and live is None:
            return
        mode = parse_live(live) if live is not None else None  # bad input raises here
        self._open(application_id, mode)

    @classmethod
    def from_args(cls, args: argparse.Namespace, application_id: str = "mobile_arm") -> Recorder:
        """From ``--record``, ``--live`` (`add_arguments`) and ``[recording]`` of ``--config``
        (taken from the file the command line already read, ``args.config_file``, if any)."""
        file = getattr(args, "config_file", None)
        config = (file.core.section("recording", RecordingConfig) if file is not None
                  else load_section("recording", RecordingConfig, getattr(args, "config", None)))
        return cls(getattr(args, "record", None), getattr(args, "live", None), application_id,
                   config)

    # -- sinks ------------------------------------------------------------------------------
    def _open(self, application_id: str, mode: tuple[str, Any] | None) -> None:
        quiet_rerun_log()
        import rerun as rr

        from mobile_arm.recording import rerun_log

        stream = rr.RecordingStream(application_id)
        live = self._live_sink(rr, stream, *mode) if mode is not None else None
        file = None if self.path is None else rr.FileSink(str(self.path))
        if not self._attach(stream, file, live):
            return
        if mode is not None and mode[0] == SERVE and self.live_uri is not None:
            print(f"recording served at {self.live_uri} (view: rerun --connect "
                  f"{self.live_uri})", file=sys.stderr)
        self.stream = stream
        self._cols = rerun_log.TickColumns(stream, self.config.batch_ticks)
        rerun_log.log_mask_classes(stream)
        atexit.register(self.close)  # a run cut short (Ctrl-C) still sends and closes its file

    def _attach(self, stream: Any, file: Any, live: Any) -> bool:
        """Attach the file and live sinks; a sink that fails is dropped with a warning naming
        it. False when none is left (a stream without a sink would only fill memory)."""
        if file is None and live is None:
            return False
        error = _set_sinks(stream, [s for s in (file, live) if s is not None])
        if error is None:
            return True
        if file is not None and live is not None:  # which one failed?
            file_error = _set_sinks(stream, [file])
            if file_error is None:
                self._drop_live(error)
                return True
            error = file_error
        if file is not None:
            self._warn("file", f"cannot write the recording to {self.path}: "
                               f"{_sink_error(error)}; the run goes on without it")
            self._file_error = error
            self.path = None
        if live is None:
            return False
        error = _set_sinks(stream, [live]) if file is not None else error
        if error is not None:
            self._drop_live(error)
        return error is None

    def _drop_live(self, error: str) -> None:
        self._warn("live", f"cannot stream the recording live to {self.live_uri}: {error}; "
                           "the run goes on without it")
        self.live_uri = None

    def _live_sink(self, rr: Any, stream: Any, kind: str, where: Any) -> Any:
        """The gRPC sink of a live mode (spawning the viewer first), or None if it fails."""
        try:
            if kind == SERVE:
                where = where or _free_port()  # Rerun would not say which port 0 became
                server = getattr(rr, "RelayServerSink", None) or rr.GrpcServerSink  # < 0.47
                sink = server(bind_ip="127.0.0.1", port=where,
                              server_memory_limit=f"{self.config.serve_memory_mb}MiB")
                self.live_uri = sink.uri
                return sink
            if kind == SPAWN:
                if not _has_display():
                    raise OSError("no display to show a viewer on: use --live serve (and "
                                  "rerun --connect from a machine with one) or --record")
                stream.spawn(port=where, connect=False)
                path = "relay" if hasattr(rr, "RelayServerSink") else "proxy"  # < 0.47
                where = f"rerun+http://127.0.0.1:{where}/{path}"
            if not _listening(where, CONNECT_WAIT_S):
                raise OSError("no viewer is listening there (started without a display? "
                              "start one first, or use --live serve)")
            self.live_uri = where
            return rr.GrpcSink(where)
        except (RuntimeError, OSError, ValueError) as e:
            self._warn("live", f"cannot stream the recording live ({kind} {where}): {e}; "
                               "the run goes on without it")
            return None

    def _send(self, send: Any, *args: Any) -> None:
        """Run a send of the buffered series; one that fails is dropped with a warning (the
        control loop must never stop for its recording)."""
        try:
            send(*args)
        except (RuntimeError, ValueError, TypeError, OSError) as e:
            self._warn("send", f"per-tick series could not be sent and were dropped: {e}")

    def _timed(self) -> Any:
        """The stream, with the calling thread's timelines at the run's current tick (Rerun keeps
        time per thread: entries logged from another thread still land on the right tick)."""
        stream = self.stream
        stream.set_time("tick", sequence=self._tick)
        stream.set_time("time", duration=self._time)
        return stream

    def _warn(self, key: str, message: str) -> None:
        """Warn once per `key`."""
        if key not in self._warned:
            self._warned.add(key)
            _log.warning("recording: %s", message)

    @property
    def enabled(self) -> bool:
        return self.stream is not None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- per tick ---------------------------------------------------------------------------
    @_guarded
    def set_time(self, tick: int, seconds: float) -> None:
        """Set the timelines ``tick`` and ``time`` (s) for everything logged next (off: only
        `tick` follows)."""
        if not math.isfinite(seconds):
            raise ValueError(f"recording time must be a finite number of seconds, got {seconds}")
        self._tick, self._time = int(tick), float(seconds)
        self._ticks = max(self._ticks, self._tick)  # also when off: `tick` says how far it got
        if self.stream is None:
            return
        self.stream.set_time("tick", sequence=self._tick)
        self.stream.set_time("time", duration=self._time)
        self._send(self._cols.set_time, self._tick, self._time)

    @_guarded
    def log_robot(self, robot: Any, q: np.ndarray, margins: np.ndarray | None = None) -> None:
        """The robot at q (nq,): edge points and links coloured by `margins` (k,) m, tool, joint
        transforms (its collision geometry is logged once per model, static)."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        if id(robot) not in self._models:
            self._models[id(robot)] = robot
            rerun_log.log_robot_model(self.stream, robot, self._model_parts)
        rerun_log.robot_rows(self._cols, robot, q, margins)

    @_guarded
    def log_filter(self, robot: Any, u_nominal: np.ndarray, res: Any, step_ms: float,
                   stage: str = "filter") -> None:
        """Commands, margins, status, active constraints and solve time (ms, the timing stage
        `stage`: the run summary's name for it) of one filter step; a braking event (start,
        change of conflict, release) as a ``log`` entry."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        margins = rerun_log.filter_rows(self._cols, robot, u_nominal, res, step_ms, stage)
        self._tally.margins(tuple(robot.edge_names), margins, self._tick)
        self._braking_event(res)

    def _braking_event(self, res: Any) -> None:
        state = (res.status.name, str(res.conflict)) if res.braking else None
        if self._brake is not None and state != self._brake[:2]:
            ticks = self._tick - self._brake[2]
            self._text(f"brake released after {plural(ticks, 'tick')}", "INFO", event="release")
            self._brake = None
        if state is not None and self._brake is None:
            self._brake = (*state, self._tick)
            self._tally.brakes.append({"tick": self._tick, "status": state[0],
                                       "conflict": state[1]})
            self._text(f"{res.status.value}: {res.conflict}", "WARN", event="brake",
                       status=state[0], conflict=state[1])

    @_guarded
    def log_timing(self, timing_ms: dict[str, float]) -> None:
        """``timing/<stage>_ms`` of this tick."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        rerun_log.timing_rows(self._cols, timing_ms)

    @_guarded
    def log_samples(self, stage: str, samples_ms: Sequence[float]) -> None:
        """``timing/<stage>_ms``: several samples (ms) of one stage at this tick (a stage that
        runs per event, not per tick: the IRIS regions of a corridor built now)."""
        if self.stream is None or not len(samples_ms):
            return
        from mobile_arm.recording import rerun_log

        rerun_log.log_samples(self._timed(), stage, samples_ms)

    # -- scene ------------------------------------------------------------------------------
    @_guarded
    def log_safe_set(self, safe_set: Any, path: str = "world/safe_set/current") -> None:
        """A Polytope, region (``.polytope()``, ``.C``, ``.d``) or Ellipsoid, as a mesh (log it
        when it changes, not every tick)."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        self._draw(f"the safe set at {path}", rerun_log.log_safe_set, self._timed(), safe_set,
                   path)

    @_guarded
    def log_corridor(self, regions: Sequence[Any]) -> None:
        """The corridor C_0..C_N at ``world/safe_set/corridor/<i>`` (replacing the last one)."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        self._draw("a corridor region", rerun_log.log_corridor, self._timed(), regions,
                   previous=self._corridor_size)
        self._corridor_size = len(regions)

    @_guarded
    def log_obstacles(self, boxes: Sequence[Any], path: str = "world/obstacles",
                      color: Sequence[int] | None = None) -> None:
        """Oriented boxes at `path` (default colour `rerun_log.OBSTACLE_COLOR`); logged only when
        they differ from the last ones logged there."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        color = rerun_log.OBSTACLE_COLOR if color is None else tuple(color)
        key = (color, [(tuple(b.center), tuple(b.half_sizes), b.rotation.tobytes())
                       for b in boxes])
        if key == self._boxes.get(path):
            return
        self._boxes[path] = key
        rerun_log.log_boxes(self._timed(), list(boxes), path, color)

    @_guarded
    def log_goal_region(self, goal: Any, poses: np.ndarray | None = None) -> None:
        """The base (x, y) goal region (static): an object with ``convex_piece()`` or ``A``,
        ``b`` (2-D), or an (A, b) pair; `poses` (k, 2|3) sampled goal base poses (default: the
        goal's ``samples``, if it has them). An empty region is a WARN entry with its reason."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        if getattr(goal, "reachable", True) is False:
            A, b = np.zeros((0, 2)), np.zeros(0)
        elif hasattr(goal, "convex_piece"):
            A, b = goal.convex_piece()
        elif hasattr(goal, "A"):
            A, b = goal.A, goal.b
        else:
            A, b = goal
        if poses is None:
            poses = getattr(goal, "samples", None)
        if len(np.reshape(b, -1)) == 0:
            self.log_text(f"goal region is empty: {getattr(goal, 'reason', '')}".strip(), "WARN")
            return
        self._draw("the goal region", rerun_log.log_goal_region, self.stream, A, b,
                   poses=poses)

    def _draw(self, what: str, log: Any, *args: Any, **kwargs: Any) -> None:
        """Run `log`; a set it cannot draw (empty, flat, unbounded: ValueError) is a WARN entry
        saying why, never an exception in the run."""
        try:
            log(*args, **kwargs)
        except ValueError as e:
            self._text(f"{what} cannot be drawn: {e}", "WARN")

    @_guarded
    def log_target(self, point: np.ndarray) -> None:
        """The grasp target (3,) m at ``world/target``."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        rerun_log.log_points(self._timed(), "world/target", np.reshape(point, (1, 3)),
                             rerun_log.TARGET_COLOR, 0.015)

    @_guarded
    def log_workspace(self, points: np.ndarray) -> None:
        """W(x): reachable tool points (k, 3) in the world frame at ``world/workspace``, static."""
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        rerun_log.log_points(self.stream, "world/workspace", points, rerun_log.WORKSPACE_COLOR,
                             0.004, static=True)

    # -- camera -----------------------------------------------------------------------------
    def camera_due(self) -> bool:
        """True when the camera is due at the current time (``[recording] image_rate_hz``)."""
        return self.stream is not None and (
            self._time - self._last_camera >= 1.0 / self.config.image_rate_hz - 1e-9
        )

    @_guarded
    def log_camera(self, world_T_camera: np.ndarray, intrinsics: Any,
                   color_bgr: np.ndarray | None = None, depth_m: np.ndarray | None = None,
                   mask: np.ndarray | None = None) -> None:
        """Camera pose (4, 4), pinhole (fx, fy, ppx, ppy, width, height, or an object with those
        fields) and, with ``[recording] images``, colour, depth and class mask; at most at
        ``image_rate_hz`` (calls in between return at once). The frame is copied and encoded on
        the recorder's camera thread, so the caller never waits for JPEG encoding."""
        if not self.camera_due():
            return
        self._last_camera = self._time
        k = intrinsics
        if not isinstance(k, Sequence):
            k = (k.fx, k.fy, k.ppx, k.ppy, k.width, k.height)
        images = (color_bgr, depth_m, mask) if self.config.images else (None, None, None)
        frame = _Frame(self._tick, self._time, np.array(world_T_camera, dtype=float), tuple(k),
                       *(None if a is None else np.array(a) for a in images))
        if self._camera is None:
            self._camera = _CameraWriter(self.stream, self.config, self._warn)
        self._camera.submit(frame)

    # -- text and outcome -------------------------------------------------------------------
    @_guarded
    def log_text(self, message: str, level: str = "INFO") -> None:
        """A ``log`` entry; `level` one of TRACE DEBUG INFO WARN(ING) ERROR CRITICAL."""
        if self.stream is None:
            return
        level = "WARN" if level.upper() == "WARNING" else level.upper()
        if level not in LEVELS:
            raise ValueError(f"log level {level!r}: expected one of {LEVELS}")
        self._text(str(message), level)

    def _text(self, message: str, level: str, **fields: str) -> None:
        from mobile_arm.recording import rerun_log

        rerun_log.log_text(self._timed(), message, level, **fields)

    @_guarded
    def log_outcome(self, outcome: str, reason: str, summary: dict[str, Any]) -> None:
        """The run's outcome as a ``log`` entry and its JSON `summary` at ``run/summary``, with
        ``recorded``: the smallest margin of each edge point and the braking events of every
        filter step the recorder was given (what `inspect` finds again in the file)."""
        self._ended = True
        if self.stream is None:
            return
        from mobile_arm.recording import rerun_log

        level = "INFO" if outcome in ("reached", "grasped", "ok") else "WARN"
        self.log_text(f"outcome: {outcome}: {reason}", level)
        rerun_log.log_summary(self.stream, {**summary, "outcome": outcome, "reason": reason,
                                            "recorded": self._tally.summary()})

    def flush(self) -> None:
        """Send what is buffered now (the per-tick series go out every ``batch_ticks``; camera
        frames waiting for their thread are written first)."""
        if self.stream is None:
            return
        if self._camera is not None:
            self._camera.drain(self.config.flush_timeout_s)
        self._send(self._cols.send)
        self._flush(self.stream, 0.0)

    def close(self) -> None:
        """Send what is buffered, flush the sinks (at most ``flush_timeout_s``) and close them;
        warns if a sink failed on the way (the file is then incomplete). Idempotent; runs by
        itself when the interpreter exits before it was called (e.g. after Ctrl-C)."""
        if self.stream is None:
            return
        atexit.unregister(self.close)
        if self._camera is not None:
            self._camera.close(self.config.flush_timeout_s)
        stream, self.stream = self.stream, None
        self._send(self._cols.send)
        self._flush(stream, self.config.flush_timeout_s)
        try:
            stream.disconnect()
        except RuntimeError as e:
            self._warn("flush", f"closing the recording failed: {e}")

    def report(self) -> str | None:
        """What became of the requested file, in one line (after `close`): written (with its
        ticks), incomplete (the ticks it holds, read back from the file), or not written and
        why; None if none was asked for. A run that did not log its outcome (interrupted) is
        read back for the ticks the file holds."""
        if self.requested is None:
            return None
        REPORTED.add(str(self.requested))
        if self.path is None:
            return f"recording not written to {self.requested}: {_sink_error(self._file_error)}"
        size = self.path.stat().st_size if self.path.is_file() else 0
        if size == 0 and not self.path.is_char_device():
            return f"recording not written to {self.path}: the file is empty"
        if self._write_failed:
            last = _last_tick(self.path)
            held = "no tick" if last is None else f"ticks 0..{last}"
            return f"recording {self.path} incomplete: a write failed; it holds {held}"
        last = self._ticks if self._ended else _last_tick(self.path)  # interrupted: read back
        held = f"ticks 0..{last}" if last is not None and last >= 0 else "no tick"
        return f"recording written to {self.path} ({held})"

    @property
    def tick(self) -> int:
        """The last tick set (-1 before the first)."""
        return self._ticks

    def _flush(self, stream: Any, timeout_s: float) -> None:
        try:
            stream.flush(timeout_sec=timeout_s)
        except RuntimeError:
            self._write_failed = True
            where = self.path if self.path is not None else self.live_uri
            self._warn("flush", f"the recording to {where} failed on the way (a write failed: "
                                "a full disk?); what was written is incomplete")


class _Tally:
    """The run as the recorder saw it, summed up on the way: each edge point's smallest margin
    (m) and its first tick, and the braking events."""

    def __init__(self) -> None:
        self._min: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}
        self.brakes: list[dict[str, Any]] = []

    def margins(self, names: tuple[str, ...], margins: np.ndarray, tick: int) -> None:
        m = np.asarray(margins, dtype=float)
        if names not in self._min:
            self._min[names] = (np.full(len(m), np.inf), np.zeros(len(m), dtype=int))
        low, at = self._min[names]
        better = m < low  # NaN is never better
        low[better], at[better] = m[better], tick

    def summary(self) -> dict[str, Any]:
        points: dict[str, dict[str, Any]] = {}
        for names, (low, at) in self._min.items():
            for name, v, t in zip(names, low, at, strict=True):
                best = points.get(name)
                if np.isfinite(v) and (best is None or v < best["margin_m"]):
                    points[name] = {"margin_m": float(v), "tick": int(t)}
        return {"min_margin": points, "braking_events": list(self.brakes)}


@dataclass(frozen=True)
class _Frame:
    """One camera frame to record: its tick and time (s), pose (4, 4), pinhole, images."""

    tick: int
    time: float
    pose: np.ndarray
    intrinsics: tuple
    color_bgr: np.ndarray | None
    depth_m: np.ndarray | None
    mask: np.ndarray | None


class _CameraWriter:
    """Logs camera frames on its own thread (JPEG encoding and the depth conversion stay off the
    control loop). At most `QUEUE` frames wait; a newer one pushes out the oldest, counted as
    dropped and reported when the writer closes."""

    QUEUE = 2

    def __init__(self, stream: Any, config: RecordingConfig, warn: Any) -> None:
        self._stream, self._config, self._warn = stream, config, warn
        self._frames: collections.deque[_Frame] = collections.deque()
        self._cond = threading.Condition()
        self._busy, self._closed, self.dropped = False, False, 0
        self._thread = threading.Thread(target=self._run, name="recording-camera", daemon=True)
        self._thread.start()

    def submit(self, frame: _Frame) -> None:
        with self._cond:
            if len(self._frames) >= self.QUEUE:
                self._frames.popleft()
                self.dropped += 1
            self._frames.append(frame)
            self._cond.notify_all()

    def drain(self, timeout_s: float) -> None:
        """Wait (at most `timeout_s`) until every submitted frame is written."""
        with self._cond:
            self._cond.wait_for(lambda: not self._frames and not self._busy, timeout_s)

    def close(self, timeout_s: float) -> None:
        self.drain(timeout_s)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout_s)
        if self.dropped:
            self._warn("camera", f"{self.dropped} camera frames were not recorded (the camera "
                                 "thread was still writing the previous ones)")

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._frames or self._closed)
                if not self._frames:
                    return
                frame, self._busy = self._frames.popleft(), True
            try:
                self._write(frame)
            except (RuntimeError, ValueError, TypeError, OSError) as e:
                self._warn("camera", f"a camera frame could not be recorded: {e}")
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def _write(self, f: _Frame) -> None:
        from mobile_arm.recording import rerun_log

        stream, config = self._stream, self._config
        stream.set_time("tick", sequence=f.tick)  # this thread's timelines
        stream.set_time("time", duration=f.time)
        rerun_log.log_camera_pose(stream, f.pose, f.intrinsics, config.depth_decimation)
        rerun_log.log_camera_images(stream, f.color_bgr, f.depth_m, f.mask,
                                    config.depth_decimation, config.jpeg_quality)


def quiet_rerun_log() -> None:
    """Keep Rerun's own log (coloured lines on stderr, e.g. "Dropping data in MemorySink", or
    its file sink's ERROR on a full disk) off, so a failing sink is the recorder's one
    warning. Rerun reads ``RUST_LOG`` when it is first imported: call this before that; a
    ``RUST_LOG`` the user set is kept."""
    if "rerun" not in sys.modules:
        os.environ.setdefault("RUST_LOG", "off")


def _sink_error(text: str | None) -> str:
    """A Rerun sink error in an operator's words: "... (os error 28)" as the OS says it."""
    match = re.search(r"os error (\d+)", text or "")
    return os.strerror(int(match.group(1))).lower() if match else (text or "unknown error")


def _last_tick(path: Path) -> int | None:
    """The last tick a (possibly cut short) recording holds, read back; None if none."""
    from rerun.chunk import RrdReader

    ticks: list[int] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": the file was cut short, as we know
        try:
            for chunk in RrdReader(str(path)).stream().to_chunks():
                batch = chunk.to_record_batch()
                if "tick" in batch.schema.names:
                    ticks += [t for t in batch.column("tick").to_pylist() if t is not None]
        except Exception:  # a file cut mid-chunk: the ticks read so far
            pass
    return max(ticks, default=None)


def _has_display() -> bool:
    """Whether a spawned viewer has a screen: an X or Wayland display on Linux (elsewhere,
    assumed)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(url: str, wait_s: float) -> bool:
    """True once something accepts TCP connections at the viewer URL's host and port (within
    `wait_s` seconds): a sink to nobody would only fill memory and stall `close`."""
    parts = urllib.parse.urlsplit(url.replace("rerun+", "", 1))
    try:
        port = parts.port or (80 if parts.scheme == "http" else 443)
    except ValueError:
        return False
    deadline = time.monotonic() + wait_s
    while True:
        try:
            socket.create_connection((parts.hostname or "127.0.0.1", port), timeout=0.5).close()
            return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.1)


def _set_sinks(stream: Any, sinks: list[Any]) -> str | None:
    """Attach `sinks` with the default blueprint; the error message if that fails."""
    from mobile_arm.recording import rerun_log

    try:
        stream.set_sinks(*sinks, default_blueprint=rerun_log.default_blueprint())
    except (RuntimeError, OSError, ValueError) as e:
        return str(e)
    return None


__all__ = ["Recorder", "RecordingConfig", "add_arguments", "parse_live", "quiet_rerun_log"]
