"""Driver benchmarks over real pseudo-terminals: status round-trip, frame codec cost, CPU cost.

    python tools/bench_drivers.py [--seconds 5]

Prints: `?` status round-trip (median, p99) through MirobotDriver and the simulator; encode and
decode cost of base frames (µs); CPU time of both drivers at a 50 Hz control rate (this
process's threads only: the simulators run in a subprocess, `mobile-arm sim-hw`), as a percentage
of one core (target ≤ 5 %: prints MISSED and exits 1 when it is missed).
Needs only the runtime dependencies (no extra).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
import timeit
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from drivers.mecanum import MecanumDriver
    from drivers.mirobot import MirobotDriver

CPU_TARGET = 5.0  # % of one core for both drivers at 50 Hz


def start_sims() -> tuple[subprocess.Popen, str, str]:
    proc = subprocess.Popen([sys.executable, "-m", "mobile_arm.cli", "sim-hw",
                             "--homing-time", "0.1"], stdout=subprocess.PIPE, text=True)
    arm = proc.stdout.readline().split()[1]
    base = proc.stdout.readline().split()[1]
    return proc, arm, base


def bench_status(arm: MirobotDriver, n: int = 500) -> tuple[float, float]:
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        arm.status()
        samples.append(time.perf_counter() - t0)
    samples.sort()
    return statistics.median(samples), samples[int(0.99 * (len(samples) - 1))]


def bench_codec() -> dict[str, float]:
    import numpy as np

    from drivers import frames

    v = np.array([0.2, -0.1, 0.3])
    fb = frames.encode_feedback(False, v, np.array([0, 0, 9.8]), np.array([0, 0, 0.3]), 24.5)
    stream = fb * 100
    n = 20000
    per = {
        "encode_command": timeit.timeit(lambda: frames.encode_command(v), number=n) / n,
        "decode_feedback": timeit.timeit(lambda: frames.decode_feedback(fb), number=n) / n,
        "scan_feedback": timeit.timeit(lambda: frames.FrameScanner().feed(stream), number=200)
        / (200 * 100),
    }
    return {k: s * 1e6 for k, s in per.items()}


def bench_cpu(arm: MirobotDriver, base: MecanumDriver, seconds: float) -> float:
    """CPU % of one core used by this process while both drivers run a 50 Hz loop."""
    import numpy as np

    qdot = np.radians([10.0, 5.0, -5.0, 10.0, 5.0, 10.0])
    period = 0.02
    t0, c0 = time.monotonic(), time.process_time()
    k = 0
    while time.monotonic() - t0 < seconds:
        sign = 1.0 if (k // 50) % 2 == 0 else -1.0  # back and forth, 1 s each way
        arm.stream_velocity(sign * qdot, period)
        base.send_velocity(np.array([0.1 * sign, 0.0, 0.2]))
        base.feedback()
        k += 1
        time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    return 100.0 * (time.process_time() - c0) / (time.monotonic() - t0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=5.0, help="length of the CPU run (s)")
    args = p.parse_args()
    if not args.seconds > 0:  # NaN too
        p.error(f"--seconds must be a positive number, got {args.seconds}")
    from drivers.errors import DriverError
    from drivers.mecanum import MecanumDriver
    from drivers.mirobot import MirobotDriver

    proc, arm_port, base_port = start_sims()
    try:
        with MirobotDriver(arm_port) as arm, MecanumDriver(base_port) as base:
            arm.home()
            med, p99 = bench_status(arm)
            print(f"status round-trip over pty: median {med * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms")
            for name, us in bench_codec().items():
                print(f"{name:16s} {us:7.2f} µs per frame")
            base.wait_feedback()
            try:
                cpu = bench_cpu(arm, base, args.seconds)
            except DriverError as e:  # e.g. an ack timeout on an overloaded machine
                print(f"driver fault during the CPU run: {e}")
                cpu = float("nan")
            print(f"arm stats {arm.stats}\nbase stats {base.stats}")
    finally:
        proc.terminate()
        proc.wait(timeout=5)
    return verdict(f"CPU of both drivers at 50 Hz: {cpu:.2f} % of one core", cpu <= CPU_TARGET,
                   f"≤ {CPU_TARGET:g} %")


def verdict(measured: str, ok: bool, target: str) -> int:
    """Print the measurement against its target, OK or MISSED; the exit code (1 if missed)."""
    print(f"{measured} (target {target}): {'OK' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
