"""A stop ends the run at once whatever the daemon is waiting for (homing, connecting), a
closed event stream is a fault, never an exception that kills a thread, and the run's timing
statistics keep flat memory however long it runs.

Latencies are measured on the wall clock with generous slack for a loaded shared machine;
what they guard against is a wait of a driver timeout (seconds), not milliseconds."""

from __future__ import annotations

import io
import os
import signal
import threading
import time
import tracemalloc

import numpy as np
import pytest

from mobile_arm.runtime.config import DaemonConfig
from mobile_arm.runtime.daemon import STAGES, RunStats
from mobile_arm.runtime.safety import Actuators, Supervisor
from mobile_arm.runtime.states import EventLog
from mobile_arm.stats import RESOLUTION
from tests.reference.daemon import DRIVERS, rig_factory  # noqa: F401

STOP_BOUND = 1.0  # s from a stop signal to the end of the run, on the robot
SLACK = 1.5  # s of scheduling on a loaded shared machine on top


def _signal_when(condition, signum: int, sent: list[float], timeout: float = 30.0) -> None:
    """In a thread: send `signum` to this process once `condition()` holds; its time into
    `sent`."""
    def watch() -> None:
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            time.sleep(0.002)
        sent.append(time.monotonic())
        os.kill(os.getpid(), signum)
    threading.Thread(target=watch, daemon=True).start()


def test_a_stop_signal_while_homing_ends_the_run_at_once(rig_factory) -> None:
    rig = rig_factory()
    rig.world.arm.homing_time = 30.0  # homing waits for its reply up to homing_timeout
    sent: list[float] = []
    _signal_when(lambda: bool(rig.world.arm.event_times("line", "$H")), signal.SIGTERM, sent)
    code = rig.daemon.run()
    ended = time.monotonic()
    assert code == 128 + signal.SIGTERM, rig.out.getvalue()[-1500:]
    assert ended - sent[0] <= STOP_BOUND + SLACK, f"{ended - sent[0]:.2f} s after the signal"
    assert DRIVERS.homing_timeout > STOP_BOUND + SLACK  # (the wait it did not sit out)
    (stop,) = rig.log.events("safe_stop")
    assert stop["source"] == "signal"
    assert [t for t in rig.world.arm.event_times("rt", "!") if t >= sent[0]]  # feed hold
    assert rig.daemon.summary()["state"] == "stopped"
    homing = [t for t in threading.enumerate() if t.name == "home"]
    for t in homing:  # the call ends too: closing the driver ends its wait (a loaded machine
        t.join(STOP_BOUND + SLACK)  # may run the thread's last lines a little later)
    assert not [t for t in homing if t.is_alive()]


def test_a_stop_signal_while_connecting_closes_what_opened(rig_factory) -> None:
    rig = rig_factory()
    opened: list[object] = []
    connect = rig.daemon.connect

    def slow_connect():  # a banner that takes its time
        time.sleep(0.3)
        drivers = connect()
        opened.extend(drivers)
        return drivers
    rig.daemon.connect = slow_connect
    sent: list[float] = []
    _signal_when(lambda: rig.daemon.sm.state.value == "connect", signal.SIGINT, sent)
    code = rig.daemon.run()
    assert code == 130 and time.monotonic() - sent[0] < 0.3 + SLACK
    assert rig.daemon.summary()["reason"].endswith("before connecting")
    deadline = time.monotonic() + 5.0
    while len(opened) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)
    assert len(opened) == 2, "the connect never finished"
    assert all(d._serial is None for d in opened)  # closed once they came: nobody uses them


def test_a_signal_during_the_ending_makes_the_exit_128_plus_n(rig_factory) -> None:
    rig = rig_factory()
    shutdown = rig.daemon._shutdown

    def signalled_shutdown() -> None:
        os.kill(os.getpid(), signal.SIGHUP)  # the mission has ended (done), not yet its summary
        shutdown()
    rig.daemon._shutdown = signalled_shutdown
    code = rig.daemon.run()
    summary = rig.log.events("summary")[-1]
    assert code == 128 + signal.SIGHUP and summary["exit_code"] == code, summary
    assert summary["state"] == "done"  # what the mission did stays said


class _Pipe(io.TextIOBase):
    """A stream whose reader has gone after `lines` lines."""

    def __init__(self, lines: int) -> None:
        self.left = lines

    def write(self, text: str) -> int:
        if self.left <= 0:
            raise BrokenPipeError(32, "Broken pipe")
        self.left -= 1
        return len(text)


def test_a_failed_stream_never_raises_and_is_kept() -> None:
    log = EventLog(_Pipe(1))
    seen: list[str] = []
    log.sinks.append(lambda text, level: seen.append(text))
    log.emit("one")
    log.emit("two")  # the reader has gone: no exception, whichever thread this is
    log.emit("three")
    assert isinstance(log.broken, BrokenPipeError) and log.check() is log.broken
    assert [x["event"] for x in log.lines] == ["one", "two", "three"]
    assert len(seen) == 3  # the recording still gets every line


def test_a_sink_that_raises_is_dropped_with_one_warning() -> None:
    log = EventLog(io.StringIO())

    def bad(text: str, level: str) -> None:
        raise TypeError("cannot draw")
    log.sinks.append(bad)
    log.emit("one")
    log.emit("two")
    assert [x["event"] for x in log.lines] == ["one", "sink_dropped", "two"]
    assert log.sinks == [] and "cannot draw" in log.lines[1]["error"]


def test_a_pipe_whose_reader_left_is_noticed_between_lines() -> None:
    read, write = os.pipe()
    stream = os.fdopen(write, "w")
    try:
        log = EventLog(stream)
        log.emit("one")
        assert log.check() is None
        os.close(read)  # `| head -1` exits: no line written since
        assert isinstance(log.check(), BrokenPipeError)
        log.emit("two")  # goes nowhere, raises nothing; the interpreter's flush at exit too
        stream.flush()
    finally:
        stream.close()


def test_the_supervisor_trips_on_a_failed_stream() -> None:
    log = EventLog(_Pipe(0))
    gate = Actuators.__new__(Actuators)
    s = Supervisor(DaemonConfig(), 0.02, gate, log)
    assert s.check(1.0) is None
    log.emit("x")
    fault, trigger, signum = s.check(2.0)
    assert fault.source == "output" and "event stream cannot be written" in fault.reason
    assert trigger == 2.0 and signum is None


def _footprint() -> int:
    return tracemalloc.get_traced_memory()[0]


def test_run_stats_keep_flat_memory_over_a_long_run() -> None:
    """10^5 ticks (33 minutes at 50 Hz): from 2·10^4 to 10^5 ticks the statistics grow by a
    few new histogram bins at most (log-spaced, `RESOLUTION` wide: only a value beyond the
    range seen so far adds one), where the per-tick lists grew by ~30 MB; their median and
    p99 are within `RESOLUTION` of numpy's on the same values."""
    rng = np.random.default_rng(0)
    n = 100_000
    samples = rng.lognormal(mean=-1.0, sigma=0.6, size=(n, 2 * len(STAGES) + 2)).tolist()
    stats = RunStats()
    tracemalloc.start()
    try:
        for i, row in enumerate(samples):
            for k, stage in enumerate(STAGES):
                stats.lap(stage, row[2 * k], row[2 * k + 1])
            stats.tick_ms.add(row[-2])
            stats.jitter_ms.add(row[-1])
            if i == 20_000:
                early = _footprint()
        grown = _footprint() - early
    finally:
        tracemalloc.stop()
    assert grown < 256_000, f"{grown} bytes more after {n} ticks"
    a = np.asarray(samples)
    summary = stats.summary()
    for stat, column in [(summary["tick_ms"], -2), (summary["jitter_ms"], -1),
                         (summary["wall_ms"]["filter"], 2 * STAGES.index("filter")),
                         (summary["cpu_ms"]["send"], 2 * STAGES.index("send") + 1)]:
        for key, q in (("median", 50), ("p99", 99)):
            exact = float(np.percentile(a[:, column], q))
            assert stat[key] == pytest.approx(exact, rel=RESOLUTION, abs=1e-4), (key, column)
    assert stats.wall_ms["filter"].max == pytest.approx(a[:, 4].max())
    assert stats.cpu_ms["send"].mean == pytest.approx(a[:, 7].mean())


def test_run_stats_before_a_tick_are_null() -> None:
    s = RunStats().summary()
    assert s["tick_ms"] == {"median": None, "p99": None}
    assert all(v == {"median": None, "p99": None} for v in s["wall_ms"].values())


def test_a_camera_stopped_while_its_worker_starts_stops_at_once(rig_factory) -> None:
    """Stopped while its spawned worker still imports (~1 s on a loaded machine), the camera
    waited for the worker to come up before it could tell it to go."""
    from mobile_arm.runtime.camera import CameraThread

    camera = CameraThread(rig_factory().camera.spec, 15.0, lambda: None)
    camera.start()
    t = time.monotonic()
    camera.stop()
    assert time.monotonic() - t < 0.5
