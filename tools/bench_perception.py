"""Benchmark: 640 x 480 frame -> world boxes, per stage, on one core.

    python tools/bench_perception.py [--scenes 50] [--repeats 5]

Target: median total ≤ 11 ms (90 Hz); prints MISSED and exits 1 when it is missed. Needs only
the runtime dependencies (no extra).
"""

from __future__ import annotations

import argparse
import os

BUDGET_MS = 11.0  # median total per frame


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=50, help="random scenes (default 50)")
    parser.add_argument("--repeats", type=int, default=5, help="passes over them (default 5)")
    args = parser.parse_args()
    for name in ("scenes", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    import cv2
    import numpy as np

    from perception import Detector, Intrinsics, NoiseModel, render
    from perception.pipeline import STAGES
    from perception.synthetic import random_view

    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    k = Intrinsics.d435()
    rng = np.random.default_rng(0)
    work = []
    for _ in range(args.scenes):
        view = random_view(rng, k)
        work.append((render(view.scene, view.world_T_camera, k, NoiseModel(), rng),
                     view.world_T_camera))
    detector = Detector()
    for frame, T in work[:5]:  # warm-up
        detector.detect(frame, T)
    timings: dict[str, list[float]] = {s: [] for s in (*STAGES, "total")}
    for _ in range(args.repeats):
        for frame, T in work:
            det = detector.detect(frame, T)
            for stage in timings:
                timings[stage].append(det.timing.get(stage, 0.0))
    n = len(timings["total"])
    print(f"{n} detections of {args.scenes} scenes, 640x480, one core (ms per frame)")
    print(f"{'stage':12s} {'median':>8s} {'p90':>8s}")
    for stage, ms in timings.items():
        print(f"{stage:12s} {np.median(ms):8.3f} {np.quantile(ms, 0.9):8.3f}")
    median = float(np.median(timings["total"]))
    ok = median <= BUDGET_MS
    print(f"total median {median:.2f} ms = {1000.0 / median:.0f} Hz "
          f"(target ≤ {BUDGET_MS:g} ms, 90 Hz): {'OK' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
