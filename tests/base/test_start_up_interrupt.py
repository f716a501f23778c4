"""A Ctrl-C while the `mobile-arm` command starts up: one line from the command, none from the
process it spawned (the perception worker imports the command's script again)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

# Run as a script named `mobile-arm`: imports the package (the start-up handler), spawns a
# worker that imports this script again, then the terminal's Ctrl-C to the process group. The
# worker is not a daemon process, so the command's exit waits for it (its 3 s at most): what
# it writes is seen, whichever process takes the signal first.
COMMAND = """
import multiprocessing as mp, os, signal, sys, time
import mobile_arm

def worker(ready):
    ready.set()
    time.sleep(3)

if __name__ == "__main__":
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    ctx.Process(target=worker, args=(ready,)).start()
    if not ready.wait(60):
        sys.exit("worker did not start")
    os.killpg(0, signal.SIGINT)
    time.sleep(30)
"""


def test_only_the_command_reports_an_interrupt_during_start_up(tmp_path: Path) -> None:
    script = tmp_path / "mobile-arm"
    script.write_text(COMMAND)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=90, start_new_session=True)
    assert done.returncode == 130, done.stderr
    assert done.stderr.count("interrupted during start-up") == 1, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
