"""The daemon's state machine, its exit codes, and the structured (JSON lines) event log.

start → connect → home → perceive → navigate → grasp → done, and from anywhere fault or stopped.
Every transition is one JSON line on the log stream and one `log` entry in the recording.
"""

from __future__ import annotations

import collections
import contextlib
import enum
import errno
import os
import select
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

from mobile_arm.jsonout import dumps

MAX_LINES = 10_000  # event lines an EventLog keeps in memory


class State(enum.StrEnum):
    """Daemon states, in mission order; FAULT and STOPPED are terminal like DONE."""

    START = "start"
    CONNECT = "connect"
    HOME = "home"
    PERCEIVE = "perceive"
    NAVIGATE = "navigate"
    GRASP = "grasp"
    DONE = "done"
    FAULT = "fault"
    STOPPED = "stopped"

    @property
    def terminal(self) -> bool:
        return self in (State.DONE, State.FAULT, State.STOPPED)


#: Allowed transitions (any non-terminal state may also go to FAULT or STOPPED).
NEXT = {
    State.START: (State.CONNECT,),
    State.CONNECT: (State.HOME, State.PERCEIVE),
    State.HOME: (State.PERCEIVE,),
    State.PERCEIVE: (State.NAVIGATE,),
    State.NAVIGATE: (State.GRASP, State.DONE),
    State.GRASP: (State.DONE,),
}


class Fault(RuntimeError):
    """A condition that ends the run in a safe stop; `source` names the watchdog or part."""

    def __init__(self, source: str, reason: str) -> None:
        super().__init__(f"{source}: {reason}")
        self.source = source
        self.reason = reason


class EventLog:
    """Writes one JSON object per line: {"t": s since start, "event": ..., fields...}.
    `sinks` also receive (message, level) for every line (the recording's text log).

    A stream that fails (its reader went away: `| head -1`, a closed pipe or terminal, a full
    disk) never raises into the caller, whichever thread it is: the error is kept in `broken`
    (the daemon's supervisor turns it into a safe stop), nothing more is written to it, and
    the lines still go to `lines` and the sinks. `check()` also notices a reader gone
    between two lines. A sink that raises is dropped (one WARN line
    names it): the recording never stops the robot."""

    def __init__(self, stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self.clock = clock
        self.t0 = clock()
        #: the last MAX_LINES lines written (a ring buffer: an 8-hour run keeps flat memory)
        self.lines: collections.deque[dict[str, Any]] = collections.deque(maxlen=MAX_LINES)
        self.sinks: list[Callable[[str, str], None]] = []
        #: why the stream failed (None: it has not)
        self.broken: OSError | ValueError | None = None
        self._lock = threading.Lock()
        self._poll = _hangup_poll(self.stream)
        self._poll_lock = threading.Lock()  # a poll object takes one caller at a time

    def emit(self, event: str, level: str = "INFO", **fields: Any) -> dict[str, Any]:
        """Write one event line (thread-safe) and return it; never raises for the stream."""
        record = {"t": round(self.clock() - self.t0, 4), "event": event, "level": level,
                  **fields}
        text = dumps(record)
        with self._lock:
            self.lines.append(record)
            if self.broken is None:
                try:
                    self.stream.write(text + "\n")
                    self.stream.flush()
                except (OSError, ValueError) as e:  # ValueError: closed in this process
                    self.broken = e
                    _discard(self.stream)
        for sink in list(self.sinks):
            try:
                sink(text, level)
            except Exception as e:
                with contextlib.suppress(ValueError):  # (another thread dropped it first)
                    self.sinks.remove(sink)
                self.emit("sink_dropped", "WARN", sink=getattr(sink, "__qualname__", repr(sink)),
                          error=f"{type(e).__name__}: {e}")
        return record

    def check(self) -> OSError | ValueError | None:
        """Why the stream failed (`broken`), or None; a pipe or terminal whose reader has gone
        (poll: error or hang-up on it, no write needed) counts as failed from now."""
        if self.broken is None and self._poll is not None:
            with self._poll_lock:
                gone = bool(self._poll.poll(0))
            if gone:
                with self._lock:
                    if self.broken is None:
                        self.broken = BrokenPipeError(errno.EPIPE, "the reader has gone")
                        _discard(self.stream)
        return self.broken

    def events(self, name: str) -> list[dict[str, Any]]:
        """Every line written with event `name`."""
        with self._lock:
            return [r for r in self.lines if r["event"] == name]


def _hangup_poll(stream: TextIO) -> select.poll | None:
    """A poll object reporting only an error or hang-up on `stream`'s file descriptor (the
    write end of a pipe whose reader closed it, a hung-up terminal; never a regular file);
    None when it has none."""
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):
        return None
    poll = select.poll()
    poll.register(fd, 0)  # no events asked: POLLERR, POLLHUP, POLLNVAL come regardless
    return poll


def _discard(stream: TextIO) -> None:
    """Point a failed stream's file descriptor at the null device, so that what is left in its
    buffer (and the interpreter's flush at exit) goes nowhere instead of failing again."""
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):
        return  # not a file (a StringIO) or already closed
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, fd)
    finally:
        os.close(null)


class StateMachine:
    """Current state with checked, logged transitions (thread-safe)."""

    def __init__(self, log: EventLog) -> None:
        self.log = log
        self.state = State.START
        self.history: list[State] = [State.START]
        self._lock = threading.Lock()

    def go(self, new: State, reason: str = "") -> bool:
        """Move to `new`; False (nothing logged) if already terminal. ValueError if `new` is
        not a successor of the current state."""
        with self._lock:
            old = self.state
            if old.terminal:
                return False
            if new not in (*NEXT.get(old, ()), State.FAULT, State.STOPPED):
                raise ValueError(f"no transition {old} → {new}")
            self.state = new
            self.history.append(new)
        level = "ERROR" if new is State.FAULT else "WARN" if new is State.STOPPED else "INFO"
        self.log.emit("state", level, **{"from": old.value, "to": new.value, "reason": reason})
        return True
