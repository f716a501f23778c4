"""The signals that stop the robot, and their handlers installed for the length of a block."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

#: Signals that end a command like Ctrl-C: a closed terminal or SSH session (SIGHUP), Ctrl-\\
#: (SIGQUIT) and SIGTERM.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
#: With SIGINT: every signal that interrupts a command, the daemon, or a robot's stop.
INTERRUPTS = (signal.SIGINT, *STOP_SIGNALS)

Handler = Callable[[int, FrameType | None], Any] | signal.Handlers  # or SIG_IGN, SIG_DFL


@contextmanager
def handled(signals: Iterable[int], handler: Handler, *, keep_ignored: bool = True
            ) -> Iterator[dict[int, Any]]:
    """Within the block `handler` handles each of `signals`, except, with `keep_ignored`,
    those the caller ignores (``nohup``, a background job: a command leaves them ignored; the
    daemon, which must stop on any stop signal, passes False); the previous handlers are
    restored after it, also on an exception, and also when a previous handler raised while
    the new ones were being installed. Yields the previous handlers. Elsewhere than in the
    main thread (where handlers cannot be set) nothing is installed and it yields {}."""
    if threading.current_thread() is not threading.main_thread():
        yield {}
        return
    old = {s: signal.getsignal(s) for s in signals}
    try:
        for s, previous in old.items():
            if previous is not signal.SIG_IGN or not keep_ignored:
                signal.signal(s, handler)
        yield old
    finally:
        for s, previous in old.items():
            signal.signal(s, previous)
